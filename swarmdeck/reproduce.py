"""The paper's comparison, end to end: train, evaluate, tabulate, plot -> docs/results.md
(the pictures: ``swarmdeck.figures``; the page: ``swarmdeck.report``; evaluations under other
fields or on fresh episodes, ``--eval-set`` and ``--eval-fresh``: ``swarmdeck.reevaluate``).

For each scenario: MADDPG and CMD-MADDPG trained over seeds, then evaluated with their
deterministic policies; the classical planner with full and with incomplete information on
the same evaluation seeds. Tables give mean ± 95 % interval over seeds; plots follow the
paper's Figs. 4-7.

Every finished training run leaves a *record* (``swarmdeck.records``) beside the report,
and a run whose record stands for it is never trained again; the report is written from every
record of the asked budget. So a grid too large for one sitting grows over several: each call
adds the runs it trains, and the report always covers all of them, with the seed count per
row. ``swarmdeck.scheduler`` runs the units side by side as the machine's memory allows.
"""

import argparse
import json
import math
import sys
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

from swarmdeck.algos import learner_config
from swarmdeck.algos.configs import CmdMaddpgConfig
from swarmdeck.config import field_types, parse_assignment
from swarmdeck.env.config import SCENARIOS, EnvConfig, evaluation_fields, scenario_config
from swarmdeck.evaluate import HEADLINE, evaluate, interval
from swarmdeck.figures import (
    plot_scenario,
    plot_trajectories,
    record_trajectory,
)
from swarmdeck.records import (
    CURVE_BLOCK,
    EVAL_EPISODES,
    EVAL_SEED,
    FRESH_SEED,
    METHODS,
    PAPER_SEEDS,
    PLANNERS,
    TABLE1_EPISODES,
    PlannerUnit,
    Reevaluation,
    Unit,
    block_means,
    collect,
    evaluation,
    grid,
    load_record,
    machine,
    write_record,
)
from swarmdeck.reevaluate import complete, evaluate_run, parse_eval_set
from swarmdeck.report import COLUMNS, write_report
from swarmdeck.scheduler import run_units


class RunStoppedError(Exception):
    """A run was stopped (Ctrl-C, SIGTERM) before its budget; its checkpoint is written."""


def run_unit(
    unit: Unit,
    out: Path,
    records: Path,
    resume: bool,
    command: str,
    also: Reevaluation | None = None,
) -> Path:
    """Train (or resume) one run, evaluate it (and ``also`` again, if given), and write its
    record; returns the record's path. Runs in a worker process when ``--jobs`` >
    1."""
    from swarmdeck.train import (
        CHECKPOINT,
        FileReporter,
        TrainSpec,
        drop_replay,
        stop_on_interrupt,
        train,
    )

    algo, extra = METHODS[unit.method]
    folder = unit.folder(out)
    name = f"{unit.scenario} {unit.method} seed {unit.seed}"
    print(f"reproduce: {name}: training {unit.episodes:,} episodes in {folder}", flush=True)
    spec = TrainSpec(
        algo=algo,
        scenario=unit.scenario,
        seed=unit.seed,
        overrides={**unit.overrides, **extra, "episodes": unit.episodes},
        out=folder,
        checkpoint_on_stop=True,
    )
    reporter = FileReporter(folder, unit.episodes, quiet=True)
    try:
        with stop_on_interrupt(reporter, f"reproduce: {name}"):
            summary = train(spec, reporter, resume=resume)
    finally:
        reporter.close()
    if summary["episodes"] < unit.episodes:
        raise RunStoppedError(
            f"{name}: stopped after {summary['episodes']:,} episodes, in {folder}"
        )
    lines = [json.loads(line) for line in (folder / "metrics.jsonl").open()]
    report = evaluate(unit.eval_episodes, checkpoint=folder, seed=EVAL_SEED + unit.seed)
    record = {
        "spec": unit.spec(),
        "command": command,
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "train": summary,
        "eval": report,
        "curves": {
            "block": CURVE_BLOCK,
            **{
                m: block_means([line[m] for line in lines])
                for m in ("tec", "reward", "capture_rate")
            },
        },
        "trajectory": record_trajectory(unit.scenario, unit.overrides, folder),
        "machine": machine(),
    }
    if also:
        record["evals"] = {also.key: evaluate_run(unit, folder, also)}
    path = write_record(unit, record, records)
    drop_replay(folder / CHECKPOINT)  # recorded: the replay is no longer needed
    print(
        f"reproduce: {name}: done, {summary['wall_s'] / 60:.1f} min of training; capture "
        f"{report['capture_rate']['mean']:.3f}, TEC {report['tec']['mean']:.3f} -> {path}",
        flush=True,
    )
    return path


def _mean_over_seeds(reports: list[dict[str, Any]], metric: str) -> dict[str, float]:
    return interval([r[metric]["mean"] for r in reports])


