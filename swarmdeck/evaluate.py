"""Evaluation: a trained checkpoint or the classical planner on fresh episodes, with the
deterministic policy, reported as means with 95 % intervals."""

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from swarmdeck.algos import LEARNERS, learner_config
from swarmdeck.algos.classical import ClassicalPlanner
from swarmdeck.algos.configs import ClassicalConfig
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.config import with_overrides
from swarmdeck.env import make
from swarmdeck.env.config import SCENARIOS, EnvConfig, evaluation_fields
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.train import CHECKPOINT

#: The figures ``swarmdeck eval --json`` always reports.
HEADLINE = ("capture_rate", "tec", "uav_conflicts", "efficiency", "reward")

Policy = Callable[[UAVSwarmEnv], Tensor]


#: Student's t quantiles t_0.975(df) for df = 1..30: the half-width of a two-sided 95 %
#: interval in standard errors (the dashboard's seed bands use the same table).
T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip
Z975 = 1.959963984540054  # the normal quantile: t_0.975 as df grows


def t975(df: int) -> float:
    """t_0.975 with ``df`` degrees of freedom: the table to 30, then the Cornish-Fisher
    expansion about the normal quantile (off by under 1e-5 there)."""
    if df < 1:
        raise ValueError(f"df: expected integer >= 1, got {df}")
    if df <= len(T975):
        return T975[df - 1]
    z = Z975
    return (
        z
        + (z**3 + z) / (4 * df)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3)
    )


def interval(values: list[float]) -> dict[str, float]:
    """Mean and the half-width of its 95 % interval: Student's t with n - 1 degrees of
    freedom times the standard error, the values taken as independent draws (0 for one
    value). Over a handful of seeds this is what the data allow; the normal quantile 1.96
    would claim 6.5 times too narrow an interval for two seeds and 1.4 times for five."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return {"mean": mean, "ci95": 0.0, "n": n}
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return {"mean": mean, "ci95": t975(n - 1) * math.sqrt(var / n), "n": n}


def format_interval(figure: dict[str, float], digits: int = 3) -> str:
    """An ``interval`` as "mean ± ci95"; a single value has no interval, and shows none."""
    if figure["n"] < 2:
        return f"{figure['mean']:.{digits}f}"
    return f"{figure['mean']:.{digits}f} ± {figure['ci95']:.{digits}f}"


def load_learner(checkpoint: Path, device: str = "cpu") -> tuple[MADDPG, dict[str, Any]]:
    """The learner saved in a run folder (its config.json and checkpoint.pt)."""
    folder = checkpoint if checkpoint.is_dir() else checkpoint.parent
    config_file, weights = folder / "config.json", folder / CHECKPOINT
    if not config_file.exists() or not weights.exists():
        raise ValueError(f"checkpoint: no {CHECKPOINT} and config.json in {folder}")
    saved = json.loads(config_file.read_text())
    algo_config, _ = learner_config(saved["algo"], {**saved["algo_config"], "device": device})
    env_config = with_overrides(EnvConfig(), saved["env_config"])
    learner = LEARNERS[saved["algo"]](algo_config, env_config, seed=saved["seed"])
    # Memory-mapped: the replay in the file (gigabytes on the larger scenarios) is never read.
    state = torch.load(weights, map_location=device, weights_only=True, mmap=True)
    learner.load_state_dict({k: v for k, v in state["learner"].items() if k != "replay"})
    return learner, saved


def run_episodes(
    env: UAVSwarmEnv, policy: Policy, episodes: int, after_step: Callable[[Any], None] | None = None
) -> dict[str, list[float]]:
    """Step until ``episodes`` episodes finished; every metric's per-episode values."""
    collected: dict[str, list[float]] = {}
    finished = 0
    while finished < episodes:
        out = env.step(policy(env))
        if after_step is not None:
            after_step(out)
        if out.episode is None:
            continue
        for i in out.done.nonzero().squeeze(1).tolist():
            if finished >= episodes:
                break
            for name, value in out.episode.items():
                collected.setdefault(name, []).append(float(value[i]))
            finished += 1
    return collected


def decision_ms(policy: Policy, env: UAVSwarmEnv, repeats: int = 200) -> list[float]:
    """Milliseconds for all UAVs of one environment to choose their actions, per step."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        actions = policy(env)
        times.append((time.perf_counter() - start) * 1e3)
        env.step(actions)
    return times


def evaluate(
    episodes: int,
    checkpoint: Path | None = None,
    algo: str | None = None,
    scenario: str | None = None,
    seed: int = 12345,
    overrides: dict[str, Any] | None = None,
    n_envs: int = 128,
) -> dict[str, Any]:
    """Evaluate a checkpoint (deterministic actor) or the classical planner."""
    overrides = dict(overrides or {})
    if checkpoint is not None:
        learner, saved = load_learner(checkpoint)
        env_overrides = evaluation_fields(saved["env_config"], overrides)
        if scenario is not None:
            sizes = {k: v for k, v in SCENARIOS[scenario].items() if env_overrides[k] != v}
            if sizes:
                raise ValueError(
                    f"scenario: the checkpoint was trained with {saved['env_config']['n_uavs']} "
                    f"UAVs, {saved['env_config']['n_targets']} targets and "
                    f"{saved['env_config']['n_threats']} threat zones; {scenario} differs"
                )
        scenario = saved["scenario"]

        def make_policy(env: UAVSwarmEnv) -> Policy:
            learner.begin(env.n_envs)
            return lambda e: learner.act(e.obs)

        after = learner.after_step
        name = saved["algo"]
    elif algo == "classical":
        classical_fields = set(ClassicalConfig.__dataclass_fields__)
        planner_config = with_overrides(
            ClassicalConfig(), {k: v for k, v in overrides.items() if k in classical_fields}
        )
        env_overrides = {k: v for k, v in overrides.items() if k not in classical_fields}
        scenario = scenario or "3a2o"

        def make_policy(env: UAVSwarmEnv) -> Policy:
            planner = ClassicalPlanner(planner_config, env.config)
            return planner.act

        after = None
        name = "classical-full" if planner_config.full_information else "classical"
    else:
        raise ValueError("eval: give --checkpoint DIR, or --algo classical")
    env = make(scenario, n_envs=min(n_envs, episodes), seed=seed, **env_overrides)
    with torch.no_grad():
        values = run_episodes(env, make_policy(env), episodes, after)
        single = make(scenario, n_envs=1, seed=seed + 1, **env_overrides)
        latency = decision_ms(make_policy(single), single)
    report: dict[str, Any] = {"algo": name, "scenario": scenario, "episodes": episodes}
    for metric in HEADLINE:
        report[metric] = interval(values[metric])
    report["decision_ms"] = interval(latency)
    report["all"] = {metric: interval(v) for metric, v in values.items()}
    return report
