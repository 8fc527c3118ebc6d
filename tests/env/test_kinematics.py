"""UAV and target motion against hand-computed steps of eqs. (1)-(5)."""

import math
from typing import Any

import pytest
import torch

from swarmdeck.env import make
from tests.env.conftest import HOVER, act, hand_env


def test_uav_turns_then_flies_along_the_new_heading() -> None:
    env = hand_env([[0.0, 0.0]], [[0.8, 0.8]], uav_heading=[0.0])
    env.step(act((1.0, 0.5)))  # full speed, half the max turn rate
    phi = 0.5 * math.pi / 4
    assert env.uav_heading[0, 0].item() == pytest.approx(phi, abs=1e-6)
    expected = [0.02 * math.cos(phi), 0.02 * math.sin(phi)]
    assert env.uav_pos[0, 0].tolist() == pytest.approx(expected, abs=1e-6)

    env.step(act((0.0, -1.0)))  # half speed, full right turn
    phi2 = phi - math.pi / 4
    assert env.uav_heading[0, 0].item() == pytest.approx(phi2, abs=1e-6)
    expected = [expected[0] + 0.01 * math.cos(phi2), expected[1] + 0.01 * math.sin(phi2)]
    assert env.uav_pos[0, 0].tolist() == pytest.approx(expected, abs=1e-6)


def test_speed_command_minus_one_hovers_and_actions_are_clipped() -> None:
    env = hand_env([[0.0, 0.0]], [[0.8, 0.8]])
    env.step(act(HOVER))
    assert env.uav_pos[0, 0].tolist() == pytest.approx([0.0, 0.0])
    env.step(act((5.0, 0.0)))  # clipped to max speed
    assert env.uav_pos[0, 0].tolist() == pytest.approx([0.02, 0.0], abs=1e-6)


def test_heading_wraps_to_minus_pi_pi() -> None:
    env = hand_env([[0.0, 0.0]], [[0.8, 0.8]], uav_heading=[math.pi - 0.1])
    env.step(act((-1.0, 1.0)))
    heading = env.uav_heading[0, 0].item()
    assert -math.pi <= heading < math.pi
    assert heading == pytest.approx(math.pi - 0.1 + math.pi / 4 - 2 * math.pi, abs=1e-5)


def test_uav_is_held_inside_the_arena_and_penalised() -> None:
    env = hand_env([[0.94, 0.0]], [[-0.5, 0.5]], uav_heading=[0.0])
    out = env.step(act((1.0, 0.0)))
    assert env.uav_pos[0, 0, 0].item() == pytest.approx(1.0 - 0.05)
    assert out.reward_terms["boundary"][0, 0].item() == pytest.approx(-1.0)
    out = env.step(act((1.0, 0.0)))
    assert env.uav_pos[0, 0, 0].item() == pytest.approx(0.95)
    assert out.reward_terms["boundary"][0, 0].item() == pytest.approx(-1.0)


def test_target_moves_along_one_of_eight_headings() -> None:
    overrides: dict[str, Any] = {"target_max_speed": 0.01, "target_min_speed": 0.01}
    env = hand_env([[-0.8, -0.8]], [[0.0, 0.0]], **overrides)
    env.place(target_heading=torch.tensor([[3]]))  # 135 degrees
    env.step(act(HOVER))
    step = 0.01 / math.sqrt(2)
    assert env.target_pos[0, 0].tolist() == pytest.approx([-step, step], abs=1e-6)


def test_target_bounces_off_the_boundary() -> None:
    overrides: dict[str, Any] = {"target_max_speed": 0.01, "target_min_speed": 0.01}
    limit = 1.0 - 0.07
    env = hand_env([[-0.8, -0.8]], [[limit - 0.004, 0.0]], **overrides)
    env.place(target_heading=torch.tensor([[0]]))  # east, into the wall
    env.step(act(HOVER))
    x = env.target_pos[0, 0, 0].item()
    assert x == pytest.approx(limit - 0.006, abs=1e-6)  # reflected: 0.004 in, 0.006 back
    assert int(env.state["target_heading"][0, 0]) == 4  # now heading west
    env.step(act(HOVER))
    assert env.target_pos[0, 0, 0].item() == pytest.approx(limit - 0.016, abs=1e-6)


def test_targets_switch_among_eight_headings_and_stay_slower_than_uavs() -> None:
    env = make("3a2o", n_envs=256, seed=4, max_steps=1000)
    headings_seen: set[int] = set()
    switches = 0
    for _ in range(60):
        before_pos = env.target_pos.clone()
        before_heading = env.state["target_heading"].clone()
        env.step(torch.full((256, 3, 2), -1.0))  # UAVs hover: no captures
        step = (env.target_pos - before_pos).norm(dim=-1)
        assert step.max().item() <= env.config.target_max_speed + 1e-6
        assert step.max().item() < env.config.uav_max_speed  # eq. (5)
        headings_seen |= set(torch.unique(env.state["target_heading"]).tolist())
        switches += int((env.state["target_heading"] != before_heading).sum())
    assert headings_seen == set(range(8))
    # Switch probability 0.2 redraws among 8 (1/8 chance of the same heading), bounces aside.
    rate = switches / (60 * 256 * 3)
    assert 0.15 < rate < 0.22
    inside = env.target_pos.abs().max().item()
    assert inside <= 1.0 - env.config.target_radius + 1e-6


def test_target_speed_changes_from_step_to_step() -> None:
    env = make("3a2o", n_envs=64, seed=5, target_turn_prob=0.0)
    speeds, clear = [], []
    for _ in range(5):
        before = env.target_pos.clone()
        env.step(torch.full((64, 3, 2), -1.0))
        speeds.append((env.target_pos - before).norm(dim=-1))
        clear.append(before.abs().amax(-1) < 0.9)  # no bounce shortened this step
    stacked, away_from_walls = torch.stack(speeds), torch.stack(clear)
    assert stacked.std(0).mean().item() > 1e-4
    assert stacked[away_from_walls].min().item() >= env.config.target_min_speed - 1e-6


def test_evasive_target_flees_a_nearby_uav() -> None:
    overrides: dict[str, Any] = {
        "target_max_speed": 0.01,
        "target_min_speed": 0.005,
        "target_evasive": True,
    }
    env = hand_env([[0.0, 0.0]], [[0.2, 0.0]], **overrides)
    env.step(act(HOVER))
    assert env.target_pos[0, 0].tolist() == pytest.approx([0.21, 0.0], abs=1e-6)
    far = hand_env([[0.0, 0.0]], [[0.5, 0.0]], **overrides)
    far.place(target_heading=torch.tensor([[4]]))  # west, toward the UAV; too far to notice
    far.step(act(HOVER))
    assert far.target_pos[0, 0, 0].item() < 0.5
