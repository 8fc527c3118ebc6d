"""``python -m workers``: the worker agent's command line (see workers.cli)."""

from workers.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
