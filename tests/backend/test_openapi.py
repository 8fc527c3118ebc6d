"""The committed OpenAPI schema (the front end's types come from it) matches the app's."""

from backend.openapi import COMMITTED, render


def test_committed_openapi_schema_is_current() -> None:
    assert COMMITTED.read_text() == render(), "run: .venv/bin/python -m backend.openapi"


def test_every_route_has_a_summary_and_error_responses() -> None:
    import json

    schema = json.loads(render())
    for path, methods in schema["paths"].items():
        for method, operation in methods.items():
            assert operation.get("summary"), (method, path)
            if path != "/api/health":
                assert "401" in operation["responses"], (method, path)


def test_the_api_offers_every_named_scenario() -> None:
    import typing

    from backend.schemas import Scenario
    from swarmdeck.env.config import SCENARIOS

    assert set(typing.get_args(Scenario)) == set(SCENARIOS)
