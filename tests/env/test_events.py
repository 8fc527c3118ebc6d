"""Collisions, early warnings, conflicts, captures and re-assignment, built by hand."""

import pytest
import torch

from swarmdeck.algos.classical import ClassicalPlanner
from swarmdeck.algos.configs import ClassicalConfig
from swarmdeck.env import make
from tests.env.conftest import HOVER, act, hand_env, still_world


def test_threat_collision_is_counted_once_per_entry_and_paid_every_step() -> None:
    # UAV centre 0.1 from the zone centre: inside 0.05 + 0.09 = 0.14.
    env = hand_env([[0.0, 0.0]], [[-0.8, -0.8]], threat_pos=[[0.1, 0.0]], max_steps=3)
    c = env.config
    for _ in range(2):
        out = env.step(act(HOVER))
        assert out.reward_terms["threat_collision"][0, 0].item() == pytest.approx(-c.threat_penalty)
        assert out.reward_terms["early_warning"][0, 0].item() == pytest.approx(-c.warning_penalty)
    out = env.step(act(HOVER))
    assert out.episode is not None
    assert out.episode["tec"][0].item() == 1.0
    assert out.episode["early_warnings"][0].item() == 1.0
    assert out.episode["zone_steps"][0].item() == 3.0


def test_an_entry_penalty_is_paid_once_on_entering_and_again_on_re_entering() -> None:
    env = hand_env([[0.0, 0.0]], [[-0.8, -0.8]], threat_pos=[[0.1, 0.0]], threat_entry_penalty=5.0)
    c = env.config
    paid = [env.step(act(HOVER)).reward_terms["threat_collision"][0, 0].item() for _ in range(2)]
    assert paid == pytest.approx([-c.threat_penalty - 5.0, -c.threat_penalty])
    env.place(uav_pos=torch.tensor([[[0.5, 0.5]]]))  # a new episode outside, then inside
    assert env.step(act(HOVER)).reward_terms["threat_collision"][0, 0].item() == 0.0
    env.place(uav_pos=torch.tensor([[[0.0, 0.0]]]))
    out = env.step(act(HOVER))
    assert out.reward_terms["threat_collision"][0, 0].item() == pytest.approx(
        -c.threat_penalty - 5.0
    )


def test_zone_steps_count_uav_steps_inside_any_zone() -> None:
    # UAV 0 sits where two zones overlap (two entries, one UAV-step per step), UAV 1 inside
    # one zone, UAV 2 in a zone's warning margin only (0.16 from its centre).
    env = hand_env(
        [[0.0, 0.0], [0.6, 0.0], [-0.6, 0.16]],
        [[0.8, 0.8]],
        threat_pos=[[0.1, 0.0], [-0.1, 0.0], [0.6, 0.05], [-0.6, 0.0]],
        max_steps=4,
    )
    for _ in range(4):
        out = env.step(act(HOVER, HOVER, HOVER))
    assert out.episode is not None
    assert out.episode["tec"][0].item() == 3.0
    assert out.episode["zone_steps"][0].item() == 8.0


def test_flying_through_a_zone_centre_takes_its_contact_diameter() -> None:
    # Full speed 0.02 east along y = 0 through a zone at the origin: inside while the centre
    # distance is below 0.14, i.e. for x in (-0.14, 0.14): 0.28 / 0.02 = 14 steps, 13 when
    # the step that lands on the edge falls just outside.
    env = hand_env([[-0.3, 0.0]], [[0.9, 0.9]], threat_pos=[[0.0, 0.0]], max_steps=30)
    for _ in range(30):
        out = env.step(act((1.0, 0.0)))
    assert out.episode is not None
    assert out.episode["tec"][0].item() == 1.0
    assert out.episode["zone_steps"][0].item() == pytest.approx(14.0, abs=1.0)


