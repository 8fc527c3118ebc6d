"""The paper's comparison, end to end: train, evaluate, tabulate, plot -> docs/results.md
(the pictures: ``swarmdeck.figures``).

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
import os
import sys
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

from swarmdeck.algos import learner_config
from swarmdeck.algos.configs import CmdMaddpgConfig
from swarmdeck.config import field_types, parse_assignment
from swarmdeck.env.config import SCENARIOS, EnvConfig, scenario_config
from swarmdeck.evaluate import HEADLINE, evaluate, format_interval, interval
from swarmdeck.figures import (
    TRAJECTORY_SEED,
    plot_scenario,
    plot_trajectories,
    record_trajectory,
)
from swarmdeck.records import (
    CURVE_BLOCK,
    EVAL_EPISODES,
    METHODS,
    PAPER_SEEDS,
    PLANNERS,
    TABLE1_EPISODES,
    PlannerUnit,
    Unit,
    block_means,
    collect,
    grid,
    load_record,
    machine,
    write_record,
)
from swarmdeck.scheduler import run_units

COLUMNS = (*HEADLINE, "decision_ms")


class RunStoppedError(Exception):
    """A run was stopped (Ctrl-C, SIGTERM) before its budget; its checkpoint is written."""


def run_unit(unit: Unit, out: Path, records: Path, resume: bool, command: str) -> Path:
    """Train (or resume) one run, evaluate it, and write its record; returns the record's
    path. Runs in a worker process when ``--jobs`` > 1."""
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
    report = evaluate(unit.eval_episodes, checkpoint=folder, seed=10_000 + unit.seed)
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
) -> dict[str, Any]:
    """The rows of one scenario's table. The classical planner's come from its records on the
    evaluation seeds of every recorded learner run; a seed without one is evaluated here and
    recorded."""
    rows: dict[str, Any] = {}
    for method, recs in by_method.items():
        reports = [r["eval"] for r in recs]
        rows[method] = {m: _mean_over_seeds(reports, m) for m in COLUMNS}
        rows[method]["train_wall_s"] = interval([r["train"]["wall_s"] for r in recs])
        rows[method]["machines"] = _machines(recs)
    seeds = sorted({r["spec"]["seed"] for recs in by_method.values() for r in recs})
    env_overrides = {k: v for k, v in overrides.items() if k in EnvConfig.__dataclass_fields__}
    for name in PLANNERS:
        found = [
            planner_record(PlannerUnit(scenario, name, seed, eval_episodes, env_overrides), records)
            for seed in seeds
        ]
        rows[name] = {m: _mean_over_seeds([r["eval"] for r in found], m) for m in COLUMNS}
        rows[name]["train_wall_s"] = {"mean": 0.0, "ci95": 0.0, "n": len(seeds)}
        rows[name]["machines"] = _machines(found)
    return rows


def _machines(found: list[dict[str, Any]]) -> dict[str, int]:
    """How many of the records were made on each machine ("" for a record that does not name
    its machine: made before records did)."""
    counts: dict[str, int] = {}
    for record in found:
        counts[record.get("machine", "")] = counts.get(record.get("machine", ""), 0) + 1
    return counts


def planner_record(unit: PlannerUnit, records: Path) -> dict[str, Any]:
    """The classical planner's record for ``unit``: the one there is if it stands for the
    unit, else a fresh evaluation, written (one seed's evaluation seed as a learner's)."""
    path = unit.record_path(records)
    found = load_record(path, unit)
    if found is not None:
        return found
    report = evaluate(
        unit.eval_episodes,
        algo="classical",
        scenario=unit.scenario,
        seed=10_000 + unit.seed,
        overrides={**unit.overrides, "full_information": PLANNERS[unit.name]},
    )
    record = {
        "spec": unit.spec(),
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "eval": report,
    }
    write_record(unit, record, records)
    return record


def _above(a: dict[str, Any], b: dict[str, Any], metric: str) -> bool:
    """a's metric is above b's with non-overlapping 95 % intervals."""
    return bool(a[metric]["mean"] - a[metric]["ci95"] > b[metric]["mean"] + b[metric]["ci95"])


def _compare(rows: dict[str, Any], a: str, b: str) -> list[str]:
    """Computed verdicts of method a against method b on capture rate and TEC."""
    first, second = rows[a], rows[b]
    return [
        f"{a} captures clearly more than {b}"
        if _above(first, second, "capture_rate")
        else f"{a} does **not** capture clearly more than {b}",
        f"{a} has clearly fewer threat collisions than {b}"
        if _above(second, first, "tec")
        else f"{a} does **not** have clearly fewer threat collisions than {b}",
    ]


def _verdicts(rows: dict[str, Any]) -> str:
    """The scenario's verdict line: learners against each other and against the planner."""
    learned = [m for m in METHODS if m in rows]
    verdicts: list[str] = []
    for other in ("maddpg", "maddpg+local"):
        if "cmd-maddpg" not in rows or other not in rows:
            continue
        if min(rows[m]["capture_rate"]["n"] for m in ("cmd-maddpg", other)) < 2:
            verdicts.append(f"with one seed of cmd-maddpg or {other}, no comparison is claimed")
        else:
            verdicts += _compare(rows, "cmd-maddpg", other)
    best_classical = max(
        v["capture_rate"]["mean"] for k, v in rows.items() if k.startswith("classical")
    )
    best_learned = max(rows[m]["capture_rate"]["mean"] for m in learned)
    verdicts.append(
        "the learners beat the classical planner's capture rate"
        if best_learned > best_classical
        else "the learners **lose** to the classical planner on capture rate"
    )
    return (
        'Measured ("clearly": the 95 % intervals over seeds do not overlap): '
        + "; ".join(verdicts)
        + ".\n"
    )


