"""``python -m backend``: the same as ``swarmdeck serve``."""

from backend.cli import main

raise SystemExit(main())
