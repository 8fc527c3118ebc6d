"""`swarmdeck summary`: every report's records on one page, one row per method and settings."""

import json
from pathlib import Path

import pytest

from swarmdeck.cli import main as cli
from swarmdeck.records import PlannerUnit, Unit


def _record(
    data: Path,
    report: str,
    unit: Unit | PlannerUnit,
    capture: float,
    tec: float,
    finished: str = "2026-12-14",
) -> Path:
    """A record as reproduce writes it, with made-up evaluation figures (a planner's has no
    training)."""
    figures = {"capture_rate": capture, "tec": tec, "uav_conflicts": 0.5, "reward": 10.0}
    record: dict[str, object] = {
        "spec": unit.spec(),
        "finished": finished,
        "eval": {m: {"mean": v, "ci95": 0.0, "n": 200} for m, v in figures.items()},
    }
    if isinstance(unit, Unit):
        record["train"] = {"wall_s": 600.0}
    path = unit.record_path(data / report)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))
    return path


def _rows(page: str) -> dict[tuple[str, str, str], list[str]]:
    """The table rows by (scenario, method, settings): the cells after those."""
    rows, scenario = {}, ""
    for line in page.splitlines():
        if line.startswith("## "):
            scenario = line[3:].strip()
        elif line.startswith("| ") and not line.startswith("| method"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[scenario, cells[0], cells[1]] = cells[2:]
    return rows


def test_one_row_per_method_and_settings_across_reports(tmp_path: Path) -> None:
    data, page = tmp_path / "docs" / "data", tmp_path / "docs" / "summary.md"
    ego = {"threat_ego_features": True}
    for seed, capture in ((0, 0.2), (1, 0.4)):
        _record(data, "results", Unit("3a2o", "cmd-maddpg", seed, 20_000, 200), capture, 0.5)
        _record(data, "results-ego", Unit("3a2o", "cmd-maddpg", seed, 20_000, 200, ego), 0.9, 0.1)
    _record(data, "results", Unit("5a5o", "maddpg", 0, 20_000, 200), 0.05, 0.3)
    _record(data, "results-tiny", Unit("5a5o", "maddpg", 0, 50, 10), 0.01, 0.0)
    # The same run recorded by a second report counts once, the later one's figures.
    _record(
        data,
        "results-ego-again",
        Unit("3a2o", "cmd-maddpg", 1, 20_000, 200, ego),
        0.7,
        0.1,
        finished="2026-12-15",
    )

    assert cli(["summary", "--data", str(data), "--report", str(page)]) == 0
    text = page.read_text()
    rows = _rows(text)
    assert rows["3a2o", "cmd-maddpg", "defaults"][:3] == ["2", "0.300 ± 1.271", "0.500 ± 0.000"]
    ego_row = rows["3a2o", "cmd-maddpg", "`threat_ego_features=true`"]
    assert ego_row[:2] == ["2", "0.800 ± 1.271"]  # seed 1's later record (0.7), not 0.9
    assert "[results-ego](results-ego.md)" in ego_row[-1]
    assert "[results-ego-again](results-ego-again.md)" in ego_row[-1]
    assert rows["5a5o", "maddpg", "defaults"][:2] == ["1", "0.050"]  # one seed: no interval
    assert rows["5a5o", "maddpg", "50 episodes, 10 evaluated"][:2] == ["1", "0.010"]
    assert text.index("## 3a2o") < text.index("## 5a5o")
    assert "Left out" not in text


def test_a_record_made_under_other_defaults_is_left_out_and_named(tmp_path: Path) -> None:
    data, page = tmp_path / "data", tmp_path / "summary.md"
    unit = Unit("3a2o", "maddpg", 0, 20_000, 200)
    _record(data, "results", unit, 0.3, 0.2)
    old = _record(data, "results", Unit("3a2o", "maddpg", 1, 20_000, 200), 0.9, 0.0)
    record = json.loads(old.read_text())
    record["spec"]["configs"]["algo"]["gamma"] = 0.5  # a default that has changed since
    old.write_text(json.dumps(record))

    assert cli(["summary", "--data", str(data), "--report", str(page)]) == 0
    text = page.read_text()
    assert _rows(text)["3a2o", "maddpg", "defaults"][:2] == ["1", "0.300"]
    assert "Left out: 1 record(s)" in text
    assert "seed1.json" in text


def test_the_planner_has_a_row_per_environment_setting_from_every_report(
    tmp_path: Path,
) -> None:
    data, page = tmp_path / "data", tmp_path / "summary.md"
    incomplete, full = "classical (incomplete information)", "classical (full information)"
    ego = {"threat_ego_features": True}
    _record(data, "results", Unit("5a5o", "maddpg", 0, 20_000, 200), 0.05, 0.3)
    for seed, capture in ((0, 1.0), (1, 0.9)):
        _record(data, "results", PlannerUnit("5a5o", incomplete, seed, 200), capture, 0.0)
    _record(data, "results", PlannerUnit("5a5o", full, 0, 200), 1.0, 0.0)
    # Two reports of the same environment settings evaluated seed 0: it counts once, the
    # later evaluation.
    _record(data, "results-ego", PlannerUnit("5a5o", incomplete, 0, 200, ego), 0.2, 0.1)
    _record(
        data,
        "results-ego-lr",
        PlannerUnit("5a5o", incomplete, 0, 200, ego),
        0.8,
        0.1,
        finished="2026-12-15",
    )
    _record(data, "results-ego", PlannerUnit("5a5o", incomplete, 2, 200, ego), 0.6, 0.1)
    stale = _record(data, "results", PlannerUnit("5a5o", full, 1, 200), 0.0, 9.0)
    record = json.loads(stale.read_text())
    record["spec"]["configs"]["planner"]["reassign_margin"] = 99.0  # a default changed since
    stale.write_text(json.dumps(record))

    assert cli(["summary", "--data", str(data), "--report", str(page)]) == 0
    text = page.read_text()
    rows = _rows(text)
    assert rows["5a5o", incomplete, "defaults"][:2] == ["2", "0.950 ± 0.635"]
    assert rows["5a5o", incomplete, "defaults"][-2] == "—"  # it trains nothing
    assert rows["5a5o", full, "defaults"][:2] == ["1", "1.000"]  # the stale seed 1 left out
    ego_row = rows["5a5o", incomplete, "`threat_ego_features=true`"]
    assert ego_row[:2] == ["2", "0.700 ± 1.271"]
    assert "[results-ego-lr](results-ego-lr.md)" in ego_row[-1]
    assert "Left out: 1 record(s)" in text
    assert "classical-full/seed1.json" in text
    table = [line.split("|")[1].strip() for line in text.splitlines() if line[:2] == "| "]
    assert table[1:] == ["maddpg", full, incomplete, incomplete]  # the learners first


def test_a_missing_data_folder_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["summary", "--data", str(tmp_path / "nowhere")]) == 2
    assert "data: no folder" in capsys.readouterr().err
