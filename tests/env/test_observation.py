"""Incomplete information: what a UAV sees, and what it does not."""

import math

import pytest
import torch

from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.dynamics import obs_layout
from tests.env.conftest import HOVER, act, hand_env


def part(env_obs: torch.Tensor, env: object, name: str) -> list[float]:
    layout = obs_layout(env.config)  # type: ignore[attr-defined]
    return env_obs[layout[name]].tolist()


def test_threat_zone_is_masked_outside_the_sensing_range() -> None:
    # Sensing range 0.4, threat radius 0.09: visible while the centre is within 0.49.
    env = hand_env(
        [[0.0, 0.0], [-0.7, -0.7]], [[0.8, 0.8], [-0.8, 0.8]], threat_pos=[[0.45, 0.0], [0.0, 0.6]]
    )
    obs = env.obs[0, 0]
    assert part(obs, env, "threat_visible") == [1.0, 0.0]
    assert part(obs, env, "threat_offsets") == pytest.approx([0.45, 0.0, 0.0, 0.0])
    far_uav = env.obs[0, 1]
    assert part(far_uav, env, "threat_visible") == [0.0, 0.0]
    assert part(far_uav, env, "threat_offsets") == [0.0, 0.0, 0.0, 0.0]


def test_sensing_range_is_a_config_field() -> None:
    env = hand_env([[0.0, 0.0]], [[0.8, 0.8]], threat_pos=[[0.45, 0.0]], sensing_range=0.3)
    assert part(env.obs[0, 0], env, "threat_visible") == [0.0]


def test_own_state_teammates_and_assigned_target() -> None:
    env = hand_env([[0.1, 0.2], [0.4, -0.2]], [[0.5, 0.5], [-0.5, 0.0]], uav_heading=[0.0, 1.0])
    obs = env.obs[0, 0]
    assert part(obs, env, "own_pos") == pytest.approx([0.1, 0.2])
    assert part(obs, env, "own_heading") == pytest.approx([1.0, 0.0])
    assert part(obs, env, "assigned_offset") == pytest.approx([0.4, 0.3], abs=1e-6)
    assert part(obs, env, "assigned_distance") == pytest.approx([0.5], abs=1e-6)
    assert part(obs, env, "mate_offsets") == pytest.approx([0.3, -0.4], abs=1e-6)
    assert part(obs, env, "target_mine") == [1.0, 0.0]
    assert part(env.obs[0, 1], env, "target_mine") == [0.0, 1.0]


def test_no_target_heading_or_speed_is_observed() -> None:
    """Two worlds that differ only in the targets' headings look identical to the UAVs."""
    obs = []
    for heading in (0, 5):
        env = hand_env([[0.0, 0.0]], [[0.5, 0.5]])
        env.place(target_heading=torch.tensor([[heading]]))
        obs.append(env.obs.clone())
    assert torch.equal(obs[0], obs[1])


def test_fuzzy_positions_are_unbiased_gaussian_noise_of_the_configured_size() -> None:
    env = make("3a2o", n_envs=4096, seed=11, target_position_noise=0.1)
    errors = []
    for _ in range(3):
        env.step(torch.full((4096, 3, 2), -1.0))
        errors.append(env.fuzzy_target_pos - env.target_pos)
    error = torch.cat(errors).reshape(-1, 2)
    assert error.mean(0).abs().max().item() < 0.003
    assert error.std(0).tolist() == pytest.approx([0.1, 0.1], rel=0.02)
    z = error / 0.1
    kurtosis = (z**4).mean(0)
    assert kurtosis.tolist() == pytest.approx([3.0, 3.0], abs=0.15)  # Gaussian, not uniform
    assert abs(torch.corrcoef(error.T)[0, 1].item()) < 0.02


