"""``python -m backend.viewer``: the same as ``swarmdeck view``."""

from backend.viewer.cli import main

raise SystemExit(main())
