"""The generated reference pages match the code they document."""

from pathlib import Path

import pytest

from swarmdeck.docs import PAGES, main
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


def test_an_option_is_refused_not_taken_for_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["--help"]) == 2
    assert "usage" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
    assert main([str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(PAGES)


@pytest.mark.parametrize(
    "page", sorted([*DOCS.glob("*.md"), DOCS.parent / "README.md"]), ids=lambda p: p.name
)
def test_no_section_is_written_twice(page: Path) -> None:
    # A merge or a recovered session once appended five sessions' log again below the first.
    headings = [line for line in page.read_text().splitlines() if line.startswith("## ")]
    repeated = sorted({h for h in headings if headings.count(h) > 1})
    assert not repeated, f"{page.name} repeats {repeated}"
