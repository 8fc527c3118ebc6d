"""The learners and the classical planner, looked up by name.

``LEARNERS`` maps an algorithm's name to its learner class and ``CONFIGS`` to its config
dataclass; the command line, the trainer and the server all go through these two tables.
"""

from typing import Any

from swarmdeck.algos.cmd_maddpg import CMDMADDPG, CmdMaddpgConfig
from swarmdeck.algos.maddpg import MADDPG, MaddpgConfig
from swarmdeck.config import with_overrides
from swarmdeck.env.config import EnvConfig

LEARNERS: dict[str, type[MADDPG]] = {"maddpg": MADDPG, "cmd-maddpg": CMDMADDPG}
CONFIGS: dict[str, type[MaddpgConfig]] = {"maddpg": MaddpgConfig, "cmd-maddpg": CmdMaddpgConfig}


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