def tabulate(
    scenario: str,
    by_method: dict[str, list[dict[str, Any]]],
    eval_episodes: int,
    overrides: dict[str, Any],
    records: Path,
    also: Reevaluation | None = None,
) -> dict[str, Any]:
    """The rows of one scenario's table: of the records' own evaluations, or with ``also``
    of their evaluations again (a record without one is left out). The
    classical planner's come from its records on the evaluation seeds of the learner runs
    tabulated; a seed without one is evaluated here and recorded."""
    key = also.key if also else ""
    evaluated = {
        method: [(r, report) for r in recs if (report := evaluation(r, key)) is not None]
        for method, recs in by_method.items()
    }
    rows: dict[str, Any] = {}
    for method, pairs in evaluated.items():
        if not pairs:
            continue
        recs = [r for r, _ in pairs]
        rows[method] = {m: _mean_over_seeds([report for _, report in pairs], m) for m in COLUMNS}
        rows[method]["train_wall_s"] = interval([r["train"]["wall_s"] for r in recs])
        rows[method]["machines"] = _machines(recs, key)
        rows[method]["by_seed"] = _by_seed([(r["spec"]["seed"], report) for r, report in pairs])
    seeds = sorted({r["spec"]["seed"] for pairs in evaluated.values() for r, _ in pairs})
    if not seeds:  # no run has that evaluation
        return rows
    env_overrides = {k: v for k, v in overrides.items() if k in EnvConfig.__dataclass_fields__}
    for name in PLANNERS:
        found = [
            planner_record(
                PlannerUnit(scenario, name, seed, eval_episodes, env_overrides), records, also
            )
            for seed in seeds
        ]
        reports = [evaluation(r, key) or {} for r in found]
        rows[name] = {m: _mean_over_seeds(reports, m) for m in COLUMNS}
        rows[name]["train_wall_s"] = {"mean": 0.0, "ci95": 0.0, "n": len(seeds)}
        rows[name]["machines"] = _machines(found, key)
        rows[name]["by_seed"] = _by_seed(list(zip(seeds, reports, strict=True)))
    return rows


def _by_seed(reports: list[tuple[int, dict[str, Any]]]) -> dict[int, dict[str, float]]:
    """Each seed's evaluation means, for the report's comparisons paired by seed."""
    return {seed: {m: float(report[m]["mean"]) for m in HEADLINE} for seed, report in reports}


def _machines(found: list[dict[str, Any]], key: str = "") -> dict[str, int]:
    """How many of the records' evaluations (named ``key``) were made on each machine (""
    for a record that does not name its machine: made before records did). A record's own
    evaluation was made where it trained; one under other fields names its own machine."""
    counts: dict[str, int] = {}
    for record in found:
        name = (evaluation(record, key) or {}).get("machine", record.get("machine", ""))
        counts[name] = counts.get(name, 0) + 1
    return counts


def planner_record(
    unit: PlannerUnit, records: Path, also: Reevaluation | None = None
) -> dict[str, Any]:
    """The classical planner's record for ``unit``: the one there is if it stands for the
    unit, else a fresh evaluation, written (one seed's evaluation seed as a learner's); with
    ``also``, holding that evaluation too."""

    def planner_eval(fields: dict[str, Any], again: Reevaluation) -> dict[str, Any]:
        return evaluate(
            again.episodes(unit.eval_episodes),
            algo="classical",
            scenario=unit.scenario,
            seed=again.seed(unit.seed),
            overrides={**fields, **PLANNERS[unit.name].fields},
        )

    record = load_record(unit.record_path(records), unit)
    if record is None:
        record = {
            "spec": unit.spec(),
            "finished": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": machine(),
            "eval": planner_eval(unit.overrides, Reevaluation()),
        }
    elif not also or evaluation(record, also.key) is not None:
        return record
    if also:
        fields = evaluation_fields(unit.overrides, also.fields)
        record.setdefault("evals", {})[also.key] = {
            **planner_eval(fields, also),
            "machine": machine(),
        }
    write_record(unit, record, records)
    return record


