"""Studies built on single runs: parameter sweeps (``sweep``), the paper's section 5 (``paper``), the plant
comparison (``compare``) and the speed benchmark (``bench``)."""
