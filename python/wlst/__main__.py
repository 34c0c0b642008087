"""``python -m wlst`` runs the command-line interface."""

from wlst.cli import main

if __name__ == "__main__":  # not when a spawned worker process (--jobs) re-imports this module
    raise SystemExit(main())