def _command(args: argparse.Namespace) -> str:
    return "swarmdeck reproduce " + " ".join(
        [
            f"--scenarios {' '.join(args.scenarios)}",
            f"--seeds {' '.join(map(str, args.seeds))}",
            f"--episodes {args.episodes}",
            f"--eval-episodes {args.eval_episodes}",
            f"--methods {' '.join(args.methods)}",
            *(f"--set {pair}" for pair in args.set),
            *(f"--eval-set {pair}" for pair in args.eval_set),
            *([f"--eval-fresh {args.eval_fresh}"] if args.eval_fresh else []),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    """``swarmdeck reproduce``."""
    parser = argparse.ArgumentParser(prog="swarmdeck reproduce")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(PAPER_SEEDS))
    parser.add_argument("--episodes", type=int, default=TABLE1_EPISODES)
    parser.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    parser.add_argument("--out", default="runs/reproduce", help="checkpoints while training")
    parser.add_argument("--report", default="docs/results.md")
    parser.add_argument(
        "--records",
        help="the finished runs' records (default: data/<report name>/ beside the report)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="training runs at a time")
    parser.add_argument(
        "--threads",
        type=int,
        help="torch threads per training run (default: 1 with --jobs above 1, else torch's, "
        "one per core); 1 where other jobs share the cores, whose threads would otherwise "
        "wait on each other",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue each unrecorded run from its checkpoint under --out",
    )
    parser.add_argument(
        "--methods", nargs="+", choices=list(METHODS), default=list(METHODS), metavar="METHOD"
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="train nothing: write the report from the records there are (after pulling "
        "records made elsewhere, or to see a partial grid)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an environment field (for every method, the classical planner included) or a "
        "learner field (for the learners)",
    )
    parser.add_argument(
        "--eval-set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an environment field to evaluate every run (and the planner) under as well, "
        "e.g. threat_shield=false for a policy trained with the shield: each scenario's "
        "second table, and the records' evals",
    )
    parser.add_argument(
        "--eval-fresh",
        type=int,
        default=0,
        metavar="N",
        help="evaluate every run (and the planner) once more on N fresh episodes, seeded "
        f"{FRESH_SEED:,} + the run's seed (with --eval-set, under its fields): each "
        "scenario's second table, and the records' evals",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.eval_episodes < 1:
        raise ValueError("episodes: expected integer >= 1")
    if args.eval_fresh < 0:
        raise ValueError(f"eval-fresh: expected integer >= 0, got {args.eval_fresh}")
    if args.jobs < 1:
        raise ValueError(f"jobs: expected integer >= 1, got {args.jobs}")
    if any(s < 0 for s in args.seeds):
        raise ValueError(f"seeds: expected integers >= 0, got {args.seeds}")
    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown:
        raise ValueError(f"scenarios: unknown {unknown}; known: {', '.join(SCENARIOS)}")
    types = {**field_types(EnvConfig), **field_types(CmdMaddpgConfig)}
    overrides = dict(parse_assignment(pair, types) for pair in args.set)
    env_fields = set(EnvConfig.__dataclass_fields__)
    for method in args.methods:  # validate everything before hours of training
        algo, extra = METHODS[method]
        learner_config(algo, {**overrides, **extra})
    args.also = Reevaluation(parse_eval_set(args.eval_set), args.eval_fresh)
    args.command = _command(args)
    for scenario in args.scenarios:
        trained = {k: v for k, v in overrides.items() if k in env_fields}
        scenario_config(scenario, **trained)
        scenario_config(scenario, **evaluation_fields(trained, args.also.fields))
    out, report = Path(args.out), Path(args.report)
    records = Path(args.records) if args.records else report.parent / "data" / report.stem
    units = grid(
        args.scenarios, args.seeds, args.methods, args.episodes, args.eval_episodes, overrides
    )
    todo = (
        []
        if args.report_only
        else [u for u in units if load_record(u.record_path(records), u) is None]
    )
    run = partial(
        run_unit,
        out=out,
        records=records,
        resume=args.resume,
        command=args.command,
        also=args.also,
    )
    try:
        run_units(todo, run, args.jobs, args.threads)
    except (KeyboardInterrupt, RunStoppedError) as stop:
        print(
            f"reproduce: stopped{f' ({stop})' if str(stop) else ''}; every run that was "
            "training wrote a checkpoint, and the same command with --resume continues them",
            file=sys.stderr,
        )
        return 130
    collected = collect(records, args.episodes, args.eval_episodes, overrides)
    if args.also:
        complete(collected, args.also, out, records)
    images_dir = report.parent / "img"
    images_dir.mkdir(parents=True, exist_ok=True)
    results, also, images = {}, {}, {}
    for scenario, by_method in collected.items():
        results[scenario] = tabulate(scenario, by_method, args.eval_episodes, overrides, records)
        if args.also:
            also[scenario] = tabulate(
                scenario, by_method, args.eval_episodes, overrides, records, args.also
            )
        images[scenario] = plot_scenario(scenario, by_method, images_dir, report)
        images[scenario] += plot_trajectories(scenario, by_method, overrides, images_dir, report)
    write_report(results, collected, args, images, report, records, also)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    if args.also:
        tables = {"eval_set": args.also.key, "tables": also}
        (out / "results-eval-set.json").write_text(json.dumps(tables, indent=1))
    finite = all(
        math.isfinite(row["reward"]["mean"]) for rows in results.values() for row in rows.values()
    )
    return 0 if finite else 1


if __name__ == "__main__":
    sys.exit(main())
