"""``python -m icvs_mj``: the command line (``icvs-mj``)."""

from icvs_mj.cli import console_main

raise SystemExit(console_main())
