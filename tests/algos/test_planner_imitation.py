"""``planner_imitation``: the actors learn from the classical planner's moves (a demonstrator,
with the Q-filter, which stands aside near the zones with ``planner_imitation_zone_trust``),
and the planner's memory survives a checkpoint."""

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS, planner_imitation
from swarmdeck.algos.classical import ClassicalPlanner, pure_pursuit
from swarmdeck.algos.configs import MaddpgConfig
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.cli import main
from swarmdeck.config import with_overrides
from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv

#: The small learners' sizes.
SMALL = {"n_envs": 16, "batch_size": 64, "hidden": 32, "buffer_size": 4096, "actor_lr": 1e-2}


def small(**fields: Any) -> MaddpgConfig:
    return MaddpgConfig(**{**SMALL, **fields})


def fill(learner: MADDPG, env: UAVSwarmEnv, steps: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Act and store as the training loop does, the planner choosing beside the policy;
    returns each step's (policy actions, planner actions)."""
    teacher = planner_imitation.teacher(env.config)
    seen = []
    obs = env.obs
    for _ in range(steps):
        actions = learner.act(obs, noise_std=0.3)
        taught = teacher.act(env)
        out = env.step(actions)
        learner.store(obs, actions, out, taught)
        seen.append((actions, taught))
        obs = out.obs
    return seen


def test_the_planners_memory_survives_a_round_trip() -> None:
    env = make("3a2o", n_envs=8, seed=1, max_steps=30)
    planner = planner_imitation.teacher(env.config)
    for _ in range(12):
        env.step(planner.act(env))
    saved, obs = planner.state_dict(), env.obs.clone()
    env_state = {k: v.clone() for k, v in env.state.items()}
    noise = env.generator.get_state()
    ahead = []
    for _ in range(25):  # across episode ends (30 steps each)
        actions = planner.act(env)
        ahead.append(actions)
        env.step(actions)
    for memory in (saved, None):
        env.state = {k: v.clone() for k, v in env_state.items()}
        env._obs = obs.clone()
        env.generator.set_state(noise)
        again = planner_imitation.teacher(env.config)
        if memory is not None:
            again.load_state_dict(memory)
        replayed = []
        for actions in ahead:  # along the same flight
            replayed.append(again.act(env))
            env.step(actions)
        same = [torch.equal(r, a) for r, a in zip(replayed, ahead, strict=True)]
        if memory is not None:
            assert all(same)
        else:  # a planner without that memory chooses otherwise somewhere
            assert not all(same)


def test_the_teacher_chases_the_targets_its_assignment_names() -> None:
    env = make("5a5o", n_envs=64, seed=3, max_steps=40)
    teachers = {name: planner_imitation.teacher(env.config, name) for name in ("hungarian", "env")}
    own_differs = moves_differ = False
    for _ in range(60):  # across captures, re-assignments and episode ends
        chosen = {name: teacher.act(env) for name, teacher in teachers.items()}
        # 'env' steers each UAV toward the environment's target, the one its observation names.
        kept, own = teachers["env"].assignment, teachers["hungarian"].assignment
        assert kept is not None
        assert own is not None
        assert torch.equal(kept, env.assignment)
        own_differs |= not torch.equal(own, env.assignment)
        moves_differ |= not torch.equal(chosen["env"], chosen["hungarian"])
        env.step(chosen["env"])
    # The planner's own matching is another in some environments, and so are its moves.
    assert own_differs
    assert moves_differ
    assert teachers["hungarian"].config.assignment == "hungarian"
    assert planner_imitation.teacher(env.config).config.assignment == "hungarian"


@pytest.mark.parametrize("assignment", ["hungarian", "env"])
def test_training_demonstrates_with_the_configured_assignment(
    assignment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    built: list[str] = []
    make_teacher = planner_imitation.teacher

    def recorded(env_config: Any, assignment: str = "hungarian") -> ClassicalPlanner:
        built.append(assignment)
        return make_teacher(env_config, assignment)

    monkeypatch.setattr(planner_imitation, "teacher", recorded)
    reported_kept(tmp_path / "run", "--set", f"planner_imitation_assignment={assignment}")
    assert built == [assignment]


def test_the_replay_stores_the_planners_move_beside_the_move_flown() -> None:
    env = make("3a2o", n_envs=16, seed=2)
    learner = MADDPG(small(planner_imitation=1.0), env.config, seed=0)
    seen = fill(learner, env, 5)
    stored = learner.buffer.sample(learner.buffer.size, torch.Generator().manual_seed(0))
    flown = torch.cat([a for a, _ in seen])
    taught = torch.cat([t for _, t in seen])
    # Every stored (move flown, planner's move) pair is one of the steps' pairs, in a row.
    pairs = {
        tuple(torch.cat((a, t)).flatten().tolist()) for a, t in zip(flown, taught, strict=True)
    }
    for a, t in zip(stored["action"], stored["teacher_action"], strict=True):
        assert tuple(torch.cat((a, t)).flatten().tolist()) in pairs
    assert not torch.allclose(flown, taught)  # the policy flew; the planner only chose


def test_without_the_field_nothing_of_the_planner_is_stored() -> None:
    env = make("3a2o", n_envs=4, seed=2)
    learner = MADDPG(small(), env.config, seed=0)
    assert "teacher_action" not in learner.replay_specs(learner.config, env.config)


def test_storing_without_the_planners_moves_is_refused_naming_the_field() -> None:
    env = make("3a2o", n_envs=4, seed=2)
    learner = MADDPG(small(planner_imitation=1.0), env.config, seed=0)
    actions = learner.act(env.obs)
    with pytest.raises(ValueError, match="planner_imitation"):
        learner.store(env.obs, actions, env.step(actions))


@torch.no_grad()
def gap_to_planner(learner: MADDPG) -> float:
    batch = learner.buffer.sample(1024, torch.Generator().manual_seed(9))
    fresh = torch.tanh(learner.actor_logits(learner.actor, batch, nxt=False))
    return float(planner_imitation.planner_gap(fresh, batch["teacher_action"], None).mean())


@pytest.mark.parametrize("weight", [1e-9, 20.0])
def test_the_loss_pulls_the_actors_toward_the_planner(weight: float) -> None:
    env = make("3a2o", n_envs=16, seed=4)
    config = small(planner_imitation=weight, planner_imitation_filter=False)
    learner = MADDPG(config, env.config, seed=0)
    fill(learner, env, 40)
    before = gap_to_planner(learner)
    for _ in range(60):
        result = learner.update()
    after = gap_to_planner(learner)
    assert result["teacher_kept"] == 1.0  # no filter: every pair taught
    if weight > 1:
        assert after < 0.4 * before  # (measured: 1.59 -> 0.38)
    else:  # (next to nothing) the critic alone does not lead the actors to the planner
        assert after > 0.8 * before  # (measured: 1.59 -> 3.07)


def taught_learner(algo: str, steps: int) -> MADDPG:
    """A small ``algo`` learner on 3a2o, taught with ``planner_imitation_steps=steps``, its
    replay holding 40 steps of 16 environments."""
    fields = {"planner_imitation": 1.0, "planner_imitation_steps": steps}
    config = with_overrides(CONFIGS[algo](), {**SMALL, **fields})
    env = make("3a2o", n_envs=16, seed=4)
    learner = LEARNERS[algo](config, env.config, seed=0)
    fill(learner, env, 40)
    return learner


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_lesson_steps_fit_the_actors_and_leave_the_critics(algo: str) -> None:
    learner = taught_learner(algo, steps=4)
    critic = copy.deepcopy(learner.critic.state_dict())
    before = gap_to_planner(learner)
    for _ in range(20):
        learner._lesson_step()
    assert gap_to_planner(learner) < 0.5 * before  # (measured: 1.59 -> 0.78, 1.62 -> 0.63)
    for name, weight in learner.critic.state_dict().items():
        assert torch.equal(weight, critic[name]), name
    # update() takes them: after the same updates, the actors stand nearer the planner.
    gaps = {}
    for steps in (0, 4):
        learner = taught_learner(algo, steps)
        for _ in range(10):
            learner.update()
        gaps[steps] = gap_to_planner(learner)
    assert gaps[4] < 0.7 * gaps[0]  # (measured: 0.38 against 2.01, 0.30 against 2.82)


def tied(config: MaddpgConfig, steps: int) -> tuple[MADDPG, UAVSwarmEnv]:
    """A learner on 3a2o with ``steps`` stored steps and a critic that ties every move (its
    weights all 0: Q = 0 whatever the action, so no gradient and a Q-filter that refuses)."""
    env = make("3a2o", n_envs=16, seed=4)
    learner = MADDPG(config, env.config, seed=0)
    fill(learner, env, steps)
    for p in learner.critic.parameters():
        p.data.zero_()
    return learner, env


def test_the_filter_teaches_nothing_where_the_critic_ties() -> None:
    learners = [
        tied(small(planner_imitation=20.0, planner_imitation_filter=use_filter), 10)[0]
        for use_filter in (True, False)
    ]
    filtered, free = (learner._actor_step(*stored_inputs(learner)) for learner in learners)
    assert learners[0].last_teacher_kept == 0.0  # the planner's move is never rated above
    assert learners[1].last_teacher_kept == 1.0
    assert free > filtered  # the unfiltered loss holds the gap to the planner


def near_by_hand(env: UAVSwarmEnv, margin: float) -> list[list[bool]]:
    """[b][i]: UAV i of env b sees a zone (its centre within sensing_range + threat_radius)
    whose contact edge lies less than ``margin`` away, from the true positions."""
    c, near = env.config, []
    for b in range(env.uav_pos.shape[0]):
        row = []
        for i in range(c.n_uavs):
            centres = (env.threat_pos[b] - env.uav_pos[b, i]).norm(dim=-1).tolist()
            seen = [d for d in centres if d <= c.sensing_range + c.threat_radius]
            edge = min(seen) - c.threat_radius - c.uav_radius if seen else math.inf
            row.append(edge < margin)
        near.append(row)
    return near


@pytest.mark.parametrize("margin", [0.05, 0.2])
def test_near_zones_reads_what_each_uav_sees(margin: float) -> None:
    env = make("3a2o", n_envs=32, seed=6, max_steps=60)
    counts = {True: 0, False: 0}
    for step in range(60):  # straight at the targets, through the zones: near and far
        if step % 5 == 0:
            near = planner_imitation.near_zones(env.config, env.obs, margin)  # (N, B)
            expected = near_by_hand(env, margin)
            assert near.T.tolist() == expected
            for row in expected:
                for value in row:
                    counts[value] += 1
        env.step(pure_pursuit(env))
    assert counts[True] > 0
    assert counts[False] > 0


def test_zone_trust_teaches_near_the_zones_where_the_critic_refuses() -> None:
    config = small(planner_imitation=20.0, planner_imitation_zone_trust=0.1)
    learner, env = tied(config, 40)  # the filter refuses everywhere
    batch, stored_in, stored_own = stored_inputs(learner, 1024)
    near = planner_imitation.near_zones(env.config, batch["obs"], 0.1)
    assert 0 < int(near.sum()) < near.numel()
    learner._actor_step(batch, stored_in, stored_own)
    assert learner.last_teacher_kept == pytest.approx(int(near.sum()) / near.numel())
    # Which pairs exactly: those near a zone, the Q-filter's verdict being "refuse" elsewhere.
    keep = planner_imitation.taught_where(
        config,
        batch,
        lambda a: learner.own_action_value(batch, stored_in, a, stored_own),
        torch.zeros(near.shape),
        planner_imitation.near_where(config, env.config, batch["obs"]),
    )
    assert keep is not None
    assert torch.equal(keep, near)


def first_actor_after_one_step(learner: MADDPG, scramble_critic: bool) -> list[torch.Tensor]:
    """UAV 0's actor weights after one actor step on the stored transitions where UAV 0 is
    near a zone, on a copy of ``learner``, its critic scrambled or not. Each actor learns
    from its own loss alone (the other UAVs' critics see its stored action, not its fresh
    one), so UAV 0's step sees only those transitions' pairs of UAV 0."""
    learner = copy.deepcopy(learner)
    if scramble_critic:
        with torch.no_grad():
            for p in learner.critic.parameters():
                p.copy_(torch.randn_like(p))
    batch = learner.buffer.sample(2048, torch.Generator().manual_seed(1))
    margin = learner.config.planner_imitation_zone_trust
    rows = planner_imitation.near_zones(learner.env_config, batch["obs"], margin)[0]
    assert int(rows.sum()) >= 16
    batch = {k: v[rows] for k, v in batch.items()}
    learner._actor_step(batch, *learner.stored_inputs(batch))
    return [p.detach()[0].clone() for p in learner.actor.parameters()]


@pytest.mark.parametrize("pure", [True, False])
def test_zone_pure_leaves_the_critic_out_near_the_zones(pure: bool) -> None:
    env = make("3a2o", n_envs=16, seed=4)
    config = small(
        planner_imitation=1.0,
        planner_imitation_zone_trust=0.2,
        planner_imitation_zone_pure=pure,
    )
    learner = MADDPG(config, env.config, seed=0)
    fill(learner, env, 60)
    as_is = first_actor_after_one_step(learner, scramble_critic=False)
    scrambled = first_actor_after_one_step(learner, scramble_critic=True)
    same = all(torch.equal(a, b) for a, b in zip(as_is, scrambled, strict=True))
    # Near the zones the lesson alone moves the actors: whatever the critic, the same step.
    assert same == pure
    obs = learner.buffer.sample(256, torch.Generator().manual_seed(2))["obs"]
    share = planner_imitation.critic_share(
        config, planner_imitation.near_where(config, env.config, obs)
    )
    if pure:
        assert share is not None
        near = planner_imitation.near_zones(env.config, obs, 0.2)
        assert torch.equal(share, (~near).float())
    else:
        assert share is None


@pytest.mark.parametrize("zone_weight", [0.0, 1.0, 4.0])
def test_zone_weight_weighs_the_lesson_near_the_zones(zone_weight: float) -> None:
    config = small(
        planner_imitation=2.0,
        planner_imitation_zone_trust=0.1,
        planner_imitation_zone_weight=zone_weight,
    )
    learner, env = tied(config, 40)  # Q = 0: no gradient from the critic, the filter refuses
    batch, stored_in, stored_own = stored_inputs(learner, 1024)
    near = planner_imitation.near_zones(env.config, batch["obs"], 0.1)  # (N, b)
    assert 0 < int(near.sum()) < near.numel()
    with torch.no_grad():
        logits = learner.actor_logits(learner.actor, batch, nxt=False)
        gap = (torch.tanh(logits) - batch["teacher_action"].transpose(0, 1)).square().sum(-1)
    # The filter refuses every tie, so the lesson is taught near the zones alone, weighed there.
    penalty = config.action_reg * logits.square().mean((1, 2))
    by_hand = 2.0 * zone_weight * (gap * near).mean(1) + penalty
    loss = learner._actor_step(batch, stored_in, stored_own)
    assert loss == pytest.approx(float(by_hand.mean()), rel=1e-5)
    # Each pair's weight: 0 where the filter refuses, zone_weight near a zone, 1 further out.
    keep = torch.rand(near.shape, generator=torch.Generator().manual_seed(3)) < 0.5
    weight = planner_imitation.lesson_weight(config, keep, near)
    assert weight is not None
    assert torch.equal(weight, keep * torch.where(near, zone_weight, 1.0))
    free = planner_imitation.lesson_weight(config, None, near)  # without the filter
    if zone_weight == 1.0:
        assert free is None
    else:
        assert free is not None
        assert torch.equal(free, torch.where(near, zone_weight, 1.0))


def stored_inputs(
    learner: MADDPG, size: int = 64
) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor | None]:
    batch = learner.buffer.sample(size, torch.Generator().manual_seed(1))
    return batch, *learner.stored_inputs(batch)


def reported_kept(out: Path, *extra: str) -> list[float]:
    """The ``teacher_kept`` of every episode line of a tiny run with the lesson."""
    argv = [
        "train", "--algo", "cmd-maddpg", "--episodes", "24", "--seed", "1", "--out", str(out),
        "--set", "planner_imitation=1", "--set", "n_envs=8", "--set", "max_steps=20",
        "--set", "warmup_transitions=64", "--set", "batch_size=32", "--set", "hidden=16",
        *extra,
    ]  # fmt: skip
    assert main(argv) == 0
    lines = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return [line["teacher_kept"] for line in lines if "teacher_kept" in line]


def test_a_run_reports_what_the_filter_kept(tmp_path: Path) -> None:
    kept = reported_kept(tmp_path / "filtered")
    assert kept
    assert all(0.0 <= k <= 1.0 for k in kept)
    # The filter refuses some pairs and keeps others; without it every pair is taught.
    assert any(0.0 < k < 1.0 for k in kept)
    unfiltered = reported_kept(tmp_path / "unfiltered", "--set", "planner_imitation_filter=false")
    assert unfiltered
    assert all(k == 1.0 for k in unfiltered)


@pytest.mark.parametrize(
    ("value", "field"),
    [
        ("planner_imitation=-1", "planner_imitation"),
        ("planner_imitation_filter=false", "filter"),
        ("planner_imitation_zone_trust=0.1", "planner_imitation_zone_trust"),  # needs a weight
        ("planner_imitation_zone_trust=-0.1", "planner_imitation_zone_trust"),
        ("planner_imitation_zone_pure=true", "planner_imitation_zone_pure"),  # needs the trust
        ("planner_imitation_zone_weight=5", "planner_imitation_zone_weight"),  # the trust too
        ("planner_imitation_zone_weight=-1", "planner_imitation_zone_weight"),
        ("planner_imitation_assignment=env", "planner_imitation_assignment"),  # needs a weight
        ("planner_imitation_assignment=nearest", "planner_imitation_assignment"),
        ("planner_imitation_steps=2", "planner_imitation_steps"),  # needs a weight
        ("planner_imitation_steps=-1", "planner_imitation_steps"),
    ],
)
def test_bad_values_are_refused_naming_the_field(
    value: str, field: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["train", "--algo", "maddpg", "--out", str(out), "--set", value]) != 0
    assert field in capsys.readouterr().err
    assert not out.exists()
