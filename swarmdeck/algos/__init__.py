"""The learners and the classical planner, looked up by name.

``CONFIGS`` maps an algorithm's name to its config dataclass and ``LEARNERS`` to its learner
class; the command line, the trainer and the server all go through these tables. This module
and ``configs`` are torch-free (the server validates runs with them); ``LEARNERS`` imports the
torch code when first used.
"""

from typing import TYPE_CHECKING, Any

from swarmdeck.algos.configs import ClassicalConfig, CmdMaddpgConfig, MaddpgConfig
from swarmdeck.config import with_overrides
from swarmdeck.env.config import EnvConfig

if TYPE_CHECKING:
    from swarmdeck.algos.maddpg import MADDPG

    LEARNERS: dict[str, type[MADDPG]]

__all__ = ["CONFIGS", "LEARNERS", "ClassicalConfig", "learner_config"]

CONFIGS: dict[str, type[MaddpgConfig]] = {"maddpg": MaddpgConfig, "cmd-maddpg": CmdMaddpgConfig}


def __getattr__(name: str) -> Any:
    if name == "LEARNERS":
        from swarmdeck.algos.cmd_maddpg import CMDMADDPG
        from swarmdeck.algos.maddpg import MADDPG

        learners: dict[str, type[MADDPG]] = {"maddpg": MADDPG, "cmd-maddpg": CMDMADDPG}
        globals()["LEARNERS"] = learners
        return learners
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def learner_config(algo: str, overrides: dict[str, Any]) -> tuple[MaddpgConfig, dict[str, Any]]:
    """Split ``overrides`` into the algorithm's config and the environment's fields."""
    if algo not in CONFIGS:
        raise ValueError(f"algo: unknown algorithm {algo!r}; known: {', '.join(CONFIGS)}")
    cls = CONFIGS[algo]
    algo_fields = set(cls.__dataclass_fields__)
    env_fields = set(EnvConfig.__dataclass_fields__)
    unknown = sorted(set(overrides) - algo_fields - env_fields)
    if unknown:
        raise ValueError(f"unknown field(s) {', '.join(unknown)} for {algo} or the environment")
    config = with_overrides(cls(), {k: v for k, v in overrides.items() if k in algo_fields})
    env_overrides = {k: v for k, v in overrides.items() if k in env_fields}
    return config, env_overrides
