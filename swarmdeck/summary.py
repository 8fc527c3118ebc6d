"""Every recorded run of every report on one page: ``swarmdeck summary`` -> docs/summary.md.

Each report of ``swarmdeck reproduce`` covers one set of settings (its ``--set`` and budget),
so the probes of an experiment each have their own report. This page reads the records of
all of them and puts the settings in a column: one table per scenario, one row per method
and settings, with the means ± 95 % intervals over seeds. It trains and evaluates nothing;
the classical planner's rows are in each report, beside the learners they were evaluated
with. A record that no longer stands for its run (made under other defaults) is left out
and named.
"""

import argparse
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmdeck.env.config import SCENARIOS
from swarmdeck.evaluate import interval
from swarmdeck.records import METHODS, is_current

#: The paper's budget (training episodes, evaluation episodes), reproduce's default: a row
#: under another budget names it.
TABLE1 = (20_000, 200)
COLUMNS = (
    ("capture_rate", "capture rate"),
    ("tec", "TEC"),
    ("uav_conflicts", "UAV-UAV conflicts"),
    ("reward", "reward"),
)


@dataclass(frozen=True)
class Settings:
    """What sets one row apart: the method, its budget and its ``--set`` overrides."""

    scenario: str
    method: str
    episodes: int
    eval_episodes: int
    overrides: str  # canonical JSON of the overrides, so that settings can be compared

    def label(self) -> str:
        pairs = json.loads(self.overrides)
        parts = [f"`{k}={json.dumps(v)}`" for k, v in sorted(pairs.items())]
        if (self.episodes, self.eval_episodes) != TABLE1:
            parts.append(f"{self.episodes:,} episodes, {self.eval_episodes} evaluated")
        return ", ".join(parts) or "defaults"


def records_of(data: Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every record under ``data`` (``<report>/<scenario>/<method>/seed<k>.json``)."""
    for path in sorted(data.glob("*/*/*/seed*.json")):
        yield path, json.loads(path.read_text())


def gather(
    data: Path,
) -> tuple[dict[Settings, dict[int, tuple[dict[str, Any], str]]], list[Path]]:
    """{settings: {seed: (record, report name)}} of every current record, and the stale
    records' paths. A seed recorded by two reports under the same settings counts once (the
    later finished)."""
    rows: dict[Settings, dict[int, tuple[dict[str, Any], str]]] = {}
    stale: list[Path] = []
    for path, record in records_of(data):
        spec = record.get("spec", {})
        if spec.get("method") not in METHODS:
            continue
        if not is_current(spec):
            stale.append(path)
            continue
        key = Settings(
            spec["scenario"],
            spec["method"],
            spec["episodes"],
            spec["eval_episodes"],
            json.dumps(spec["overrides"], sort_keys=True),
        )
        report = path.parents[2].name
        seeds = rows.setdefault(key, {})
        earlier = seeds.get(spec["seed"])
        if earlier is None or earlier[0].get("finished", "") < record.get("finished", ""):
            seeds[spec["seed"]] = (record, report)
    return rows, stale


def _cell(values: list[float], digits: int = 3) -> str:
    """Mean ± 95 % interval; a single seed has no interval, and shows none."""
    figure = interval(values)
    if figure["n"] < 2:
        return f"{figure['mean']:.{digits}f}"
    return f"{figure['mean']:.{digits}f} ± {figure['ci95']:.{digits}f}"


def write_summary(data: Path, path: Path) -> int:
    """Write the page; returns the number of rows."""
    rows, stale = gather(data)
    method_order = {m: i for i, m in enumerate(METHODS)}
    scenario_order = {s: i for i, s in enumerate(SCENARIOS)}
    keys = sorted(
        rows,
        key=lambda k: (
            scenario_order.get(k.scenario, len(scenario_order)),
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
        "episodes, 200 evaluated) is named. The classical planner's rows, and the plots, are "
        "in each report. What each probe was for: [experiments.md](experiments.md).",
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
        cells = [_cell([r["eval"][m]["mean"] for r in records]) for m, _ in COLUMNS]
        minutes = _cell([r["train"]["wall_s"] / 60 for r in records], digits=1)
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
