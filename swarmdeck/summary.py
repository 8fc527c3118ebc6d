"""Every recorded run of every report on one page: ``swarmdeck summary`` -> docs/summary.md.

Each report of ``swarmdeck reproduce`` covers one set of settings (its ``--set`` and budget),
so the probes of an experiment each have their own report. This page reads the records of
all of them and puts the settings in a column: one table per scenario, one row per method
and settings, with the means ± 95 % intervals over seeds, and the classical planner's rows
from its records (reports record its evaluations on the seeds of their learners), one per
set of environment settings. It trains and evaluates nothing. A record that no longer stands
for its run (made under other defaults) is left out and named. A record's evaluations under
other fields (``reproduce --eval-set``) get rows of their own beside its settings' row.
"""

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmdeck.evaluate import format_interval, interval
from swarmdeck.records import (
    EVAL_EPISODES,
    METHODS,
    PLANNERS,
    TABLE1_EPISODES,
    evaluation,
    is_current,
    records_in,
    scenario_rank,
)

COLUMNS = (
    ("capture_rate", "capture rate"),
    ("tec", "TEC"),
    ("uav_conflicts", "UAV-UAV conflicts"),
    ("reward", "reward"),
)


@dataclass(frozen=True)
class Settings:
    """What sets one row apart: the method, its budget and its ``--set`` overrides (for the
    classical planner, which trains nothing, ``episodes`` is 0 and the overrides are the
    environment's)."""

    scenario: str
    method: str  # a learned method, or a name of PLANNERS
    episodes: int
    eval_episodes: int
    overrides: str  # canonical JSON of the overrides, so that settings can be compared
    evaluated: str = ""  # an evaluation under other fields (records' evals), "" for the own

    def label(self) -> str:
        pairs = json.loads(self.overrides)
        parts = [f"`{k}={json.dumps(v)}`" for k, v in sorted(pairs.items())]
        if self.method in PLANNERS:
            if self.eval_episodes != EVAL_EPISODES:
                parts.append(f"{self.eval_episodes} evaluated")
        elif (self.episodes, self.eval_episodes) != (TABLE1_EPISODES, EVAL_EPISODES):
            parts.append(f"{self.episodes:,} episodes, {self.eval_episodes} evaluated")
        label = ", ".join(parts) or "defaults"
        return f"{label}; **evaluated with `{self.evaluated}`**" if self.evaluated else label


def gather(
    data: Path,
) -> tuple[dict[Settings, dict[int, tuple[dict[str, Any], str]]], list[Path]]:
    """{settings: {seed: (record, report name)}} of every current record, the planner's
    included, and the stale records' paths. A seed recorded by two reports under the same
    settings counts once (the later finished)."""
    rows: dict[Settings, dict[int, tuple[dict[str, Any], str]]] = {}
    stale: list[Path] = []
    for folder in sorted(f for f in data.iterdir() if f.is_dir()):  # one per report
        for path, record in records_in(folder, planners=True):
            spec = record["spec"]
            if not is_current(spec):
                stale.append(path)
                continue
            for evaluated in ["", *record.get("evals", {})]:
                key = Settings(
                    spec["scenario"],
                    spec.get("method") or spec["name"],
                    spec.get("episodes", 0),
                    spec["eval_episodes"],
                    json.dumps(spec["overrides"], sort_keys=True),
                    evaluated,
                )
                seeds = rows.setdefault(key, {})
                earlier = seeds.get(spec["seed"])
                if earlier is None or earlier[0].get("finished", "") < record.get("finished", ""):
                    seeds[spec["seed"]] = (record, folder.name)
    return rows, stale


def write_summary(data: Path, path: Path) -> int:
    """Write the page; returns the number of rows."""
    rows, stale = gather(data)
    method_order = {m: i for i, m in enumerate([*METHODS, *PLANNERS])}
    keys = sorted(
        rows,
        key=lambda k: (
            scenario_rank(k.scenario),
            method_order[k.method],
            k.overrides != "{}",
            k.label(),
        ),
    )
    docs = path.parent
    lines = [
        "# Every recorded run, by settings\n",
        "Written by `swarmdeck summary` from the records under "
        f"[{_link(data, docs)}/]({_link(data, docs)}/): every report's runs on one page, "
        "one row per method and settings. Each cell is the mean over seeds of the per-seed "
        "evaluation means, ± the 95 % interval over seeds (none for one seed); `maddpg+local` "
        "is MADDPG with CMD-MADDPG's global+local reward. Settings are the runs' `--set` "
        "overrides; *defaults* means none, and a budget other than the paper's (20,000 "
        "episodes, 200 evaluated) is named. A row *evaluated with* `field=value` is the same "
        "runs judged again under those environment fields on the same evaluation seeds "
        "(`reproduce --eval-set`; e.g. `threat_shield=false`: a policy trained with the "
        "shield, flown without it). The classical planner's rows come from its "
        "evaluations on the seeds of the learners it was reported beside, and its settings are "
        "the environment's alone (it trains nothing: no training minutes); the plots are in "
        "each report. What each probe was for: [experiments.md](experiments.md).",
    ]
    scenario = None
    for key in keys:
        if key.scenario != scenario:
            scenario = key.scenario
            lines += [
                f"\n## {scenario}\n",
                "| method | settings | seeds | "
                + " | ".join(name for _, name in COLUMNS)
                + " | train min | report |",
                "|---|---|---|" + "---|" * len(COLUMNS) + "---|---|",
            ]
        by_seed = rows[key]
        records = [by_seed[s][0] for s in sorted(by_seed)]
        reports = sorted({report for _, report in by_seed.values()})
        cells = [
            format_interval(interval([_figure(r, key.evaluated, m) for r in records]))
            for m, _ in COLUMNS
        ]
        minutes = (
            "—"
            if key.method in PLANNERS
            else format_interval(interval([r["train"]["wall_s"] / 60 for r in records]), 1)
        )
        links = ", ".join(
            f"[{name}]({_link(data.parent / f'{name}.md', docs)})" for name in reports
        )
        lines.append(
            f"| {key.method} | {key.label()} | {len(records)} | "
            + " | ".join(cells)
            + f" | {minutes} | {links} |"
        )
    if stale:
        lines += [
            "",
            f"Left out: {len(stale)} record(s) made under other defaults or an older record "
            "format: " + ", ".join(f"`{_link(p, docs)}`" for p in stale) + ".",
        ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return len(keys)


def _figure(record: dict[str, Any], evaluated: str, metric: str) -> float:
    """A record's mean of ``metric`` in its evaluation named ``evaluated`` ("" its own)."""
    found = evaluation(record, evaluated)
    assert found is not None  # gather keys only the evaluations a record has
    return float(found[metric]["mean"])


def _link(target: Path, docs: Path) -> str:
    return Path(os.path.relpath(target, docs)).as_posix()


def main(argv: list[str] | None = None) -> int:
    """``swarmdeck summary``."""
    parser = argparse.ArgumentParser(prog="swarmdeck summary")
    parser.add_argument("--data", default="docs/data", help="the reports' record folders")
    parser.add_argument("--report", default="docs/summary.md")
    args = parser.parse_args(argv)
    data = Path(args.data)
    if not data.is_dir():
        raise ValueError(f"data: no folder {data}")
    n = write_summary(data, Path(args.report))
    print(f"summary: {n} rows -> {args.report}")
    return 0
