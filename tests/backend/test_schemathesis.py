"""schemathesis over the whole OpenAPI schema, with and without a token: no 5xx, and every
response matches the schema."""

import os
import tempfile
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from backend.app import create_app
from backend.settings import Settings
from tests.backend.conftest import USER_TOKEN, WORKER_TOKEN

# Under pytest-xdist these tests pass in a tenth of a second having called nothing (one item
# each instead of one per operation), so this file refuses to run there: `make pytest` runs
# it in a pytest of its own.
if os.environ.get("PYTEST_XDIST_WORKER"):
    pytest.fail(
        "tests/backend/test_schemathesis.py does not run under pytest-xdist (-n): run it "
        "without -n, as `make pytest` does",
        pytrace=False,
    )

# schemathesis collects its tests from a schema loaded at import, so the app is built here,
# on a throwaway SQLite file (the guess limiter is off: the no-token run guesses on purpose).
APP = create_app(
    Settings(
        data_dir=Path(tempfile.mkdtemp(prefix="schemathesis-")),
        user_token=USER_TOKEN,
        worker_token=WORKER_TOKEN,
        sweep_interval_s=3600.0,
        max_token_failures=10**9,
    )
)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)

CHECKS = settings(
    max_examples=15,
    deadline=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
        HealthCheck.function_scoped_fixture,
    ],
)


@schema.parametrize()
@CHECKS
def test_with_the_admin_token(case: schemathesis.Case[Any]) -> None:
    # Valid-looking data may still be refused for reasons a schema cannot state (a config's
    # cross-field rules and cost quota, a run's state, an id that does not exist): the
    # "schema-valid data must be accepted" check is off; every other check is on.
    case.call_and_validate(
        headers={"Authorization": f"Bearer {USER_TOKEN}"},
        excluded_checks=[positive_data_acceptance],
    )


@schema.parametrize()
@CHECKS
def test_without_a_token(case: schemathesis.Case[Any]) -> None:
    response = case.call()
    assert response.status_code < 500
    if case.path != "/api/health":
        assert response.status_code in (401, 404, 405, 413, 415, 422), response.text
