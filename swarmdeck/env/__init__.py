"""The batched multi-UAV environment and its PettingZoo view.

    from swarmdeck.env import make
    env = make("3a2o", n_envs=1024, seed=0)
    out = env.step(torch.zeros(1024, env.n_uavs, 2))

Only this package's config module is torch-free; ``make`` and ``parallel_env`` import the
torch code when called.
"""

from typing import TYPE_CHECKING, Any

from swarmdeck.env.config import SCENARIOS, EnvConfig, scenario_config

if TYPE_CHECKING:
    import torch

    from swarmdeck.env.core import UAVSwarmEnv
    from swarmdeck.env.pettingzoo import UAVParallelEnv

__all__ = ["SCENARIOS", "EnvConfig", "make", "parallel_env", "scenario_config"]


def make(
    scenario: str = "3a2o",
    n_envs: int = 1,
    device: "str | torch.device" = "cpu",
    seed: int | None = None,
    auto_reset: bool = True,
    compile: bool = False,
    **overrides: Any,
) -> "UAVSwarmEnv":
    """The batched env of a named scenario; ``overrides`` set any EnvConfig field."""
    from swarmdeck.env.core import UAVSwarmEnv

    config = scenario_config(scenario, **overrides)
    return UAVSwarmEnv(
        config, n_envs=n_envs, device=device, seed=seed, auto_reset=auto_reset, compile=compile
    )


def parallel_env(
    scenario: str = "3a2o", seed: int | None = None, **overrides: Any
) -> "UAVParallelEnv":
    """A PettingZoo ``ParallelEnv`` over one environment of a named scenario."""
    from swarmdeck.env.pettingzoo import UAVParallelEnv

    return UAVParallelEnv(scenario_config(scenario, **overrides), seed=seed)
