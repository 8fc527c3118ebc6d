"""The report of ``swarmdeck reproduce``: docs/results.md from the tabulated rows, with its
computed verdicts and its account of the grid's coverage (``swarmdeck.reproduce`` trains,
evaluates and tabulates)."""

import argparse
import os
from pathlib import Path
from typing import Any

from swarmdeck.env.config import SCENARIOS
from swarmdeck.evaluate import HEADLINE, format_interval, interval
from swarmdeck.figures import TRAJECTORY_SEED
from swarmdeck.records import (
    FRESH_SEED,
    METHODS,
    PAPER_SEEDS,
    PLANNERS,
    TABLE1_EPISODES,
    Reevaluation,
)

#: A table's figures: each row's means ± intervals over seeds.
COLUMNS = (*HEADLINE, "decision_ms")
#: Their heads in the tables.
HEADS = {
    "capture_rate": "capture rate",
    "tec": "TEC",
    "uav_conflicts": "UAV-UAV conflicts",
    "efficiency": "efficiency",
    "reward": "reward",
    "decision_ms": "decision ms",
    "train_wall_s": "train wall s",
}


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


#: The planners the learners are paired with: those that see what the learners see (with its
#: own matching, then kept to the environment's assignment), in the order of PLANNERS.
PAIRED_PLANNERS = tuple(n for n, p in PLANNERS.items() if not p.fields["full_information"])
#: The figures where less is better: a paired difference below zero is better on these.
LOWER_IS_BETTER = frozenset({"tec", "uav_conflicts"})


def _pairs(rows: dict[str, Any]) -> list[tuple[str, str]]:
    """The pairs a report compares seed by seed: CMD-MADDPG against each other learner, and
    each learner against the planners with the same incomplete information."""
    learned = [m for m in METHODS if m in rows]
    pairs = [("cmd-maddpg", m) for m in learned if m != "cmd-maddpg" and "cmd-maddpg" in rows]
    return pairs + [(m, p) for p in PAIRED_PLANNERS if p in rows for m in learned]


def paired(rows: dict[str, Any]) -> list[str]:
    """The report's comparisons paired by seed: for each pair of methods, the mean over the
    seeds both have of a's per-seed mean minus b's, ± the 95 % interval of those differences.
    One seed evaluates every method from the same evaluation seed, so the pairing takes out
    what a seed's draws do to every method alike, which intervals compared side by side
    cannot; a difference is called clear where its interval excludes zero."""
    lines = [
        "Paired by seed (each cell: the mean over the seeds both methods have of the first's "
        "per-seed mean minus the second's, ± the 95 % interval of those differences; one seed "
        "evaluates both from the same evaluation seed):\n",
        "| first − second | seeds | " + " | ".join(HEADS[m] for m in HEADLINE) + " |",
        "|---|---|" + "---|" * len(HEADLINE),
    ]
    verdicts: list[str] = []
    for a, b in _pairs(rows):
        seeds = sorted(set(rows[a]["by_seed"]) & set(rows[b]["by_seed"]))
        if len(seeds) < 2:
            continue
        cells: list[str] = []
        better: list[str] = []
        worse: list[str] = []
        for metric in HEADLINE:
            diff = interval(
                [rows[a]["by_seed"][s][metric] - rows[b]["by_seed"][s][metric] for s in seeds]
            )
            cells.append(f"{diff['mean']:+.3f} ± {diff['ci95']:.3f}")
            if abs(diff["mean"]) > diff["ci95"]:
                lower = diff["mean"] < 0
                (better if lower == (metric in LOWER_IS_BETTER) else worse).append(HEADS[metric])
        lines.append(f"| {a} − {b} | {len(seeds)} | " + " | ".join(cells) + " |")
        verdicts.append(
            f"{a} against {b}: clearly better on {', '.join(better) or 'nothing'}, "
            f"clearly worse on {', '.join(worse) or 'nothing'}"
        )
    if not verdicts:
        return ["No pair of methods shares two seeds: nothing is compared seed by seed.\n"]
    return [
        *lines,
        "",
        "Paired, clear where the interval excludes zero: " + "; ".join(verdicts) + ".\n",
    ]


def write_report(
    results: dict[str, Any],
    collected: dict[str, dict[str, list[dict[str, Any]]]],
    args: argparse.Namespace,
    images: dict[str, list[Path]],
    path: Path,
    records: Path,
    also: dict[str, Any] | None = None,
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
        f"({', '.join(f'`{p.folder}/`' for p in PLANNERS.values())}; the last chases the "
        "target the environment assigns each UAV, as the learners' observation and reward "
        "do, where the others re-plan the matching). Trajectory pictures: each method's "
        f"lowest seed, from one initial condition (env seed {TRAJECTORY_SEED}).",
        "What we tried, and how we read these results: [experiments.md](experiments.md).",
    ]
    siblings = sorted(
        q.name for q in path.parent.glob("results*.md") if q.resolve() != path.resolve()
    )
    if siblings:
        lines.append("Other reports: " + ", ".join(f"[{n}]({n})" for n in siblings) + ".")
    lines.append("")
    labels = machine_labels(results, also or {})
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
        lines += [f"## {scenario}\n", *_table(rows, labels, [*COLUMNS, "train_wall_s"])]
        lines += [_verdicts(rows), *paired(rows)]
        if also and also.get(scenario):
            key = args.also.key
            lines += [
                f"### Evaluated with `{key}`\n",
                f"The same runs evaluated again, {_again(args.also)}, the classical planner "
                "likewise; a run recorded before this evaluation was asked for, whose "
                "checkpoint is gone, is left out (the seeds column). Measured on: where each "
                f"evaluation was made. Made by `{args.command}`.\n",
                *_table(also[scenario], labels, list(COLUMNS)),
                _verdicts(also[scenario]),
                *paired(also[scenario]),
            ]
        for image in images.get(scenario, []):
            lines.append(f"![{image.stem}](img/{image.name})\n")
    path.write_text("\n".join(lines))


def _again(also: Reevaluation) -> str:
    """How a second table's evaluations were made, in words."""
    fields = Reevaluation(also.fields).key
    under = f"with `{fields}` (`--eval-set`)" if fields else "with the fields they trained with"
    if also.fresh:
        return (
            f"{under}, on {also.fresh:,} fresh episodes per seed (`--eval-fresh`; seeded "
            f"{FRESH_SEED:,} + the run's seed)"
        )
    return f"{under}, on the same evaluation seeds"


def _table(rows: dict[str, Any], labels: dict[str, str], columns: list[str]) -> list[str]:
    """One table of a report: a row per method, its cells' means ± intervals over seeds."""
    lines = [
        "| method | seeds | " + " | ".join(HEADS[c] for c in columns) + " | measured on |",
        "|---|---|" + "---|" * len(columns) + "---|",
    ]
    for method, row in rows.items():
        cells = [format_interval(row[m]) for m in columns]
        cells.append(", ".join(f"{labels[m]}×{k}" for m, k in sorted(row["machines"].items())))
        lines.append(f"| {method} | {row['capture_rate']['n']} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def machine_labels(*tables: dict[str, Any]) -> dict[str, str]:
    """A short label (A, B, ...; "?" for records that name none) for each machine the
    records of the tables ({scenario: rows}) were made on, in the order of their names."""
    names = sorted(
        {
            m
            for results in tables
            for rows in results.values()
            for row in rows.values()
            for m in row["machines"]
        }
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
