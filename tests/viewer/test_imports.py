"""The viewer is a pure client of the API: no database, no torch, no server internals."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.viewer.conftest import ROOT

VIEWER = ROOT / "backend" / "viewer"
# Roots and backend modules the viewer must never import (shared/design.md §1 and issue 8).
FORBIDDEN_ROOTS = {"db", "torch", "sqlalchemy", "workers", "swarmdeck", "fastapi", "uvicorn"}


def imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(VIEWER.glob("*.py")), ids=lambda p: p.name)
def test_a_viewer_module_imports_nothing_of_the_server(path: Path) -> None:
    names = imports(path)
    assert {n.split(".")[0] for n in names} & FORBIDDEN_ROOTS == set()
    backend = {n for n in names if n.split(".")[0] == "backend"}
    assert all(n.startswith("backend.viewer") for n in backend), backend


def test_loading_the_viewer_loads_no_database_or_torch() -> None:
    code = (
        "import sys, backend.viewer.cli; "
        "print(sorted(m for m in ('torch', 'db', 'sqlalchemy', 'backend.app') if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "[]"
