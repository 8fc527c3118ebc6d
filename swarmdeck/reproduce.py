"""The paper's comparison, end to end: train, evaluate, tabulate, plot -> docs/results.md.

For each scenario: MADDPG and CMD-MADDPG trained over seeds, then evaluated with their
deterministic policies; the classical planner with full and with incomplete information on
the same evaluation seeds. Tables give mean ± 95 % interval over seeds; plots follow the
paper's Figs. 4-7. ``--episodes`` and ``--seeds`` shrink the budget for a quick run, and the
report says which budget produced it.
"""

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from swarmdeck.algos import learner_config
from swarmdeck.algos.configs import CmdMaddpgConfig
from swarmdeck.config import field_types, parse_assignment
from swarmdeck.env.config import EnvConfig, scenario_config
from swarmdeck.evaluate import HEADLINE, evaluate, interval
from swarmdeck.train import FileReporter, TrainSpec, train

# Learned methods: name -> (algorithm, overrides). "maddpg+local" is the reward ablation:
# MADDPG given CMD-MADDPG's global+local reward, to tell the reward's share of any gain from
# the memory driver's and the delta critic's.
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "maddpg": ("maddpg", {}),
    "cmd-maddpg": ("cmd-maddpg", {}),
    "maddpg+local": ("maddpg", {"reward_mode": "global+local"}),
}
COLOURS = {"maddpg": "#0072B2", "cmd-maddpg": "#D55E00", "maddpg+local": "#009E73"}
COLUMNS = (*HEADLINE, "decision_ms")


def _mean_over_seeds(reports: list[dict[str, Any]], metric: str) -> dict[str, float]:
    return interval([r[metric]["mean"] for r in reports])


def _cell(figure: dict[str, float]) -> str:
    return f"{figure['mean']:.3f} ± {figure['ci95']:.3f}"


def run_scenario(
    scenario: str,
    seeds: list[int],
    episodes: int,
    eval_episodes: int,
    out: Path,
    overrides: dict[str, Any],
    methods: list[str],
    resume: bool = False,
) -> dict[str, Any]:
    """Train and evaluate every method on one scenario; returns the rows of its table."""
    rows: dict[str, Any] = {}
    for method in methods:
        algo, extra = METHODS[method]
        reports, walls = [], []
        for seed in seeds:
            folder = out / scenario / method / f"seed{seed}"
            spec = TrainSpec(
                algo=algo,
                scenario=scenario,
                seed=seed,
                overrides={**overrides, **extra, "episodes": episodes},
                out=folder,
            )
            reporter = FileReporter(folder, episodes, quiet=True)
            try:
                summary = train(spec, reporter, resume=resume)
            finally:
                reporter.close()
            walls.append(summary["wall_s"])
            reports.append(evaluate(eval_episodes, checkpoint=folder, seed=10_000 + seed))
        rows[method] = {m: _mean_over_seeds(reports, m) for m in COLUMNS}
        rows[method]["train_wall_s"] = interval(walls)
    for full in (True, False):
        reports = [
            evaluate(
                eval_episodes,
                algo="classical",
                scenario=scenario,
                seed=10_000 + seed,
                overrides={
                    **{k: v for k, v in overrides.items() if k in EnvConfig.__dataclass_fields__},
                    "full_information": full,
                },
            )
            for seed in seeds
        ]
        name = "classical (full information)" if full else "classical (incomplete information)"
        rows[name] = {m: _mean_over_seeds(reports, m) for m in COLUMNS}
        rows[name]["train_wall_s"] = {"mean": 0.0, "ci95": 0.0, "n": len(seeds)}
    return rows


def curves(folder: Path, metric: str, window: int) -> list[float]:
    """A metric's moving average over episodes from one run's metrics.jsonl."""
    values = [json.loads(line)[metric] for line in (folder / "metrics.jsonl").open()]
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v - (values[i - window] if i >= window else 0.0)
        out.append(total / min(i + 1, window))
    return out


