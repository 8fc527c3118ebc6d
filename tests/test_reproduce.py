"""`swarmdeck reproduce` on a tiny budget: the report's tables, verdicts and pictures, and the
records that let a grid grow over several calls."""

import contextlib
import functools
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import torch

from swarmdeck import reproduce
from swarmdeck.evaluate import evaluate, interval
from swarmdeck.figures import image_tag
from swarmdeck.records import Unit, block_means, grid, machine
from swarmdeck.report import PAIRED_PLANNERS, _verdicts, coverage, paired
from swarmdeck.reproduce import main
from swarmdeck.scheduler import next_fitting, run_units, unit_bytes
from tests.grid import grid_args
from tests.support import wait_for


def _rows(report: Path) -> dict[str, list[str]]:
    """The table rows of a report by method: the cells after the method's name."""
    rows, in_table = {}, False
    for line in report.read_text().splitlines():
        if line.startswith("| method"):
            in_table = True
        elif not line.startswith("|"):
            in_table = False
        elif in_table and "---" not in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_tiny_reproduction_writes_the_report_and_its_records(tmp_path: Path) -> None:
    report = tmp_path / "docs" / "results.md"
    report.parent.mkdir(parents=True)
    (tmp_path / "docs" / "results-other.md").write_text("# another report\n")
    code = main(
        grid_args(
            tmp_path,
            "--scenarios",
            "3a2o",
            "--seeds",
            "0",
            "1",
            "--methods",
            "maddpg",
            "cmd-maddpg",
        )
    )
    assert code == 0
    text = report.read_text()
    rows = _rows(report)
    assert set(rows) == {
        "maddpg",
        "cmd-maddpg",
        "classical (full information)",
        "classical (incomplete information)",
        "classical (environment's assignment)",
    }  # only the methods asked for
    assert all(cells[0] == "2" for cells in rows.values())  # two seeds in every row
    assert "--set max_steps=10" in text
    assert "[results-other.md](results-other.md)" in text
    assert "[data/results/](data/results/)" in text
    assert "cmd-maddpg does" in text  # computed verdicts
    # A probe (--set) accounts for what it probed, not for the paper's grid.
    assert "## Coverage of this probe" in text
    assert "| scenario | maddpg | cmd-maddpg |\n" in text
    assert "| 3a2o | 2 of 5 | 2 of 5 |\n" in text
    assert "| 10a5o |" not in text
    assert "runs missing): 3a2o maddpg (3), 3a2o cmd-maddpg (3). " in text
    assert "`--resume` and `--seeds 0 1 2 3 4` trains only what is missing" in text
    assert "than maddpg" in text
    assert "| cmd-maddpg − maddpg | 2 |" in text  # compared seed by seed too
    assert "| maddpg − classical (incomplete information) | 2 |" in text
    assert "| cmd-maddpg − classical (environment's assignment) | 2 |" in text
    assert "cmd-maddpg against maddpg: clearly better on " in text
    for image in ("3a2o-tec.png", "3a2o-reward.png", "3a2o-trajectories-cmd-maddpg.png"):
        assert (tmp_path / "docs" / "img" / image).stat().st_size > 1000

    record = json.loads((tmp_path / "docs/data/results/3a2o/cmd-maddpg/seed1.json").read_text())
    assert record["spec"]["seed"] == 1
    assert record["spec"]["episodes"] == 2
    assert record["spec"]["overrides"] == {"max_steps": 10}
    assert record["eval"]["episodes"] == 2
    assert len(record["curves"]["tec"]) == 1  # two episodes make one block
    assert record["trajectory"][0]["t"] == 0
    assert len(record["trajectory"]) >= 2
    assert "swarmdeck reproduce" in record["command"]
    # The recorded run keeps its policy, not its replay (gigabytes on the larger scenarios).
    folder = tmp_path / "runs/3a2o/cmd-maddpg/seed1"
    state = torch.load(folder / "checkpoint.pt", weights_only=True)
    assert "replay" not in state["learner"]
    assert "actor" in state["learner"]
    # The planner that chases the environment's assignment, as the learners' reward does,
    # with their information; evaluated on the seed the others are.
    env_planner = json.loads(
        (tmp_path / "docs/data/results/3a2o/classical-env-assignment/seed1.json").read_text()
    )
    assert env_planner["spec"]["configs"]["planner"]["assignment"] == "env"
    assert env_planner["spec"]["configs"]["planner"]["full_information"] is False
    hungarian = json.loads(
        (tmp_path / "docs/data/results/3a2o/classical-incomplete/seed1.json").read_text()
    )
    assert hungarian["spec"]["configs"]["planner"]["assignment"] == "hungarian"
    assert env_planner["eval"]["episodes"] == hungarian["eval"]["episodes"] == 2
    assert evaluate(2, checkpoint=folder)["episodes"] == 2


