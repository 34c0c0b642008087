"""``python -m wlst`` runs the command-line interface."""

from wlst.cli import main

raise SystemExit(main())
