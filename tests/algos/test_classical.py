"""The classical planner: assignment, avoidance, what it may know, and its team figures."""

import itertools
import math
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import torch
from torch import Tensor

from swarmdeck.algos.assignment import (
    assign_targets,
    assignment_cost_matrix,
    greedy,
    hungarian,
    match,
)
from swarmdeck.algos.classical import ClassicalPlanner, pure_pursuit
from swarmdeck.algos.configs import ASSIGNMENTS, ClassicalConfig
from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv
from tests.env.conftest import hand_env

Policy = Callable[[UAVSwarmEnv], Tensor]


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """The machine's cores are shared: these small tensors run fastest on one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def first_episodes(env: UAVSwarmEnv, policy: Policy) -> dict[str, Tensor]:
    """Each environment's first episode's metrics (B,): one episode per environment, short
    or long, from an env that does not auto-reset."""
    assert not env.auto_reset
    done = torch.zeros(env.n_envs, dtype=torch.bool)
    metrics: dict[str, Tensor] = {}
    for _ in range(env.config.max_steps):
        out = env.step(policy(env))
        if out.episode is not None:
            new = out.done & ~done
            for name, value in out.episode.items():
                metrics.setdefault(name, torch.zeros(env.n_envs))[new] = value[new]
            done |= out.done
        if bool(done.all()):
            break
    assert bool(done.all())
    return metrics


def planner(env: UAVSwarmEnv, **fields: object) -> ClassicalPlanner:
    return ClassicalPlanner(ClassicalConfig(**fields), env.config)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- the config
def test_config_refuses_unknown_assignment_and_out_of_bounds_values() -> None:
    assert ClassicalConfig().assignment == "hungarian"
    assert ASSIGNMENTS == ("hungarian", "greedy", "env")
    with pytest.raises(ValueError, match=r"ClassicalConfig\.assignment"):
        ClassicalConfig(assignment="auction")
    with pytest.raises(ValueError, match=r"ClassicalConfig\.repulsion_range"):
        ClassicalConfig(repulsion_range=0.0)
    with pytest.raises(ValueError, match=r"ClassicalConfig\.full_information"):
        ClassicalConfig(full_information=1)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    ("overrides", "fields"),
    [
        ({}, {}),
        ({}, {"full_information": True, "assignment": "greedy", "lookahead": 5.0}),
        ({"n_uavs": 5, "n_targets": 2, "n_threats": 0}, {"assignment": "env"}),
        ({"n_uavs": 2, "n_targets": 5, "n_threats": 4}, {"full_information": True}),
        ({"n_uavs": 1, "n_targets": 1, "n_threats": 1}, {}),
    ],
)
def test_actions_have_the_env_shape_and_stay_in_bounds(
    overrides: dict[str, Any], fields: dict[str, object]
) -> None:
    env = make("3a2o", n_envs=16, seed=3, max_steps=30, **overrides)
    pl = planner(env, **fields)
    for _ in range(40):  # through episode ends and auto-resets
        actions = pl.act(env)
        assert actions.shape == (16, env.n_uavs, 2)
        assert bool(torch.isfinite(actions).all())
        assert float(actions.abs().max()) <= 1.0
        env.step(actions)
    assert pure_pursuit(env).shape == (16, env.n_uavs, 2)


def test_batched_actions_equal_each_environment_planned_alone() -> None:
    worlds = make("3a2o", n_envs=4, seed=11, target_position_noise=0.0)
    uav, heading = worlds.uav_pos.clone(), worlds.uav_heading.clone()
    target, threat = worlds.target_pos.clone(), worlds.threat_pos.clone()
    pl = planner(worlds)
    together = pl.act(worlds)
    for b in range(4):
        alone = make("3a2o", n_envs=1, seed=0, target_position_noise=0.0)
        alone.place(uav[b : b + 1], heading[b : b + 1], target[b : b + 1], None, threat[b : b + 1])
        assert torch.allclose(planner(alone).act(alone)[0], together[b], atol=1e-5)


# ---------------------------------------------------------------------------- assignment
@pytest.mark.parametrize(("n", "m"), [(1, 1), (2, 2), (3, 3), (3, 5), (4, 4), (5, 6)])
def test_hungarian_is_exact_against_brute_force(n: int, m: int) -> None:
    gen = torch.Generator().manual_seed(n * 10 + m)
    cost = torch.rand(200, n, m, generator=gen)
    cost[:100] = (cost[:100] * 3).round()  # many ties
    cols = hungarian(cost)
    assert all(len(set(row)) == n for row in cols.tolist())
    got = cost.gather(2, cols[..., None])[..., 0].sum(1)
    best = torch.stack(
        [cost[:, range(n), list(p)].sum(1) for p in itertools.permutations(range(m), n)]
    ).amin(0)
    assert torch.allclose(got, best, atol=1e-6)


def test_greedy_is_greedy_and_hungarian_is_not() -> None:
    cost = torch.tensor([[[1.0, 2.0], [1.5, 10.0]]])
    assert greedy(cost).tolist() == [[0, 1]]  # 1 + 10
    assert hungarian(cost).tolist() == [[1, 0]]  # 2 + 1.5


def test_uavs_left_over_take_their_nearest_living_target() -> None:
    dist = torch.tensor([[[1.0, 5.0, 9.0], [2.0, 3.0, 9.0], [4.0, 0.5, 9.0]]])
    alive = torch.tensor([[True, True, False]])
    for rule in ("hungarian", "greedy"):
        got = assign_targets(dist, alive, rule)[0].tolist()
        # UAVs 0 and 2 get the two living targets at the least total distance (1 + 0.5);
        # UAV 1, left over, its nearest living one; nobody chases the dead target 2.
        assert got == [0, 0, 1]
    cost = assignment_cost_matrix(dist, alive)
    assert match(cost, "hungarian")[0].tolist()[:1] == [0]


def test_a_hand_made_2x2_case_takes_the_cheaper_pairing() -> None:
    # The env pairs UAV i with target i: here each UAV's target is across the arena, while
    # the other target lies just ahead of it.
    env = hand_env([[-0.5, 0.5], [-0.5, -0.5]], [[-0.1, -0.5], [-0.1, 0.5]])
    assert env.assignment[0].tolist() == [0, 1]
    for rule in ("hungarian", "greedy"):
        pl = planner(env, assignment=rule)
        pl.act(env)
        assert pl.assignment is not None
        assert pl.assignment[0].tolist() == [1, 0]
    kept = planner(env, assignment="env")
    kept.act(env)
    assert kept.assignment is not None
    assert kept.assignment[0].tolist() == [0, 1]


def test_assignment_changes_only_at_captures_and_new_episodes() -> None:
    env = make("10a5o", n_envs=32, seed=5, max_steps=150, auto_reset=False)
    pl = planner(env, reassign_margin=1000.0)
    actions = pl.act(env)
    assert pl.assignment is not None
    previous, previous_alive, changes = pl.assignment.clone(), env.target_alive.clone(), 0
    for _ in range(60):
        env.step(actions)
        actions = pl.act(env)
        changed = (pl.assignment != previous).any(1)
        captured = (env.target_alive != previous_alive).any(1)
        assert not bool((changed & ~captured).any())
        changes += int(changed.sum())
        previous, previous_alive = pl.assignment.clone(), env.target_alive.clone()
    assert changes > 0  # captures did re-assign
    assert int(pl.switches.sum()) == 0


def test_fuzzy_noise_does_not_make_the_assignment_dither() -> None:
    env = make("10a5o", n_envs=64, seed=0, max_steps=150, auto_reset=False)
    steady, jittery = planner(env), planner(env, reassign_margin=0.1)
    for _ in range(40):
        jittery.act(env)
        env.step(steady.act(env))
    # Measured: 0.05 cost-driven switches per environment at the default margin, 7 at 0.1.
    assert float(steady.switches.float().mean()) < 0.25
    assert float(jittery.switches.float().mean()) > 1.0


# ------------------------------------------------------------------------------ steering
def test_goes_around_a_threat_zone_that_pure_pursuit_flies_into() -> None:
    contact = 0.05 + 0.09
    for policy in ("planner", "incomplete", "pure_pursuit"):
        env = hand_env([[-0.6, 0.0]], [[0.6, 0.0]], threat_pos=[[0.0, 0.0]], max_steps=150)
        act: Policy = pure_pursuit
        if policy != "pure_pursuit":
            act = planner(env, full_information=policy == "planner").act
        closest = math.inf
        for _ in range(150):
            out = env.step(act(env))
            closest = min(closest, float(env.uav_pos[0, 0].norm()))
            if bool(out.done[0]):
                break
        assert out.episode is not None
        assert out.episode["captures"][0].item() == 1.0
        if policy == "pure_pursuit":
            assert out.episode["tec"][0].item() >= 1.0
            assert closest < contact
        else:
            assert out.episode["tec"][0].item() == 0.0
            assert closest > contact + 0.05  # outside the early-warning margin too


def test_goes_around_the_open_side_of_a_zone_beside_a_wall() -> None:
    # The shorter way round runs between the zone and the east wall, where its early-warning
    # ring leaves no room: a UAV that took it would stall at the wall.
    env = hand_env(
        [[0.9, 0.4]], [[0.9, -0.45]], threat_pos=[[0.8, 0.0]], uav_heading=[-math.pi / 2]
    )
    metrics = first_episodes(env, planner(env).act)
    assert metrics["captures"][0].item() == 1.0
    assert metrics["tec"][0].item() == 0.0
    assert metrics["boundary_hits"][0].item() == 0.0


def test_incomplete_information_ignores_a_threat_beyond_the_sensing_range() -> None:
    # The zone's centre is 0.56 from the UAV: beyond sensing_range + threat_radius = 0.49,
    # yet within a repulsion reach of 0.5 past the early-warning ring.
    uav, target, heading = [[-0.6, 0.0]], [[0.6, 0.0]], [0.0]
    unseen = hand_env(uav, target, threat_pos=[[-0.05, 0.1]], uav_heading=heading)
    seen = hand_env(uav, target, threat_pos=[[-0.3, 0.1]], uav_heading=heading)
    empty = hand_env(uav, target, uav_heading=heading)
    fields = {"repulsion_range": 0.5}
    no_threat = planner(empty, **fields).act(empty)
    assert torch.equal(planner(unseen, **fields).act(unseen), no_threat)
    assert not torch.allclose(planner(seen, **fields).act(seen), no_threat)
    # The oracle does react to the zone it cannot see: the test above can tell.
    oracle = planner(unseen, full_information=True, **fields).act(unseen)
    assert not torch.allclose(oracle, no_threat)


def test_lookahead_leads_a_target_moving_across() -> None:
    # A target crossing east ahead of a UAV heading north, at a constant 0.008 per step.
    kwargs = {
        "uav_heading": [math.pi / 2],
        "target_max_speed": 0.008,
        "target_min_speed": 0.008,
        "target_turn_prob": 0.0,
    }
    env = hand_env([[0.0, -0.6]], [[-0.2, 0.4]], **kwargs)  # type: ignore[arg-type]
    env.place(target_heading=torch.zeros(1, 1, dtype=torch.long))
    plain = planner(env, full_information=True)
    leading = planner(env, full_information=True, lookahead=30.0)
    for _ in range(8):
        leading.act(env)
        env.step(plain.act(env))
    lead_turn, plain_turn = leading.act(env)[0, 0, 1], plain.act(env)[0, 0, 1]
    assert float(lead_turn) < float(plain_turn) - 0.05  # it turns further east


# ------------------------------------------------------------------------- team figures
def test_full_information_captures_and_collides_less_than_pure_pursuit() -> None:
    env = make("3a2o", n_envs=64, seed=7, max_steps=150, auto_reset=False)
    ours = first_episodes(env, planner(env, full_information=True).act)
    env = make("3a2o", n_envs=64, seed=7, max_steps=150, auto_reset=False)
    naive = first_episodes(env, pure_pursuit)
    assert float(ours["capture_rate"].mean()) > 0.8
    assert float(naive["tec"].mean()) > 0.0
    assert float(ours["tec"].mean()) < float(naive["tec"].mean())
    # Not only the shorter paths of a better assignment: measured, the planner without its
    # threat field keeps 0.34 of pure pursuit's 0.41 collisions per episode; with it, 0.
    assert float(ours["tec"].mean()) < 0.25 * float(naive["tec"].mean())


def test_incomplete_information_still_captures() -> None:
    env = make("3a2o", n_envs=64, seed=8, max_steps=150, auto_reset=False)
    metrics = first_episodes(env, planner(env).act)
    assert float(metrics["capture_rate"].mean()) > 0.6