def image_tag(scenario: str, report: Path) -> str:
    """The pictures' name stem: the scenario, set apart by the report's name unless it is
    results.md, so that two reports never overwrite each other's pictures."""
    suffix = report.stem.removeprefix("results").lstrip("-")
    if not suffix:
        return scenario
    return suffix if suffix.startswith(scenario) else f"{suffix}-{scenario}"


def plot_scenario(
    scenario: str, seeds: list[int], out: Path, images: Path, methods: list[str], report: Path
) -> list[Path]:
    """Figs. 4-6 analogues: TEC and global reward against episodes, mean and seed band."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    written = []
    for metric, label in (("tec", "TEC per episode"), ("reward", "global reward")):
        fig = Figure(figsize=(6, 3.4))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for method in methods:
            runs = [curves(out / scenario / method / f"seed{s}", metric, 100) for s in seeds]
            length = min(len(r) for r in runs)
            mean = [sum(r[i] for r in runs) / len(runs) for i in range(length)]
            low = [min(r[i] for r in runs) for i in range(length)]
            high = [max(r[i] for r in runs) for i in range(length)]
            x = list(range(length))
            ax.plot(x, mean, color=COLOURS[method], label=method)
            ax.fill_between(x, low, high, color=COLOURS[method], alpha=0.2, linewidth=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(label + " (100-episode mean)")
        ax.set_title(f"{scenario}: {label}, mean and min-max over {len(seeds)} seeds")
        ax.legend()
        fig.tight_layout()
        path = images / f"{image_tag(scenario, report)}-{metric}.png"
        fig.savefig(path, dpi=110)
        written.append(path)
    return written


def _above(a: dict[str, Any], b: dict[str, Any], metric: str) -> bool:
    """a's metric is above b's with non-overlapping 95 % intervals."""
    return bool(a[metric]["mean"] - a[metric]["ci95"] > b[metric]["mean"] + b[metric]["ci95"])


def _acting(learner: Any) -> Any:
    """A learner's deterministic policy as a function of the env."""
    return lambda env: learner.act(env.obs)