def test_a_recorded_run_is_not_trained_again_and_seeds_accumulate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "0", "--methods", "maddpg")) == 0
    )
    said = capsys.readouterr().out  # each run says when it starts and what it measured
    assert "reproduce: 3a2o maddpg seed 0: training 2 episodes" in said
    assert "reproduce: 3a2o maddpg seed 0: done" in said
    record = tmp_path / "docs/data/results/3a2o/maddpg/seed0.json"
    first = record.read_text()
    # The checkpoints are gone, as on a fresh checkout: the record alone stands for the run.
    for path in sorted((tmp_path / "runs").rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()
    assert (
        main(grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "1", "--methods", "maddpg")) == 0
    )
    assert "seed 0: training" not in capsys.readouterr().out
    assert record.read_text() == first
    assert not (tmp_path / "runs/3a2o/maddpg/seed0").exists()
    report = tmp_path / "docs" / "results.md"
    assert _rows(report)["maddpg"][0] == "2"  # seed 0's record and seed 1's new run
    text = report.read_text()
    assert "--seeds 0 --episodes" in text
    assert "--seeds 1 --episodes" in text

    # --report-only trains nothing, and reports what there is.
    assert main([*grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "2"), "--report-only"]) == 0
    assert "training" not in capsys.readouterr().out
    assert not (tmp_path / "docs/data/results/3a2o/maddpg/seed2.json").exists()
    assert not list((tmp_path / "runs").glob("3a2o/*/seed2"))
    assert _rows(report)["maddpg"][0] == "2"

    # A record of another budget is not this report's: a third call at 3 episodes sees none.
    args = grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "0", "--methods", "maddpg")
    args[args.index("--episodes") + 1] = "3"
    assert main(args) == 0
    assert _rows(report)["maddpg"][0] == "1"
    assert json.loads(record.read_text())["spec"]["episodes"] == 3  # replaced by the new run


def test_a_record_of_a_finely_set_field_matches_its_run_again(tmp_path: Path) -> None:
    args = grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "0", "--methods", "maddpg")
    args += ["--set", "actor_lr=0.000123456"]
    assert main(args) == 0
    record = tmp_path / "docs/data/results/3a2o/maddpg/seed0.json"
    assert json.loads(record.read_text())["spec"]["overrides"]["actor_lr"] == 0.000123456
    first = record.read_text()
    assert main(args) == 0
    assert record.read_text() == first  # matched, so not trained (and written) again


