"""The separation layer (EnvConfig.uav_separation): moves cut short at a teammate's contact
distance, the UAVs moving one after another in index order."""

import math

import pytest
import torch

from swarmdeck.env import make
from swarmdeck.env.dynamics import obs_layout
from tests.env.conftest import HOVER, act, hand_env

#: The contact distance of two UAVs of the default size, and the default margin beyond it.
TOUCH, MARGIN = 0.1, 1e-4


def head_on(separation: bool, steps: int) -> tuple[list[list[float]], dict[str, float]]:
    """Two UAVs 0.2 apart on the x axis flying at each other at full speed, headings held:
    their x after each step, and the episode's uav_conflicts and separation_steps."""
    env = hand_env(
        [[-0.1, 0.0], [0.1, 0.0]],
        [[-0.8, 0.8], [0.8, 0.8]],
        uav_heading=[0.0, math.pi],
        max_steps=steps,
        uav_separation=separation,
    )
    xs = []
    for _ in range(steps):
        out = env.step(act((1.0, 0.0), (1.0, 0.0)))
        xs.append(env.uav_pos[0, :, 0].tolist())
    assert out.episode is not None
    counts = {name: out.episode[name][0].item() for name in ("uav_conflicts", "separation_steps")}
    return xs, counts


def test_a_head_on_pass_stops_at_the_contact_distance_and_is_counted() -> None:
    free, counts = head_on(False, 6)
    assert counts == {"uav_conflicts": 1.0, "separation_steps": 0.0}
    xs, counts = head_on(True, 6)
    # Steps 1-2 end 0.16 and 0.12 apart: untouched.
    assert xs[0] + xs[1] == pytest.approx(free[0] + free[1], abs=1e-6)
    # Step 3: UAV 0 moves first and stops short of UAV 1 where it stands (x 0.06); UAV 1,
    # already at the margin of UAV 0's new position, may not come closer.
    assert xs[2][0] == pytest.approx(0.06 - TOUCH - MARGIN, abs=1e-6)
    assert xs[2][1] == pytest.approx(0.06, abs=1e-6)
    assert all(b - a >= TOUCH for a, b in xs)
    assert xs[-1] == pytest.approx(xs[2], abs=1e-6)  # held there while they fly at each other
    assert counts == {"uav_conflicts": 0.0, "separation_steps": 8.0}  # both, steps 3-6


def test_a_later_uav_keeps_clear_of_where_an_earlier_one_now_stands() -> None:
    # UAV 0 flies north to y -0.115, clear of UAV 1 where it stands; UAV 1 then flies south
    # towards it and stops short of UAV 0's new position (its old one, -0.135, leaves room for
    # the whole move, which would end in contact).
    env = hand_env(
        [[0.0, -0.135], [0.0, 0.0]],
        [[-0.8, 0.8], [0.8, 0.8]],
        uav_heading=[math.pi / 2, -math.pi / 2],
        max_steps=1,
        uav_separation=True,
    )
    out = env.step(act((1.0, 0.0), (1.0, 0.0)))
    assert env.uav_pos[0, :, 1].tolist() == pytest.approx([-0.115, -0.115 + TOUCH + MARGIN])
    assert out.episode is not None
    assert out.episode["uav_conflicts"][0].item() == 0.0
    assert out.episode["separation_steps"][0].item() == 1.0


def test_the_heading_change_stands_and_a_cut_move_reports_the_speed_flown() -> None:
    env = hand_env([[0.0, 0.0], [0.11, 0.0]], [[-0.8, 0.8], [0.8, 0.8]], uav_separation=True)
    obs = env.step(act((1.0, 0.5), HOVER)).obs  # a half turn left while flying at UAV 1
    assert env.uav_heading[0, 0].item() == pytest.approx(0.5 * math.pi / 4, abs=1e-6)
    flown = env.uav_pos[0, 0].norm().item()
    assert 0.0 < flown < 0.02
    assert (env.uav_pos[0, 0] - env.uav_pos[0, 1]).norm().item() >= TOUCH
    speed = obs[0, 0, obs_layout(env.config)["own_speed"]]
    assert speed.item() == pytest.approx(flown / 0.02, abs=1e-4)


def test_moves_away_from_a_close_or_touching_teammate_are_left_alone() -> None:
    # 0.1 + 0.5 margin apart (inside the margin) and 0.05 apart (in contact): each flies
    # west, away from its teammate, its full step.
    for gap in (TOUCH + 0.5 * MARGIN, 0.05):
        env = hand_env(
            [[0.0, 0.0], [gap, 0.0]],
            [[-0.8, 0.8], [0.8, 0.8]],
            uav_heading=[math.pi, 0.0],
            uav_separation=True,
        )
        out = env.step(act((1.0, 0.0), HOVER))
        assert env.uav_pos[0, 0].tolist() == pytest.approx([-0.02, 0.0], abs=1e-6)
        assert out.reward_terms["uav_conflict"][0, 0].item() == (-0.5 if gap < TOUCH else 0.0)
    inward = hand_env(
        [[0.0, 0.0], [TOUCH + 0.5 * MARGIN, 0.0]], [[-0.8, 0.8], [0.8, 0.8]], uav_separation=True
    )
    inward.step(act((1.0, 0.0), HOVER))  # towards it from within the margin: held
    assert inward.uav_pos[0, 0].tolist() == pytest.approx([0.0, 0.0], abs=1e-7)


@pytest.mark.parametrize("shield", [False, True])
def test_random_flight_never_brings_two_uavs_into_contact(shield: bool) -> None:
    # 7a5o, full speed, random headings, many steps: conflicts without the layer, none with
    # it; with the sliding shield as well no zone is entered either.
    counts = {}
    for separation in (False, True):
        env = make(
            "7a5o",
            n_envs=32,
            seed=4,
            uav_separation=separation,
            threat_shield=shield,
            shield_slide=shield,
        )
        gen = torch.Generator().manual_seed(1)
        totals = dict.fromkeys(("uav_conflicts", "separation_steps", "tec"), 0.0)
        for _ in range(200):
            actions = torch.rand(32, 7, 2, generator=gen) * 2 - 1
            actions[..., 0] = 1.0
            out = env.step(actions)
            if out.episode is not None:
                for name in totals:
                    totals[name] += out.episode[name][out.done].sum().item()
        counts[separation] = totals
        limit = env.config.arena_half_size - env.config.uav_radius
        assert bool((env.uav_pos.abs() <= limit + 1e-6).all())
    assert counts[False]["uav_conflicts"] > 20
    assert counts[False]["separation_steps"] == 0.0
    assert counts[True]["uav_conflicts"] == 0.0
    assert counts[True]["separation_steps"] > 0
    if shield:
        assert counts[False]["tec"] == counts[True]["tec"] == 0.0


def test_a_lone_uav_flies_as_it_would_without_the_layer() -> None:
    plain, separated = (
        make("3a2o", n_envs=8, seed=1, n_uavs=1, uav_separation=on) for on in (False, True)
    )
    gen = torch.Generator().manual_seed(3)
    for _ in range(20):
        actions = torch.rand(8, 1, 2, generator=gen) * 2 - 1
        plain.step(actions)
        separated.step(actions)
    assert torch.equal(plain.uav_pos, separated.uav_pos)
    assert separated.state["ep_separation_steps"].sum().item() == 0.0
