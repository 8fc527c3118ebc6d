"""Metrics of scripted episodes whose values are known by hand."""

import pytest
import torch

from swarmdeck.env.metrics import METRICS
from tests.env.conftest import HOVER, act, hand_env


def test_straight_pursuit_episode() -> None:
    # One UAV flies east at full speed to a still target 0.51 away; contact at <= 0.12:
    # after 19 steps x = 0.38 (gap 0.13), after 20 steps x = 0.40 (gap 0.11): captured.
    env = hand_env([[0.0, 0.0]], [[0.51, 0.0]], uav_heading=[0.0])
    for step in range(1, 21):
        out = env.step(act((1.0, 0.0)))
        assert bool(out.done[0]) == (step == 20)
    assert out.episode is not None
    metrics = {name: value[0].item() for name, value in out.episode.items()}
    assert metrics["captures"] == 1.0
    assert metrics["capture_rate"] == 1.0
    assert metrics["capture_time"] == 20.0
    assert metrics["episode_length"] == 20.0
    assert metrics["path_length"] == pytest.approx(0.40, abs=1e-5)
    # Eq. (7): expected (0.51 - 0.12) / 0.02 = 19.5 steps, actual 20.
    assert metrics["efficiency"] == pytest.approx(19.5 / 20, abs=1e-5)
    # Progress 10 * (0.51 - 0.11) + capture 10 - time 0.05 * 19 running steps.
    assert metrics["reward"] == pytest.approx(4.0 + 10.0 - 0.95, abs=1e-4)
    assert metrics["tec"] == metrics["uav_conflicts"] == metrics["early_warnings"] == 0.0
    assert metrics["zone_steps"] == 0.0


def test_uncaptured_target_is_censored_and_zero_efficiency() -> None:
    env = hand_env([[0.0, 0.0], [0.5, 0.5]], [[-0.6, 0.0], [0.6, 0.5]], max_steps=4)
    for _ in range(4):
        out = env.step(act(HOVER, HOVER))
    assert out.episode is not None
    # Target 1 (UAV 1's) is 0.1 away: captured at step 1. Target 0 never is.
    assert out.episode["captures"][0].item() == 1.0
    assert out.episode["capture_rate"][0].item() == 0.5
    assert out.episode["capture_time"][0].item() == pytest.approx((1 + 4) / 2)
    # UAV 1's expected time is 0 (it starts in contact): ratio 0; UAV 0's target was never
    # captured: 0.
    assert out.episode["efficiency"][0].item() == 0.0
    assert out.episode["path_length"][0].item() == 0.0


def test_missed_by_zone_counts_the_uncaptured_targets_next_to_a_zone() -> None:
    # Zone at the origin; reach = 0.09 + 0.07 + 0.05 = 0.21 from its centre.
    # Target 0 (0.20 from it) is missed beside the zone, target 1 (0.22) in the open, and
    # target 2 (0.15) is captured at once by UAV 2 beside it, so it is no miss.
    env = hand_env(
        [[-0.8, -0.8], [-0.8, 0.8], [0.0, -0.25]],
        [[0.2, 0.0], [0.0, 0.22], [0.0, -0.15]],
        threat_pos=[[0.0, 0.0]],
        max_steps=3,
    )
    for _ in range(3):
        out = env.step(act(HOVER, HOVER, HOVER))
    assert out.episode is not None
    assert out.episode["captures"][0].item() == 1.0
    assert out.episode["missed_by_zone"][0].item() == 1.0


def test_missed_by_zone_is_zero_without_zones() -> None:
    env = hand_env([[-0.8, -0.8]], [[0.2, 0.0]], max_steps=2)
    for _ in range(2):
        out = env.step(act(HOVER))
    assert out.episode is not None
    assert out.episode["captures"][0].item() == 0.0
    assert out.episode["missed_by_zone"][0].item() == 0.0


def test_collision_metrics_add_up_over_an_episode() -> None:
    env = hand_env(
        [[0.0, 0.0], [0.08, 0.0]],
        [[-0.8, -0.8], [0.8, 0.8]],
        threat_pos=[[0.0, 0.1]],
        max_steps=3,
    )
    for _ in range(3):
        out = env.step(act(HOVER, HOVER))
    assert out.episode is not None
    assert out.episode["uav_conflicts"][0].item() == 1.0
    assert out.episode["tec"][0].item() == 2.0  # both UAVs are inside the zone
    # Per step, each UAV pays the zone, the zone's margin, the teammate's margin, the
    # conflict and the time penalty; progress 0 (nobody moves); 3 steps, 2 UAVs.
    c = env.config
    per_step = c.threat_penalty + 2 * c.warning_penalty + c.conflict_penalty + c.time_penalty
    assert out.episode["reward"][0].item() == pytest.approx(-per_step * 2 * 3, abs=1e-4)


def test_every_metric_is_defined_and_reported() -> None:
    env = hand_env([[0.0, 0.0]], [[0.5, 0.5]], max_steps=1)
    out = env.step(act(HOVER))
    assert out.episode is not None
    assert set(out.episode) == set(METRICS)
    assert all(isinstance(value, torch.Tensor) for value in out.episode.values())
