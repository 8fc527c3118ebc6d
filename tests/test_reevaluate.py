"""`swarmdeck reproduce --eval-set` and `--eval-fresh`: every run (and the planner) evaluated
again under other environment fields or on fresh episodes, into the records' ``evals`` and
each scenario's second table; runs recorded before it was asked for are evaluated from their
checkpoints."""

import json
import shutil
from pathlib import Path

import pytest

from swarmdeck.evaluate import evaluate
from swarmdeck.records import machine
from swarmdeck.reevaluate import is_checkpoint_of
from swarmdeck.reproduce import main
from swarmdeck.summary import write_summary
from tests.grid import grid_args

OTHER = "max_steps=4, threat_shield=false"  # the evaluation's name in records and tables


def _grid(tmp_path: Path, *extra: str) -> int:
    """Two seeds of MADDPG on 3a2o, on the tiny budget."""
    return main(
        grid_args(
            tmp_path, "--scenarios", "3a2o", "--seeds", "0", "1", "--methods", "maddpg", *extra
        )
    )


def _tables(report: Path) -> dict[str, dict[str, list[str]]]:
    """Each table of a report, by the heading above it: its rows by method."""
    tables: dict[str, dict[str, list[str]]] = {}
    heading = ""
    for line in report.read_text().splitlines():
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        elif line.startswith("| ") and not line.startswith("| method") and "---" not in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            tables.setdefault(heading, {})[cells[0]] = cells[1:]
    return tables


def _record(tmp_path: Path, folder: str, seed: int) -> dict:  # type: ignore[type-arg]
    path = tmp_path / "docs/data/results/3a2o" / folder / f"seed{seed}.json"
    return json.loads(path.read_text())  # type: ignore[no-any-return]


def test_runs_and_planner_are_evaluated_under_the_eval_set_too(tmp_path: Path) -> None:
    shielded = ["--set", "threat_shield=true", "--set", "shield_penalty=1.0"]
    other = ["--eval-set", "threat_shield=false", "--eval-set", "max_steps=4"]
    assert _grid(tmp_path, *shielded, *other) == 0

    record = _record(tmp_path, "maddpg", 1)
    judged = record["evals"][OTHER]
    # Exactly the checkpoint's evaluation without the shield (its penalty goes with it), on
    # the record's own evaluation seed; and not the record's own evaluation.
    direct = evaluate(
        2,
        checkpoint=tmp_path / "runs/3a2o/maddpg/seed1",
        seed=10_001,
        overrides={"threat_shield": False, "max_steps": 4},
    )
    for metric in ("capture_rate", "tec", "reward", "episode_length"):
        assert judged["all"][metric]["mean"] == pytest.approx(direct["all"][metric]["mean"], 1e-3)
    assert judged["all"]["episode_length"]["mean"] <= 4
    assert record["eval"]["all"]["episode_length"]["mean"] > 4
    assert judged["machine"] == machine()
    for planner in ("classical-full", "classical-incomplete", "classical-env-assignment"):
        evals = _record(tmp_path, planner, 0)["evals"]
        assert evals[OTHER]["all"]["episode_length"]["mean"] <= 4

    report = tmp_path / "docs" / "results.md"
    tables = _tables(report)
    also = tables[f"Evaluated with `{OTHER}`"]
    assert set(also) == set(tables["3a2o"])  # the learner and the three planners
    assert also["maddpg"][0] == "2"
    assert len(also["maddpg"]) == len(tables["3a2o"]["maddpg"]) - 1  # no training column
    assert "--eval-set threat_shield=false --eval-set max_steps=4" in report.read_text()

    page = tmp_path / "docs" / "summary.md"
    write_summary(tmp_path / "docs" / "data", page)
    assert f"**evaluated with `{OTHER}`**" in page.read_text()


