"""``python -m icvs_mj``: the command line (``icvs-mj``)."""

from icvs_mj.cli import main

raise SystemExit(main())