def test_a_record_made_under_other_defaults_is_trained_again_and_left_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = grid_args(
        tmp_path, "--scenarios", "3a2o", "--seeds", "0", "1", "2", "--methods", "maddpg"
    )
    assert main(args) == 0
    path = {k: tmp_path / f"docs/data/results/3a2o/maddpg/seed{k}.json" for k in range(3)}
    record = json.loads(path[0].read_text())
    assert record["spec"]["configs"]["env"]["max_steps"] == 10  # the override, resolved
    assert record["spec"]["configs"]["algo"]["episodes"] == 2
    assert record["spec"]["configs"]["algo"]["gamma"] == 0.95  # a default, filled in
    # Seeds 0 and 1 as if made when capture_bonus defaulted to 5: they stand for no run now.
    for k in (0, 1):
        stale = json.loads(path[k].read_text())
        stale["spec"]["configs"]["env"]["capture_bonus"] = 5.0
        path[k].write_text(json.dumps(stale))
    # Seed 2 as if made before threat_ego_features existed: a new field's default keeps the
    # earlier behaviour, so the record still stands.
    older = json.loads(path[2].read_text())
    del older["spec"]["configs"]["env"]["threat_ego_features"]
    path[2].write_text(json.dumps(older))
    kept = path[2].read_text()
    capsys.readouterr()

    # Seeds 1 and 2 asked for: 1 is trained again, 2 is not; seed 0 stays out of the table.
    again = grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "1", "2", "--methods", "maddpg")
    assert main(again) == 0
    assert json.loads(path[1].read_text())["spec"]["configs"]["env"]["capture_bonus"] == 10.0
    assert path[2].read_text() == kept
    assert _rows(tmp_path / "docs" / "results.md")["maddpg"][0] == "2"
    err = capsys.readouterr().err
    assert "1 record(s) of this budget were made under other defaults" in err
    assert str(path[0]) in err


def test_the_planners_evaluations_are_recorded_once_with_their_machine(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    args = grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "0", "1", "--methods", "maddpg")
    assert main(args) == 0
    records = tmp_path / "docs/data/results/3a2o"
    full = {k: records / f"classical-full/seed{k}.json" for k in (0, 1)}
    incomplete = json.loads((records / "classical-incomplete/seed0.json").read_text())
    assert incomplete["spec"]["configs"]["planner"]["full_information"] is False
    assert incomplete["spec"]["configs"]["env"]["max_steps"] == 10  # the --set, resolved
    assert incomplete["eval"]["episodes"] == 2
    assert incomplete["machine"] == machine()
    assert json.loads(full[0].read_text())["spec"]["configs"]["planner"]["full_information"]
    learner = json.loads((records / "maddpg/seed0.json").read_text())
    assert learner["machine"] == machine()
    report = tmp_path / "docs" / "results.md"
    assert "- A: " + machine() in report.read_text()
    assert _rows(report)["classical (full information)"][-1] == "A×2"

    # Seed 0's full-information record as if measured elsewhere, seed 1's as if made under
    # another default: the report reads the first as it stands and evaluates the second again.
    moved = json.loads(full[0].read_text())
    moved["machine"] = "Elsewhere CPU, 64 cores"
    moved["eval"]["decision_ms"]["mean"] = 123.0
    full[0].write_text(json.dumps(moved))
    stale = json.loads(full[1].read_text())
    stale["spec"]["configs"]["planner"]["repulsion_gain"] = 9.0
    full[1].write_text(json.dumps(stale))
    del learner["machine"]  # as made before records named their machine
    (records / "maddpg/seed0.json").write_text(json.dumps(learner))
    calls: list[dict[str, Any]] = []

    def spied(*args: Any, **kwargs: Any) -> dict[str, Any]:
        calls.append(kwargs)
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(reproduce, "evaluate", spied)
    assert main([*args, "--report-only"]) == 0
    assert [(c["seed"], c["overrides"]["full_information"]) for c in calls] == [(10_001, True)]
    assert json.loads(full[1].read_text())["spec"]["configs"]["planner"]["repulsion_gain"] != 9.0
    text = report.read_text()
    here, there = machine(), "Elsewhere CPU, 64 cores"
    ours, theirs = ("A", "B") if here < there else ("B", "A")  # labelled in name order
    assert f"- {ours}: {here}" in text
    assert f"- {theirs}: {there}" in text
    assert "- ?: not named" in text
    rows = _rows(report)
    assert rows["classical (full information)"][-1] == "A×1, B×1"
    assert rows["maddpg"][-1] == f"?×1, {ours}×1"
    # The mean of 123 ms and a planner's few ms: the record stands in the table as it is.
    assert float(rows["classical (full information)"][6].split()[0]) > 60