def test_the_fuzzy_position_changes_every_step() -> None:
    env = hand_env([[0.0, 0.0]], [[0.5, 0.5]], target_position_noise=0.05)
    first = env.fuzzy_target_pos.clone()
    env.step(act(HOVER))
    assert not torch.equal(first, env.fuzzy_target_pos)
    assert env.target_pos[0, 0].tolist() == pytest.approx([0.5, 0.5])


def test_threat_ego_features_give_each_zone_ahead_left_and_edge_distance() -> None:
    # UAV 0 heads north (pi/2); zone 0 lies 0.3 east of it (to its right), zone 1 out of range.
    def world(**overrides: bool) -> UAVSwarmEnv:
        return hand_env(
            [[0.0, 0.0], [-0.7, -0.7]],
            [[0.8, 0.8], [-0.8, 0.8]],
            uav_heading=[math.pi / 2, 0.0],
            threat_pos=[[0.3, 0.0], [0.0, 0.9]],
            **overrides,
        )

    env, plain = world(threat_ego_features=True), world()
    layout = obs_layout(env.config)
    assert layout["time"] == obs_layout(plain.config)["time"]  # the other parts stay put
    assert env.obs_dim == plain.obs_dim + 3 * 2
    assert torch.equal(env.obs[..., : plain.obs_dim], plain.obs)
    obs = env.obs[0, 0]
    ahead_left = part(obs, env, "threat_ego_offsets")  # all "ahead", then all "left"
    assert ahead_left == pytest.approx([0.0, 0.0, -0.3, 0.0], abs=1e-6)
    reach = env.config.threat_radius + env.config.uav_radius
    assert part(obs, env, "threat_edge_distance") == pytest.approx([0.3 - reach, 0.0], abs=1e-6)
    # The same zone ahead and to the right of UAV 1, which now heads east from (0.1, 0.1).
    env.place(
        uav_pos=torch.tensor([[[0.0, 0.0], [0.1, 0.1]]]),
        uav_heading=torch.tensor([[0.0, 0.0]]),
    )
    assert part(env.obs[0, 1], env, "threat_ego_offsets") == pytest.approx(
        [0.2, 0.0, -0.1, 0.0], abs=1e-6
    )


def test_threat_contact_features_flag_the_zone_inside_and_how_soon_the_heading_meets_one() -> None:
    # UAV 0 heads north from the origin: zone 0 dead ahead, zone 1 to its right (missed),
    # zone 2 ahead and 0.1 to the right (met off-centre), zone 3 behind it, zone 4 too far.
    def world(**overrides: bool) -> UAVSwarmEnv:
        return hand_env(
            [[0.0, 0.0], [-0.7, -0.7]],
            [[0.8, 0.8], [-0.8, 0.8]],
            uav_heading=[math.pi / 2, 0.0],
            threat_pos=[[0.0, 0.3], [0.3, 0.0], [0.1, 0.3], [0.0, -0.3], [0.0, 0.6]],
            **overrides,
        )

    env, plain = world(threat_contact_features=True), world()
    assert env.obs_dim == plain.obs_dim + 5 * 2
    assert torch.equal(env.obs[..., : plain.obs_dim], plain.obs)
    reach, horizon = 0.14, 0.4  # contact distance (0.09 + 0.05), the sensing range
    obs = env.obs[0, 0]
    assert part(obs, env, "threat_inside") == [0.0] * 5
    off_centre = 0.3 - math.sqrt(reach**2 - 0.1**2)
    assert part(obs, env, "threat_heading_contact") == pytest.approx(
        [1 - (0.3 - reach) / horizon, 0.0, 1 - off_centre / horizon, 0.0, 0.0], abs=1e-6
    )
    # Inside zone 0 (0.05 from its centre): flagged, and its contact is now.
    env.place(uav_pos=torch.tensor([[[0.0, 0.25], [-0.7, -0.7]]]))
    obs = env.obs[0, 0]
    assert part(obs, env, "threat_inside")[:2] == [1.0, 0.0]
    assert part(obs, env, "threat_heading_contact")[0] == pytest.approx(1.0)
