"""Helpers for building hand-made battlefields in the environment tests."""

from typing import Any

import torch

from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv


def still_world(**overrides: Any) -> dict[str, Any]:
    """Overrides for a deterministic world: targets that stand still, no position noise."""
    return {
        "target_max_speed": 0.0,
        "target_min_speed": 0.0,
        "target_turn_prob": 0.0,
        "target_position_noise": 0.0,
        **overrides,
    }


def hand_env(
    uav_pos: list[list[float]],
    target_pos: list[list[float]],
    threat_pos: list[list[float]] | None = None,
    uav_heading: list[float] | None = None,
    **overrides: Any,
) -> UAVSwarmEnv:
    """One environment with every entity placed by hand (positions as [x, y] lists)."""
    threats = threat_pos or []
    env = make(
        "3a2o",
        n_envs=1,
        seed=0,
        auto_reset=False,
        **{
            "n_uavs": len(uav_pos),
            "n_targets": len(target_pos),
            "n_threats": len(threats),
            **still_world(**overrides),
        },
    )
    env.place(
        uav_pos=torch.tensor([uav_pos]),
        uav_heading=torch.tensor([uav_heading or [0.0] * len(uav_pos)]),
        target_pos=torch.tensor([target_pos]),
        threat_pos=torch.tensor([threats]).reshape(1, len(threats), 2),
    )
    return env


def act(*commands: tuple[float, float]) -> torch.Tensor:
    """Actions (1, N, 2) for one environment from (speed, turn) commands."""
    return torch.tensor([list(commands)], dtype=torch.float32)


HOVER = (-1.0, 0.0)