def test_jobs_train_runs_in_parallel_processes(tmp_path: Path) -> None:
    args = grid_args(tmp_path, "--scenarios", "3a2o", "--seeds", "0", "1", "--methods", "maddpg")
    assert main([*args, "--jobs", "2"]) == 0
    for seed in (0, 1):
        assert (tmp_path / f"docs/data/results/3a2o/maddpg/seed{seed}.json").exists()


def _ignore_sigint() -> None:
    """As a command started in the background from a script, which inherits SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize(
    ("jobs", "stop"),
    [("1", signal.SIGINT), ("2", signal.SIGINT), ("2", signal.SIGTERM)],
    ids=["1-SIGINT", "2-SIGINT", "2-SIGTERM"],
)
def test_a_stopped_grid_leaves_checkpoints_to_resume_and_no_record(
    tmp_path: Path, jobs: str, stop: signal.Signals
) -> None:
    small = ["--set", "n_envs=8", "--set", "buffer_size=2000", "--set", "batch_size=32"]
    small += ["--set", "warmup_transitions=64", "--set", "hidden=16"]
    args = grid_args(
        tmp_path, "--scenarios", "3a2o", "--seeds", "0", "1", "2", "--methods", "maddpg"
    )
    args[args.index("--episodes") + 1] = "100000"
    command = [sys.executable, "-m", "swarmdeck.cli", "reproduce", *args, *small, "--jobs", jobs]
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        preexec_fn=_ignore_sigint,  # the grid installs its own handlers whatever it inherits
    )
    training = [tmp_path / f"runs/3a2o/maddpg/seed{k}/metrics.jsonl" for k in range(int(jobs))]
    try:
        wait_for(
            lambda: all(m.exists() and m.stat().st_size > 0 for m in training),
            timeout=180,
            what=f"{jobs} run(s) training",
        )
        process.send_signal(stop)  # to the grid's process alone, not its workers
        _, err = process.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the workers too, if any are left
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err
    assert "the same command with --resume continues them" in err
    for metrics in training:
        state = torch.load(metrics.parent / "checkpoint.pt", weights_only=True)
        assert state["episodes"] == len(metrics.read_text().splitlines()) > 0
    assert not (tmp_path / f"runs/3a2o/maddpg/seed{jobs}").exists()  # the next never started
    assert not list((tmp_path / "docs/data/results").glob("*/*/seed*.json"))  # nothing recorded


def write_threads(unit: Unit, out: Path) -> Path:
    """A run that trains nothing: it writes down how many torch threads it was given."""
    path = out / f"seed{unit.seed}.threads"
    path.write_text(str(torch.get_num_threads()))
    return path


@pytest.mark.parametrize(
    ("jobs", "threads", "expected"),
    [(2, None, 1), (2, 2, 2), (1, 1, 1), (1, None, torch.get_num_threads())],
)
def test_each_run_gets_the_threads_asked_for(
    tmp_path: Path, jobs: int, threads: int | None, expected: int
) -> None:
    # Runs side by side get one thread each unless told, so that their threads do not wait
    # on each other; runs one at a time get torch's own count unless told.
    units = grid(["3a2o"], [0, 1], ["maddpg"], 1, 1, {})
    before = torch.get_num_threads()
    try:
        run_units(units, functools.partial(write_threads, out=tmp_path), jobs, threads)
    finally:
        torch.set_num_threads(before)
    assert [(tmp_path / f"seed{k}.threads").read_text() for k in (0, 1)] == [str(expected)] * 2


def test_two_reports_never_share_a_picture() -> None:
    tags = {
        image_tag(scenario, Path(report))
        for scenario in ("3a2o", "5a5o")
        for report in ("results.md", "results-5a5o.md", "results-3a2o-table1.md", "results-ego.md")
    }
    assert len(tags) == 8
    assert image_tag("3a2o", Path("docs/results.md")) == "3a2o"
    assert image_tag("3a2o", Path("docs/results-3a2o-table1.md")) == "3a2o-table1"
    assert image_tag("5a5o", Path("docs/results-5a5o.md")) == "5a5o-5a5o"


def test_the_grid_trains_every_scenarios_first_seed_before_any_second() -> None:
    units = grid(["3a2o", "10a5o"], [0, 1], ["maddpg", "cmd-maddpg"], 2, 2, {})
    assert [(u.seed, u.scenario, u.method) for u in units] == [
        (0, "3a2o", "maddpg"),
        (0, "3a2o", "cmd-maddpg"),
        (0, "10a5o", "maddpg"),
        (0, "10a5o", "cmd-maddpg"),
        (1, "3a2o", "maddpg"),
        (1, "3a2o", "cmd-maddpg"),
        (1, "10a5o", "maddpg"),
        (1, "10a5o", "cmd-maddpg"),
    ]


def test_runs_start_side_by_side_only_while_their_memory_fits() -> None:
    gb = 10**9
    assert next_fitting([4 * gb, 3 * gb], [], budget=5 * gb) == 0
    assert next_fitting([4 * gb, 3 * gb], [2 * gb], budget=5 * gb) == 1  # the first that fits
    assert next_fitting([4 * gb], [2 * gb], budget=5 * gb) is None  # waits for memory
    assert next_fitting([9 * gb], [], budget=5 * gb) == 0  # too large: runs, alone
    assert next_fitting([], [], budget=5 * gb) is None
    # A unit's need is its replay: 10a5o's CMD-MADDPG needs more than its MADDPG, far more
    # than 3a2o's.
    need = {
        (s, m): unit_bytes(Unit(s, m, 0, 20_000, 200))
        for s in ("3a2o", "10a5o")
        for m in ("maddpg", "cmd-maddpg")
    }
    assert need["3a2o", "maddpg"] < need["3a2o", "cmd-maddpg"] < need["10a5o", "maddpg"]
    assert need["10a5o", "maddpg"] < need["10a5o", "cmd-maddpg"]
    assert (
        unit_bytes(Unit("3a2o", "maddpg", 0, 2, 2, {"buffer_size": 1000})) < need["3a2o", "maddpg"]
    )


def test_coverage_prices_the_missing_runs_by_the_recorded_ones() -> None:
    def record(seed: int, wall_s: float) -> dict[str, object]:
        return {"spec": {"seed": seed}, "train": {"wall_s": wall_s}}

    every = {m: [record(s, 1.0) for s in range(5)] for m in ("maddpg", "cmd-maddpg")}
    full = {"maddpg+local": [record(s, 1.0) for s in range(5)], **every}
    collected = {
        "3a2o": full,
        "5a5o": full,
        # 7a5o: MADDPG 2 of 5 at 1 h and 2 h, CMD-MADDPG 1 of 5 at 3 h, the ablation none.
        "7a5o": {
            "maddpg": [record(0, 3600.0), record(1, 7200.0)],
            "cmd-maddpg": [record(0, 3 * 3600.0)],
        },
    }
    text = "\n".join(coverage(collected))
    assert "## Coverage of the paper's grid" in text
    assert "| 7a5o | 2 of 5 | 1 of 5 | 0 of 5 |" in text
    # 3 MADDPG runs at 1.5 h, 4 CMD-MADDPG at 3 h, 5 ablation runs at MADDPG's 1.5 h = 24 h;
    # 10a5o has no record of either algorithm.
    assert "about 24.0 core-hours" in text
    assert "besides 10a5o maddpg, 10a5o cmd-maddpg, 10a5o maddpg+local, with no record" in text

    done = {s: full for s in ("3a2o", "5a5o", "7a5o", "10a5o")}
    text = "\n".join(coverage(done))
    assert "Every cell of the grid is recorded." in text
    assert "core-hours" not in text


def _row(by_seed: dict[int, dict[str, float]]) -> dict[str, Any]:
    """A report row of these per-seed figures, its cells the means and intervals over seeds."""
    metrics = next(iter(by_seed.values()))
    row: dict[str, Any] = {
        m: interval([figures[m] for figures in by_seed.values()]) for m in metrics
    }
    return {**row, "by_seed": by_seed}


def _figures(capture: float, tec: float, conflicts: float) -> dict[str, float]:
    return {
        "capture_rate": capture,
        "tec": tec,
        "uav_conflicts": conflicts,
        "efficiency": capture,
        "reward": 10 * capture,
    }


def test_the_report_pairs_methods_by_seed() -> None:
    # CMD-MADDPG captures 0.02 more than MADDPG on every seed, and has fewer conflicts; the
    # seeds differ far more among themselves, so the intervals side by side overlap.
    hard = {0: 0.5, 1: 0.7, 2: 0.9}
    planner, env_planner = PAIRED_PLANNERS
    rows = {
        "maddpg": _row({s: _figures(c, 0.1, 1.0) for s, c in hard.items()}),
        "cmd-maddpg": _row(
            {s: _figures(c + 0.02, 0.1 + (0.05 if s else -0.05), 0.5) for s, c in hard.items()}
        ),
        # The planner has two of the seeds: the learners are paired with it on those two.
        planner: _row({s: _figures(1.0, 0.0, 0.0) for s in (0, 1)}),
        # The one chasing the environment's assignment has all three, and captures less.
        env_planner: _row({s: _figures(0.9, 0.0, 0.0) for s in hard}),
    }
    text = "\n".join(paired(rows))
    assert "does **not** capture clearly more than maddpg" in _verdicts(rows)
    assert "| cmd-maddpg − maddpg | 3 | +0.020 ± 0.000 |" in text
    assert f"| maddpg − {planner} | 2 | -0.400 ± " in text
    assert f"| cmd-maddpg − {env_planner} | 3 | -0.180 ± " in text
    # The learners against the planners, in the order of PAIRED_PLANNERS.
    assert text.index(f"| cmd-maddpg − {planner} |") < text.index(f"| maddpg − {env_planner} |")
    # TEC differs both ways over the seeds: no verdict on it.
    assert (
        "cmd-maddpg against maddpg: clearly better on capture rate, UAV-UAV conflicts, "
        "efficiency, reward, clearly worse on nothing;" in text
    )
    assert f"maddpg against {planner}: clearly better on nothing, clearly worse on " in text

    # One seed in common is no pairing.
    rows[planner] = _row({0: _figures(1.0, 0.0, 0.0)})
    rows[env_planner] = _row({1: _figures(1.0, 0.0, 0.0)})
    rows["maddpg"] = _row({5: _figures(0.5, 0.1, 1.0), 6: _figures(0.6, 0.1, 1.0)})
    assert paired(rows) == [
        "No pair of methods shares two seeds: nothing is compared seed by seed.\n"
    ]


def test_block_means() -> None:
    assert block_means([1.0, 3.0, 5.0], block=2) == [2.0, 5.0]
    assert block_means([]) == []


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["--set", "n_uavs=0"], "n_uavs"),
        (["--jobs", "0"], "jobs"),
        (["--threads", "0"], "threads"),
        (["--scenarios", "4a4o"], "scenarios"),
        (["--seeds", "-1"], "seeds"),
        (["--eval-fresh", "-5"], "eval-fresh"),
        (["--eval-set", "actor_lr=0.1"], "eval-set: unknown field 'actor_lr'"),
        (["--eval-set", "max_steps=0"], "max_steps"),
        (["--eval-set", "shield_penalty=1.0"], "shield_penalty"),  # refused without the shield
    ],
)
def test_bad_arguments_are_refused_before_training(
    tmp_path: Path, extra: list[str], field: str
) -> None:
    with pytest.raises(ValueError, match=field):
        main([*extra, "--out", str(tmp_path / "runs"), "--report", str(tmp_path / "r.md")])
    assert not (tmp_path / "runs").exists()