def plot_trajectories(
    scenario: str, seed: int, out: Path, images: Path, methods: list[str], report: Path
) -> list[Path]:
    """Fig. 7 analogue: every method flies one episode from the same initial condition."""
    from swarmdeck.algos.classical import ClassicalPlanner
    from swarmdeck.algos.configs import ClassicalConfig
    from swarmdeck.env import make
    from swarmdeck.env.render import record_episode, render_frames
    from swarmdeck.evaluate import load_learner

    written = []
    for method in (*methods, "classical"):
        env = make(scenario, n_envs=1, seed=777, auto_reset=False)
        if method == "classical":
            planner = ClassicalPlanner(ClassicalConfig(), env.config)
            policy = planner.act
        else:
            learner, _ = load_learner(out / scenario / method / f"seed{seed}")
            learner.begin(1)
            policy = _acting(learner)

        frames = record_episode(env, policy)
        path = images / f"{image_tag(scenario, report)}-trajectories-{method}.png"
        render_frames(frames, env.config, path, title=f"{scenario}, {method}: one episode")
        written.append(path)
    return written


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
    if min(rows[m]["capture_rate"]["n"] for m in learned) < 2:
        verdicts.append("with one seed, no comparison between the learners is claimed")
    else:
        for other in ("maddpg", "maddpg+local"):
            if "cmd-maddpg" in rows and other in rows:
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
    args: argparse.Namespace,
    command: str,
    images: dict[str, list[Path]],
    path: Path,
    elapsed: float,
) -> None:
    """docs/results.md from the measured rows; the verdicts are computed, not written."""
    lines = [
        "# Reproduction results\n",
        f"Produced by `{command}` in {elapsed / 60:.1f} min on this machine (2 CPU cores).",
        f"Budget: {args.episodes} training episodes per run (the paper's Table 1: 20,000), "
        f"seeds {args.seeds}, {args.eval_episodes} evaluation episodes per seed.",
        "Each learner is trained with its defaults (docs/algorithms.md)"
        + (f" and the settings {args.set}" if args.set else "")
        + "; `maddpg+local` is MADDPG with CMD-MADDPG's global+local reward (the reward",
        "ablation). Each is evaluated with its",
        "deterministic policy on fresh seeded episodes; each table cell is the mean over seeds",
        "of the per-seed means, ± the 95 % interval over seeds. The classical planner is",
        "evaluated on the same evaluation seeds. Trajectory pictures: seed "
        f"{args.seeds[0]}'s policies from one initial condition (env seed 777).",
        "What we tried, and how we read these results: [experiments.md](experiments.md).",
    ]
    siblings = sorted(
        q.name for q in path.parent.glob("results*.md") if q.resolve() != path.resolve()
    )
    if siblings:
        lines.append("Other reports: " + ", ".join(f"[{n}]({n})" for n in siblings) + ".")
    lines.append("")
    for scenario, rows in results.items():
        lines += [
            f"## {scenario}\n",
            "| method | capture rate | TEC | UAV-UAV conflicts | efficiency | reward | "
            "decision ms | train wall s |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for method, row in rows.items():
            cells = [_cell(row[m]) for m in COLUMNS] + [_cell(row["train_wall_s"])]
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append(_verdicts(rows))
        for image in images.get(scenario, []):
            lines.append(f"![{image.stem}](img/{image.name})\n")
    path.write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    """``swarmdeck reproduce``."""
    parser = argparse.ArgumentParser(prog="swarmdeck reproduce")
    parser.add_argument("--scenarios", nargs="+", default=["3a2o", "5a5o", "7a5o", "10a5o"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--out", default="runs/reproduce")
    parser.add_argument("--report", default="docs/results.md")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue each run from its checkpoint under --out (finished runs are kept)",
    )
    parser.add_argument(
        "--methods", nargs="+", choices=list(METHODS), default=list(METHODS), metavar="METHOD"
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
    types = {**field_types(EnvConfig), **field_types(CmdMaddpgConfig)}
    overrides = dict(parse_assignment(pair, types) for pair in args.set)
    env_fields = set(EnvConfig.__dataclass_fields__)
    for method in args.methods:  # validate everything before hours of training
        algo, extra = METHODS[method]
        learner_config(algo, {**overrides, **extra})
    for scenario in args.scenarios:
        scenario_config(scenario, **{k: v for k, v in overrides.items() if k in env_fields})
    start = time.perf_counter()
    out, report = Path(args.out), Path(args.report)
    images_dir = report.parent / "img"
    images_dir.mkdir(parents=True, exist_ok=True)
    results, images = {}, {}
    for scenario in args.scenarios:
        results[scenario] = run_scenario(
            scenario,
            args.seeds,
            args.episodes,
            args.eval_episodes,
            out,
            overrides,
            args.methods,
            args.resume,
        )
        images[scenario] = plot_scenario(
            scenario, args.seeds, out, images_dir, args.methods, report
        )
        images[scenario] += plot_trajectories(
            scenario, args.seeds[0], out, images_dir, args.methods, report
        )
    command = "swarmdeck reproduce " + " ".join(
        [
            f"--scenarios {' '.join(args.scenarios)}",
            f"--seeds {' '.join(map(str, args.seeds))}",
            f"--episodes {args.episodes}",
            f"--eval-episodes {args.eval_episodes}",
            f"--methods {' '.join(args.methods)}",
            *(f"--set {pair}" for pair in args.set),
        ]
    )
    write_report(results, args, command, images, report, time.perf_counter() - start)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    finite = all(
        math.isfinite(row["reward"]["mean"]) for rows in results.values() for row in rows.values()
    )
    return 0 if finite else 1


if __name__ == "__main__":
    raise SystemExit(main())
