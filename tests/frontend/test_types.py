"""The dashboard's TypeScript: API types generated from the committed OpenAPI schema, strict
type-check, and the unit tests of the data transforms and the form's validation (node:test)."""

import re
import subprocess
from pathlib import Path

from tests.frontend.conftest import FRONTEND

GENERATED = FRONTEND / "src" / "api" / "schema.d.ts"


def npx(node_modules: Path, *args: str, cwd: Path = FRONTEND) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(node_modules / ".bin" / args[0]), *args[1:]],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_generated_api_types_match_the_openapi_schema(node_modules: Path, tmp_path: Path) -> None:
    fresh = tmp_path / "schema.d.ts"
    done = npx(node_modules, "openapi-typescript", "openapi.json", "-o", str(fresh))
    assert done.returncode == 0, done.stderr
    assert GENERATED.read_text() == fresh.read_text(), "stale: run `npm run gen:api` in frontend/"


def test_typescript_passes_strict_type_check(node_modules: Path) -> None:
    done = npx(node_modules, "tsc", "-p", "tsconfig.json")
    assert done.returncode == 0, done.stdout + done.stderr


def test_unit_tests_of_transforms_and_form_validation(node_modules: Path) -> None:
    done = subprocess.run(
        ["npm", "test", "--silent"], cwd=FRONTEND, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    passed = re.search(r"^# pass (\d+)$", done.stdout, re.M)
    failed = re.search(r"^# fail (\d+)$", done.stdout, re.M)
    assert passed, done.stdout[-2000:]
    assert failed, done.stdout[-2000:]
    assert int(failed.group(1)) == 0
    assert int(passed.group(1)) >= 25  # every test file ran