def test_runs_recorded_before_are_evaluated_from_their_checkpoints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _grid(tmp_path) == 0
    first = _record(tmp_path, "maddpg", 1)
    assert "evals" not in first
    shutil.rmtree(tmp_path / "runs/3a2o/maddpg/seed0")  # as on another checkout
    capsys.readouterr()

    assert _grid(tmp_path, "--eval-set", "max_steps=4") == 0
    said = capsys.readouterr()
    assert "training" not in said.out  # nothing is trained again
    assert "no evaluation with max_steps=4 for 3a2o maddpg seed 0" in said.err
    again = _record(tmp_path, "maddpg", 1)
    assert again["evals"]["max_steps=4"]["all"]["episode_length"]["mean"] <= 4
    assert {k: v for k, v in again.items() if k != "evals"} == first  # nothing else changed
    assert "evals" not in _record(tmp_path, "maddpg", 0)
    tables = _tables(tmp_path / "docs" / "results.md")
    assert tables["3a2o"]["maddpg"][0] == "2"
    assert tables["Evaluated with `max_steps=4`"]["maddpg"][0] == "1"  # seed 0's is gone
    assert tables["Evaluated with `max_steps=4`"]["classical (full information)"][0] == "1"


def test_only_the_recorded_runs_own_checkpoint_is_evaluated(tmp_path: Path) -> None:
    assert _grid(tmp_path) == 0
    spec = _record(tmp_path, "maddpg", 1)["spec"]
    folder = tmp_path / "runs/3a2o/maddpg/seed1"
    assert is_checkpoint_of(folder, spec)
    assert not is_checkpoint_of(tmp_path / "runs/3a2o/maddpg/seed0", spec)  # another seed
    assert not is_checkpoint_of(folder, {**spec, "episodes": 3})  # another budget
    assert not is_checkpoint_of(folder, {**spec, "overrides": {"max_steps": 11}})  # settings
    # A run trained before a field was added (its config.json lacks it) is still the run;
    # one whose config names a value other than what the record resolves to is not.
    config_file = folder / "config.json"
    written = json.loads(config_file.read_text())
    del written["env_config"]["uav_separation"]
    config_file.write_text(json.dumps(written))
    assert is_checkpoint_of(folder, spec)
    written["env_config"]["max_steps"] = 11
    config_file.write_text(json.dumps(written))
    assert not is_checkpoint_of(folder, spec)


def test_runs_and_planner_are_evaluated_again_on_fresh_episodes(tmp_path: Path) -> None:
    assert _grid(tmp_path) == 0
    own = _record(tmp_path, "maddpg", 1)
    # Asked for after the runs were recorded: evaluated from the checkpoints, training nothing.
    assert _grid(tmp_path, "--eval-fresh", "3", "--eval-set", "max_steps=4") == 0
    key = "max_steps=4, 3 fresh episodes"
    record = _record(tmp_path, "maddpg", 1)
    judged = record["evals"][key]
    assert judged["episodes"] == 3
    assert record["eval"] == own["eval"]
    # Exactly the checkpoint's evaluation on 3 episodes seeded 20,000 + the run's seed: not
    # the record's own evaluation seed (10,001), whose episodes differ.
    folder = tmp_path / "runs/3a2o/maddpg/seed1"
    direct = evaluate(3, checkpoint=folder, seed=20_001, overrides={"max_steps": 4})
    own_seed = evaluate(3, checkpoint=folder, seed=10_001, overrides={"max_steps": 4})
    for metric in ("capture_rate", "tec", "reward", "episode_length"):
        assert judged["all"][metric]["mean"] == pytest.approx(direct["all"][metric]["mean"], 1e-3)
    assert direct["all"]["reward"]["mean"] != own_seed["all"]["reward"]["mean"]
    for planner in ("classical-full", "classical-incomplete", "classical-env-assignment"):
        assert _record(tmp_path, planner, 0)["evals"][key]["episodes"] == 3

    report = tmp_path / "docs" / "results.md"
    text = report.read_text()
    assert "on 3 fresh episodes per seed (`--eval-fresh`; seeded 20,000" in text
    assert "--eval-set max_steps=4 --eval-fresh 3" in text
    also = _tables(report)[f"Evaluated with `{key}`"]
    assert set(also) == set(_tables(report)["3a2o"])
    assert also["maddpg"][0] == "2"