def test_leaving_and_reentering_counts_two_collisions() -> None:
    env = hand_env(
        [[0.0, 0.0]],
        [[-0.8, -0.8]],
        threat_pos=[[0.05, 0.0]],
        max_steps=40,
        uav_heading=[3.14159265],
    )
    # Fly west out of the zone (and its margin), turn around, fly back in.
    for _ in range(8):
        env.step(act((1.0, 0.0)))
    for _ in range(4):
        env.step(act((-1.0, 1.0)))
    for _ in range(12):
        env.step(act((1.0, 0.0)))
    assert float(env.state["ep_tec"][0]) == 2.0
    assert float(env.state["ep_early_warnings"][0]) == 2.0


def test_early_warning_margin_without_collision() -> None:
    # 0.16 from the centre: outside 0.14 (collision), inside 0.14 + 0.05 (margin).
    env = hand_env([[0.0, 0.0]], [[-0.8, -0.8]], threat_pos=[[0.16, 0.0]])
    out = env.step(act(HOVER))
    assert out.reward_terms["threat_collision"][0, 0].item() == 0.0
    warning = -env.config.warning_penalty
    assert out.reward_terms["early_warning"][0, 0].item() == pytest.approx(warning)
    assert float(env.state["ep_tec"][0]) == 0.0
    assert float(env.state["ep_early_warnings"][0]) == 1.0


def test_uav_uav_conflict_counts_the_pair_once() -> None:
    env = hand_env([[0.0, 0.0], [0.08, 0.0]], [[-0.8, -0.8], [0.8, 0.8]])
    out = env.step(act(HOVER, HOVER))
    conflict, warning = -env.config.conflict_penalty, -env.config.warning_penalty
    assert out.reward_terms["uav_conflict"][0].tolist() == pytest.approx([conflict] * 2)
    assert out.reward_terms["early_warning"][0].tolist() == pytest.approx([warning] * 2)
    assert float(env.state["ep_uav_conflicts"][0]) == 1.0
    assert float(env.state["ep_early_warnings"][0]) == 1.0


def test_uavs_in_each_others_margin_only() -> None:
    env = hand_env([[0.0, 0.0], [0.12, 0.0]], [[-0.8, -0.8], [0.8, 0.8]])
    out = env.step(act(HOVER, HOVER))
    assert out.reward_terms["uav_conflict"][0].tolist() == [0.0, 0.0]
    warning = -env.config.warning_penalty
    assert out.reward_terms["early_warning"][0].tolist() == pytest.approx([warning] * 2)


def test_capture_pays_the_bonus_and_removes_the_target() -> None:
    env = hand_env([[0.0, 0.0], [-0.5, -0.5]], [[0.11, 0.0], [0.8, 0.8]])
    out = env.step(act(HOVER, HOVER))
    assert out.reward_terms["capture"][0].tolist() == [10.0, 0.0]
    assert env.target_alive[0].tolist() == [False, True]
    assert not bool(out.terminated[0])
    obs_alive = env.obs[0, 0, 5 + 3 + 4 + 4 : 5 + 3 + 4 + 4 + 2]
    assert obs_alive.tolist() == [0.0, 1.0]


def test_uav_that_meets_another_target_takes_it_and_the_loser_is_reassigned() -> None:
    # UAV 1 sits on target 0 (UAV 0's) and captures it; UAV 0 is left without a target. Every
    # living target is held, so it takes the nearest by fuzzy position (target 1, 0.3 away),
    # never the dead one. (test_reassignment_prefers_a_free_target covers the free case.)
    env = hand_env(
        [[0.0, 0.0], [0.6, 0.6], [-0.6, 0.6]],
        [[0.6, 0.65], [0.3, 0.0], [-0.6, -0.6]],
    )
    env.step(act(HOVER, HOVER, HOVER))
    assert env.target_alive[0].tolist() == [False, True, True]
    assert env.assignment[0].tolist() == [1, 1, 2]


def test_reassignment_prefers_a_free_target() -> None:
    env = hand_env(
        [[0.0, 0.0], [0.6, 0.6]],
        [[0.6, 0.65], [0.3, 0.0], [-0.7, -0.7]],
        n_uavs=2,
    )
    # UAVs 0 and 1 hold targets 0 and 1; target 2 is free. UAV 1 captures target 0.
    env.step(act(HOVER, HOVER))
    assert env.assignment[0].tolist()[0] == 2


