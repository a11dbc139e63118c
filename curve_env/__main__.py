"""`python -m curve_env`: the `curve-env` command line (see `curve_env.cli`)."""

from curve_env.cli import main

raise SystemExit(main())
