"""Is a change faster? The trainer of two source trees, timed in turns in the same run.

    git worktree add --detach /tmp/base HEAD~1
    .venv/bin/python bench/train_ab.py --baseline /tmp/base [--rounds 2] [--json PATH]

Each round times ``bench/train_throughput.py``'s trainer slice (``--warmup-episodes`` untimed,
then ``--episodes`` timed, on 3a2o with the default configs, one torch thread) once with the
baseline tree's ``swarmdeck`` and once with the candidate's (this checkout by default), for
each algorithm, the two taking turns so that a change in the machine's load falls on both.
The child imports ``swarmdeck`` from the tree named (its folder first on ``PYTHONPATH``) and
says which file it imported, which is checked. The ratio is candidate ÷ baseline
transitions/s, the median of the rounds'. Nothing here checks that the two compute the same
numbers: that is the tests' work.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path
from typing import Any

from machine import log, machine
from train_throughput import ALGOS, ROOT, run_child

SLICE = Path(__file__).resolve().parent / "train_throughput.py"


def slice_of(tree: Path, algo: str, args: argparse.Namespace) -> dict[str, Any]:
    """One trainer slice with ``tree``'s swarmdeck; raises if another one was imported."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    result = run_child(
        [
            str(SLICE),
            f"--child={algo}",
            "--threads=1",
            f"--warmup-episodes={args.warmup_episodes}",
            f"--episodes={args.episodes}",
            "--no-full-checkpoint",
        ],
        Path(sys.executable),
        env=env,
    )
    imported = Path(result["swarmdeck_source"]).resolve()
    if not imported.is_relative_to(tree.resolve()):
        raise RuntimeError(f"asked for {tree}'s swarmdeck, the child imported {imported}")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="a tree with swarmdeck/")
    parser.add_argument("--candidate", type=Path, default=ROOT, help="default: this checkout")
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--warmup-episodes", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=1024, help="timed")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    trees = {"baseline": args.baseline, "candidate": args.candidate}
    for name, tree in trees.items():
        if not (tree / "swarmdeck" / "__init__.py").is_file():
            parser.error(f"--{name}: {tree} holds no swarmdeck package")

    info = machine()
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {
        a: {name: [] for name in trees} for a in args.algos
    }
    for k in range(args.rounds):
        for algo in args.algos:
            for name, tree in trees.items():
                result = slice_of(tree, algo, args)
                runs[algo][name].append(result)
                log(
                    f"round {k + 1} {algo} {name}: {result['transitions_per_s']:,.0f} "
                    f"transitions/s (others' CPU {result['others_cpu']:.0%})"
                )
    info["load_average_end"] = list(os.getloadavg())

    out = [
        "# Trainer A/B (CPU, one torch thread)",
        "",
        f"Machine: nproc {info['nproc']}, {info['cpu_model']}; torch {info['torch']}. Load "
        "average at start " + "/".join(f"{x:.2f}" for x in info["load_average_start"]) + ", "
        "at end " + "/".join(f"{x:.2f}" for x in info["load_average_end"]) + ".",
        f"Baseline {args.baseline}, candidate {args.candidate}; {args.rounds} rounds of "
        f"{args.episodes} episodes timed after {args.warmup_episodes}.",
        "",
        "| algo | baseline transitions/s | candidate transitions/s | candidate ÷ baseline | "
        "others' CPU |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    figures: dict[str, Any] = {}
    for algo, by_tree in runs.items():
        rates = {n: [r["transitions_per_s"] for r in rs] for n, rs in by_tree.items()}
        ratio = statistics.median(
            c / b for b, c in zip(rates["baseline"], rates["candidate"], strict=True)
        )
        others = [r["others_cpu"] for rs in by_tree.values() for r in rs]
        out.append(
            f"| {algo} | {' / '.join(f'{x:,.0f}' for x in rates['baseline'])} | "
            f"{' / '.join(f'{x:,.0f}' for x in rates['candidate'])} | {ratio:.2f}× | "
            f"{min(others):.0%}-{max(others):.0%} |"
        )
        figures[algo] = {"transitions_per_s": rates, "ratio": ratio}
    print("\n".join(out), flush=True)
    if args.json:
        payload = {"machine": info, "args": {k: str(v) for k, v in vars(args).items()}}
        payload["figures"] = figures
        payload["runs"] = runs
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
