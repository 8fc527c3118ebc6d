"""``python -m backend.openapi [PATH]``: write the API's OpenAPI schema (the front end's types
are generated from it; tests/backend/test_openapi.py fails when the committed copy drifts)."""

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from backend.app import create_app
from backend.settings import Settings

COMMITTED = Path(__file__).resolve().parents[1] / "frontend" / "openapi.json"


def schema() -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as folder:
        app = create_app(
            Settings(data_dir=Path(folder), user_token="x" * 43, worker_token="y" * 43)
        )
        result: dict[str, Any] = app.openapi()
        app.state.db.dispose()
        return result


def render() -> str:
    return json.dumps(schema(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else COMMITTED
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
