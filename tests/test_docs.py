"""The generated reference pages match the code they document."""

from pathlib import Path

import pytest

from swarmdeck.docs import PAGES
from swarmdeck.env.metrics import METRICS

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize("name", sorted(PAGES))
def test_generated_page_is_current(name: str) -> None:
    committed = (DOCS / name).read_text()
    assert committed == PAGES[name](), f"docs/{name} is stale: run `make docs`"


def test_every_metric_has_its_definition_in_the_docs() -> None:
    page = (DOCS / "metrics.md").read_text()
    for name, definition in METRICS.items():
        assert f"| `{name}` | {definition} |" in page
