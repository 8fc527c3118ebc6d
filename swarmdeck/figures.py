"""The report's pictures: the training curves of the paper's Figs. 4-6 and the trajectories
of Fig. 7, each named so that two reports never overwrite each other's."""

from pathlib import Path
from typing import Any

from swarmdeck.env.config import EnvConfig, scenario_config
from swarmdeck.records import CURVE_BLOCK

COLOURS = {"maddpg": "#0072B2", "cmd-maddpg": "#D55E00", "maddpg+local": "#009E73"}
#: The initial condition every method's recorded episode starts from (Fig. 7).
TRAJECTORY_SEED = 777


def record_trajectory(
    scenario: str, overrides: dict[str, Any], folder: Path | None
) -> list[dict[str, Any]]:
    """One episode from the fixed initial condition: a trained run's deterministic policy
    (``folder``) or the classical planner (None)."""
    from swarmdeck.algos.classical import ClassicalPlanner
    from swarmdeck.algos.configs import ClassicalConfig
    from swarmdeck.env import make
    from swarmdeck.env.render import record_episode
    from swarmdeck.evaluate import load_learner

    env_fields = set(EnvConfig.__dataclass_fields__)
    env_overrides = {k: v for k, v in overrides.items() if k in env_fields}
    if folder is None:
        env = make(scenario, n_envs=1, seed=TRAJECTORY_SEED, auto_reset=False, **env_overrides)
        planner = ClassicalPlanner(ClassicalConfig(), env.config)
        return record_episode(env, planner.act)
    learner, saved = load_learner(folder)
    env = make(scenario, n_envs=1, seed=TRAJECTORY_SEED, auto_reset=False, **saved["env_config"])
    learner.begin(1)
    return record_episode(env, lambda e: learner.act(e.obs))


def image_tag(scenario: str, report: Path) -> str:
    """The pictures' name stem: the scenario, set apart by the report's name unless it is
    results.md, so that two reports never overwrite each other's pictures."""
    suffix = report.stem.removeprefix("results").lstrip("-")
    if not suffix:
        return scenario
    if suffix.startswith(scenario) and suffix != scenario:  # results-3a2o-table1.md
        return suffix
    return f"{suffix}-{scenario}"  # results-5a5o.md's 5a5o is not results.md's


def plot_scenario(
    scenario: str, by_method: dict[str, list[dict[str, Any]]], images: Path, report: Path
) -> list[Path]:
    """Figs. 4-6 analogues: TEC and global reward against episodes, mean and seed band."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    written = []
    for metric, label in (("tec", "TEC per episode"), ("reward", "global reward")):
        fig = Figure(figsize=(6, 3.4))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for method, recs in by_method.items():
            runs = [r["curves"][metric] for r in recs]
            block = recs[0]["curves"]["block"]
            length = min(len(r) for r in runs)
            x = [(i + 1) * block for i in range(length)]
            mean = [sum(r[i] for r in runs) / len(runs) for i in range(length)]
            low = [min(r[i] for r in runs) for i in range(length)]
            high = [max(r[i] for r in runs) for i in range(length)]
            ax.plot(x, mean, color=COLOURS[method], label=f"{method} ({len(runs)} seeds)")
            ax.fill_between(x, low, high, color=COLOURS[method], alpha=0.2, linewidth=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{label} ({CURVE_BLOCK}-episode mean)")
        ax.set_title(f"{scenario}: {label}, mean and min-max over seeds")
        ax.legend()
        fig.tight_layout()
        path = images / f"{image_tag(scenario, report)}-{metric}.png"
        fig.savefig(path, dpi=110)
        written.append(path)
    return written


def plot_trajectories(
    scenario: str,
    by_method: dict[str, list[dict[str, Any]]],
    overrides: dict[str, Any],
    images: Path,
    report: Path,
) -> list[Path]:
    """Fig. 7 analogue: every method's recorded episode from the same initial condition
    (the lowest seed's policy), and the classical planner's."""
    from swarmdeck.env.render import render_frames

    env_fields = set(EnvConfig.__dataclass_fields__)
    config = scenario_config(scenario, **{k: v for k, v in overrides.items() if k in env_fields})
    flights = {m: (recs[0]["trajectory"], recs[0]["spec"]["seed"]) for m, recs in by_method.items()}
    flights["classical"] = (record_trajectory(scenario, overrides, None), None)
    written = []
    for method, (frames, seed) in flights.items():
        who = method if seed is None else f"{method} (seed {seed})"
        path = images / f"{image_tag(scenario, report)}-trajectories-{method}.png"
        render_frames(frames, config, path, title=f"{scenario}, {who}: one episode")
        written.append(path)
    return written