def write_report(
    results: dict[str, Any],
    collected: dict[str, dict[str, list[dict[str, Any]]]],
    args: argparse.Namespace,
    images: dict[str, list[Path]],
    path: Path,
    records: Path,
) -> None:
    """docs/results.md from the measured rows; the verdicts are computed, not written."""
    every = [r for by_method in collected.values() for recs in by_method.values() for r in recs]
    commands = sorted({r["command"] for r in every})
    core_hours = sum(r["train"]["wall_s"] for r in every) / 3600
    link = Path(os.path.relpath(records, path.parent)).as_posix()
    lines = [
        "# Reproduction results\n",
        "Written by `swarmdeck reproduce` from the records of "
        f"{len(every)} training runs in [{link}/]({link}/), which these commands produced "
        f"({core_hours:.1f} core-hours of training, one core per run, on the machines named "
        "below):\n",
        *(f"- `{c}`" for c in commands),
        "",
        f"Budget: {args.episodes:,} training episodes per run (the paper's Table 1: "
        f"{TABLE1_EPISODES:,}), "
        f"{args.eval_episodes} evaluation episodes per seed; the seeds column says how many "
        "seeds each row averages.",
        "Each learner is trained with its defaults (docs/algorithms.md)"
        + (f" and the settings {args.set}" if args.set else "")
        + "; `maddpg+local` is MADDPG with CMD-MADDPG's global+local reward (the reward "
        "ablation). Each is evaluated with its deterministic policy on fresh seeded episodes; "
        "each table cell is the mean over seeds of the per-seed means, ± the 95 % interval "
        "over seeds (none for one seed). The classical planner is evaluated on the same "
        "evaluation seeds, and its evaluations are recorded beside the learners' "
        "(`classical-full/`, `classical-incomplete/`). Trajectory pictures: each method's "
        f"lowest seed, from one initial condition (env seed {TRAJECTORY_SEED}).",
        "What we tried, and how we read these results: [experiments.md](experiments.md).",
    ]
    siblings = sorted(
        q.name for q in path.parent.glob("results*.md") if q.resolve() != path.resolve()
    )
    if siblings:
        lines.append("Other reports: " + ", ".join(f"[{n}]({n})" for n in siblings) + ".")
    lines.append("")
    labels = machine_labels(results)
    lines += [
        "Each run's decision latency and training time were measured on the machine that made "
        "its record (the tables' last column; ×k: k seeds):",
        *(
            f"- {label}: {name or 'not named (made before records named their machine)'}"
            for name, label in labels.items()
        ),
        "",
    ]
    lines += coverage(collected, probe=bool(args.set))
    for scenario, rows in results.items():
        lines += [
            f"## {scenario}\n",
            "| method | seeds | capture rate | TEC | UAV-UAV conflicts | efficiency | reward | "
            "decision ms | train wall s | measured on |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for method, row in rows.items():
            cells = [format_interval(row[m]) for m in [*COLUMNS, "train_wall_s"]]
            cells.append(", ".join(f"{labels[m]}×{k}" for m, k in sorted(row["machines"].items())))
            n = row["capture_rate"]["n"]
            lines.append(f"| {method} | {n} | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append(_verdicts(rows))
        for image in images.get(scenario, []):
            lines.append(f"![{image.stem}](img/{image.name})\n")
    path.write_text("\n".join(lines))


def machine_labels(results: dict[str, Any]) -> dict[str, str]:
    """A short label (A, B, ...; "?" for records that name none) for each machine the
    tables' records were made on, in the order of their names."""
    names = sorted(
        {m for rows in results.values() for row in rows.values() for m in row["machines"]}
    )
    named = [name for name in names if name]
    labels = {name: chr(ord("A") + i) if i < 26 else f"M{i}" for i, name in enumerate(named)}
    return {**labels, **({"": "?"} if "" in names else {})}


def coverage(
    collected: dict[str, dict[str, list[dict[str, Any]]]], probe: bool = False
) -> list[str]:
    """The report's account of the paper's grid: the seeds recorded per scenario and method,
    and what is missing, so that a partial grid says so. A ``probe`` (a report of other
    settings) accounts only for the scenarios and methods it has records of: it is not the
    paper's grid, and the grid's missing runs are results.md's."""
    scenarios = [s for s in SCENARIOS if not probe or s in collected]
    methods = [m for m in METHODS if not probe or any(m in by for by in collected.values())]
    lines = [
        "## Coverage of this probe\n" if probe else "## Coverage of the paper's grid\n",
        f"Seeds recorded of the {len(PAPER_SEEDS)} per cell"
        + (
            " (the scenarios and methods probed):\n" if probe else " (every scenario and method):\n"
        ),
        "| scenario | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    missing: list[tuple[str, str, int]] = []  # (scenario, method, seeds short)
    for scenario in scenarios:
        cells = []
        for method in methods:
            seeds = {r["spec"]["seed"] for r in collected.get(scenario, {}).get(method, [])}
            done = len(seeds & set(PAPER_SEEDS))
            cells.append(f"{done} of {len(PAPER_SEEDS)}")
            if done < len(PAPER_SEEDS):
                missing.append((scenario, method, len(PAPER_SEEDS) - done))
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    lines.append("")
    if missing:
        lines.append(
            "Not run yet (runs missing): "
            + ", ".join(f"{scenario} {method} ({short})" for scenario, method, short in missing)
            + (
                ". The same command with `--resume` and `--seeds "
                + " ".join(map(str, PAPER_SEEDS))
                + "` trains only what is missing."
                if probe
                else ". The same command with `--resume` and the default `--scenarios` and "
                "`--seeds` trains only what is missing (`make reproduce` does it for results.md)."
            )
            + _missing_cost(collected, missing)
            + "\n"
        )
    else:
        lines.append(f"Every cell of the {'probe' if probe else 'grid'} is recorded.\n")
    return lines


def _missing_cost(
    collected: dict[str, dict[str, list[dict[str, Any]]]], missing: list[tuple[str, str, int]]
) -> str:
    """What the ``missing`` runs would take, at the pace of the recorded runs of the same
    scenario and algorithm (``maddpg+local`` trains exactly as ``maddpg`` does)."""
    total_s, unknown = 0.0, []
    for scenario, method, short in missing:
        algo = METHODS[method][0]
        found = collected.get(scenario, {})
        walls = [
            r["train"]["wall_s"]
            for m, (a, _) in METHODS.items()
            if a == algo
            for r in found.get(m, [])
        ]
        if walls:
            total_s += short * sum(walls) / len(walls)
        else:
            unknown.append(f"{scenario} {method}")
    text = ""
    if total_s:
        text += (
            f" At the pace of the recorded runs of the same scenario and algorithm, they are "
            f"about {total_s / 3600:.1f} core-hours of training (one core per run; a record's "
            "`train.wall_s` is that of the machine that made it)"
        )
        text += f", besides {', '.join(unknown)}, with no record to go by." if unknown else "."
    elif unknown:
        text += f" No record to estimate their training time from: {', '.join(unknown)}."
    return text


def _command(args: argparse.Namespace) -> str:
    return "swarmdeck reproduce " + " ".join(
        [
            f"--scenarios {' '.join(args.scenarios)}",
            f"--seeds {' '.join(map(str, args.seeds))}",
            f"--episodes {args.episodes}",
            f"--eval-episodes {args.eval_episodes}",
            f"--methods {' '.join(args.methods)}",
            *(f"--set {pair}" for pair in args.set),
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
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.eval_episodes < 1:
        raise ValueError("episodes: expected integer >= 1")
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
    for scenario in args.scenarios:
        scenario_config(scenario, **{k: v for k, v in overrides.items() if k in env_fields})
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
    run = partial(run_unit, out=out, records=records, resume=args.resume, command=_command(args))
    try:
        run_units(todo, run, args.jobs)
    except (KeyboardInterrupt, RunStoppedError) as stop:
        print(
            f"reproduce: stopped{f' ({stop})' if str(stop) else ''}; every run that was "
            "training wrote a checkpoint, and the same command with --resume continues them",
            file=sys.stderr,
        )
        return 130
    collected = collect(records, args.episodes, args.eval_episodes, overrides)
    images_dir = report.parent / "img"
    images_dir.mkdir(parents=True, exist_ok=True)
    results, images = {}, {}
    for scenario, by_method in collected.items():
        results[scenario] = tabulate(scenario, by_method, args.eval_episodes, overrides, records)
        images[scenario] = plot_scenario(scenario, by_method, images_dir, report)
        images[scenario] += plot_trajectories(scenario, by_method, overrides, images_dir, report)
    write_report(results, collected, args, images, report, records)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    finite = all(
        math.isfinite(row["reward"]["mean"]) for rows in results.values() for row in rows.values()
    )
    return 0 if finite else 1


if __name__ == "__main__":
    sys.exit(main())