def test_episode_ends_when_every_target_is_captured() -> None:
    env = hand_env([[0.0, 0.0], [0.5, 0.5]], [[0.1, 0.0], [0.5, 0.6]])
    out = env.step(act(HOVER, HOVER))
    assert bool(out.terminated[0])
    assert not bool(out.truncated[0])
    assert out.episode is not None
    assert out.episode["capture_rate"][0].item() == 1.0
    assert out.episode["episode_length"][0].item() == 1.0


def test_truncation_at_the_step_limit() -> None:
    env = hand_env([[0.0, 0.0]], [[0.8, 0.8]], max_steps=5)
    for _ in range(4):
        out = env.step(act(HOVER))
        assert not bool(out.done[0])
    out = env.step(act(HOVER))
    assert bool(out.truncated[0])
    assert not bool(out.terminated[0])


def test_reward_mixes_local_and_global_terms() -> None:
    env = hand_env(
        [[0.0, 0.0], [0.5, 0.5]],
        [[0.11, 0.0], [-0.8, 0.8]],
        local_reward_weight=0.0,
        global_reward_weight=1.0,
    )
    out = env.step(act(HOVER, HOVER))
    local = sum(out.reward_terms.values())
    assert isinstance(local, torch.Tensor)
    assert out.reward[0].tolist() == pytest.approx([local[0].mean().item()] * 2)


def test_a_reassigned_uav_is_paid_its_new_distance_again_unless_progress_is_a_potential() -> None:
    # UAV 1 captures target 0, UAV 0's, 0.2 from UAV 0; UAV 0 is re-assigned to target 1,
    # 0.6 to its west. Hovering through the capture closes nothing; the jump from 0.2 to 0.6
    # costs only as a potential.
    uavs, targets = [[0.0, 0.0], [0.2, 0.1]], [[0.2, 0.0], [-0.6, 0.0]]
    paid = {}
    for potential in (False, True):
        env = hand_env(uavs, targets, uav_heading=[3.14159265, 0.0], progress_potential=potential)
        weight = env.config.progress_weight
        out = env.step(act(HOVER, HOVER))
        assert env.assignment[0].tolist()[0] == 1
        jump = out.reward_terms["progress"][0, 0].item()
        assert jump == pytest.approx(0.0 if not potential else -0.4 * weight, abs=1e-4)
        flown = 0.0
        for _ in range(5):  # fly west, towards target 1
            out = env.step(act((1.0, 0.0), HOVER))
            flown += out.reward_terms["progress"][0, 0].item()
        assert flown == pytest.approx(5 * env.config.uav_max_speed * weight, rel=1e-3)
        paid[potential] = jump + flown
    assert paid[False] - paid[True] == pytest.approx(0.4 * weight, abs=1e-3)


def test_as_a_potential_a_finished_episode_pays_each_uav_its_first_distance() -> None:
    env = make("3a2o", n_envs=32, seed=3, auto_reset=False, **still_world(progress_potential=True))
    planner = ClassicalPlanner(ClassicalConfig(full_information=True), env.config)
    first = env.state["assigned_dist"].clone()  # (N, B)
    progress = torch.zeros_like(first)
    ended = torch.zeros(32, dtype=torch.bool)
    reassigned = torch.zeros(32, dtype=torch.bool)
    start = env.assignment.clone()
    for _ in range(env.config.max_steps):
        out = env.step(planner.act(env))
        progress += out.reward_terms["progress"].T * (~ended).float()
        reassigned |= (env.assignment != start).any(1) & ~ended
        ended |= out.terminated
    finished = ended.nonzero().squeeze(1)
    assert len(finished) >= 24  # the planner captures (almost) everything
    assert bool(reassigned[finished].any())  # re-assignments happened, and cost nothing net
    weight = env.config.progress_weight
    expected = weight * first[:, finished]
    torch.testing.assert_close(progress[:, finished], expected, atol=1e-3, rtol=0.0)
