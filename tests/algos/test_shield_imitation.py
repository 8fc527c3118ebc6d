"""``shield_imitation``: an actor loss that teaches the actors the threat shield's cuts."""

import re
from pathlib import Path
from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.algos.shield_imitation import flown_turn, shield_cut, shield_excess
from swarmdeck.env import scenario_config
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.dynamics import obs_layout
from swarmdeck.evaluate import evaluate
from swarmdeck.train import train
from tests.algos.rollout import explore_and_store
from tests.algos.test_train import Recorder, tiny

N = 3


def learner(
    algo: str = "maddpg", weight: float = 1.0, fields: dict[str, Any] | None = None, **env: Any
) -> MADDPG:
    """A small learner with imitation ``weight`` (and any other config ``fields``) in a
    shielded 3a2o (with the ``env`` fields)."""
    config = CONFIGS[algo](
        hidden=16, buffer_size=4000, batch_size=128, shield_imitation=weight, **(fields or {})
    )
    return LEARNERS[algo](config, scenario_config("3a2o", threat_shield=True, **env), seed=0)


def fill(agent: MADDPG, steps: int) -> None:
    """``steps`` steps of noisy flight in 64 environments, stored in the agent's replay."""
    env = UAVSwarmEnv(agent.env_config, n_envs=64, seed=1)
    agent.begin(64)
    explore_and_store(agent, env, steps=steps, noise_std=0.8)


def stored(agent: MADDPG) -> dict[str, torch.Tensor]:
    """Every transition in the agent's replay."""
    return agent.buffer.rows(torch.arange(agent.buffer.size))


def test_the_loss_counts_only_cut_moves_and_only_the_speed_above_the_flown() -> None:
    agent = learner()
    column = obs_layout(agent.env_config)["own_speed"].start
    stored = torch.tensor([1.0, 0.2, 0.0])  # speed commands of three transitions
    flown = torch.tensor([0.25, 0.6, 0.0])  # speed flown / max: cut, not cut, cut to nothing
    next_obs = torch.zeros(3, N, agent.obs_dim)
    next_obs[..., column] = flown[:, None]
    action = torch.zeros(3, N, 2)
    action[..., 0] = stored[:, None]
    batch = {"next_obs": next_obs, "action": action}
    fresh = torch.zeros(N, 3, 2)
    fresh[..., 0] = torch.tensor([0.5, 1.0, -1.0])  # 1.0 above the flown -0.5; uncut; at it
    assert shield_excess(
        agent.env_config, agent.config.shield_imitation_of, fresh, batch
    ).tolist() == pytest.approx([1.0 / 3] * N)
    fresh[..., 0] = torch.tensor([-0.7, 1.0, -1.0])  # below what was flown: nothing to pay
    assert shield_excess(
        agent.env_config, agent.config.shield_imitation_of, fresh, batch
    ).tolist() == pytest.approx([0.0] * N)


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_imitation_lowers_the_actors_speed_where_the_shield_cut(algo: str) -> None:
    # Wide zones and random flight: many of the stored moves are cut.
    excess = {}
    for weight in (0.0, 50.0):
        agent = learner(algo, weight, threat_radius=0.35)
        fill(agent, steps=40)
        for _ in range(150):
            agent.update()
        batch = stored(agent)
        with torch.no_grad():
            fresh = torch.tanh(agent.actor_logits(agent.actor, batch, nxt=False))
        excess[weight] = (
            shield_excess(agent.env_config, agent.config.shield_imitation_of, fresh, batch)
            .mean()
            .item()
        )
    assert excess[0.0] > 1e-3  # unimitated, the actors still propose moves the shield cuts
    assert excess[50.0] < 0.1 * excess[0.0]


def test_imitation_is_refused_without_the_shield_or_with_n_step_targets() -> None:
    config = CONFIGS["maddpg"](shield_imitation=1.0)
    with pytest.raises(ValueError, match=r"shield_imitation: .*threat_shield=true"):
        LEARNERS["maddpg"](config, scenario_config("3a2o"), seed=0)
    with pytest.raises(ValueError, match=r"shield_imitation: needs n_step=1"):
        CONFIGS["cmd-maddpg"](shield_imitation=1.0, n_step=3)


def test_a_half_shielded_imitating_run_trains_and_is_judged_without_the_shield(
    tmp_path: Path,
) -> None:
    shield = {"threat_shield": True, "shield_share": 0.5, "shield_margin": 0.01}
    spec = tiny(
        "cmd-maddpg", tmp_path, episodes=16, shield_imitation=1.0, shield_penalty=1.0, **shield
    )
    train(spec, Recorder())
    shielded = evaluate(8, checkpoint=tmp_path, seed=1)
    free = evaluate(8, checkpoint=tmp_path, seed=1, overrides={"threat_shield": False})
    # Turning the shield off drops its own fields (shield_penalty, shield_share) with it.
    assert free["all"]["shield_steps"]["mean"] == 0.0
    assert shielded["episodes"] == free["episodes"] == 8
    with pytest.raises(ValueError, match=r"EnvConfig.shield_penalty: only paid with threat_shield"):
        evaluate(8, checkpoint=tmp_path, overrides={"threat_shield": False, "shield_penalty": 1.0})


def test_the_ramped_imitation_follows_the_zone_curriculum() -> None:
    actors = {}
    for name, weight, ramped in (
        ("none", 0.0, False),
        ("ramped", 50.0, True),
        ("full", 50.0, False),
    ):
        ramp = {"zone_penalty_ramp": 0.5, "shield_imitation_ramp": ramped}
        agent = learner("maddpg", weight, ramp, threat_radius=0.35)
        fill(agent, steps=20)
        agent.zone_penalty_scale = 0.0  # the curriculum's start
        for _ in range(5):
            agent.update()
        actors[name] = [p.detach().clone() for p in agent.actor.parameters()]
    for kept, none in zip(actors["ramped"], actors["none"], strict=True):
        torch.testing.assert_close(kept, none)
    assert any(
        not torch.allclose(full, none)
        for full, none in zip(actors["full"], actors["none"], strict=True)
    )
    with pytest.raises(ValueError, match=r"shield_imitation_ramp: .*needs both > 0"):
        CONFIGS["maddpg"](shield_imitation=1.0, shield_imitation_ramp=True)


def sliding(algo: str = "maddpg", weight: float = 1.0, of: str = "turn") -> MADDPG:
    """A learner imitating the shield's ``of`` (``shield_imitation_of``) beside wide
    sliding-shield zones."""
    fields = {"shield_imitation_of": of}
    return learner(algo, weight, fields, threat_radius=0.35, shield_slide=True)


def test_the_flown_turn_is_the_command_where_nothing_redirected_the_move_and_else_its_path() -> (
    None
):
    agent = sliding()
    fill(agent, steps=40)
    batch = stored(agent)
    turn, moved = flown_turn(agent.env_config, batch)
    layout = obs_layout(agent.env_config)
    _, cut = shield_cut(agent.env_config, batch)
    limit = agent.env_config.arena_half_size - agent.env_config.uav_radius  # scale 1
    after = batch["next_obs"][..., layout["own_pos"]]
    walled = (after.abs() >= limit - 1e-6).any(-1)
    free = ~cut & ~walled & moved
    assert free.sum() > 1000
    assert (cut & moved).sum() > 50
    torch.testing.assert_close(turn[free], batch["action"][..., 1][free], atol=1e-2, rtol=0)
    # A redirected move: the heading its turn gives points along the path flown.
    redirected = cut & moved & ~walled & (turn.abs() < 1.0)
    heading = batch["obs"][..., layout["own_heading"]]
    angle = torch.atan2(heading[..., 1], heading[..., 0])
    angle = angle + turn * agent.env_config.uav_max_turn_rate
    step = after - batch["obs"][..., layout["own_pos"]]
    along = torch.stack((angle.cos(), angle.sin()), -1)
    cosine = (along * step).sum(-1) / step.norm(dim=-1)
    assert redirected.sum() > 20
    assert cosine[redirected].min() > 0.999
    # ... and it is not the turn commanded: the slide changed the direction.
    assert (turn - batch["action"][..., 1])[redirected].abs().max() > 0.1


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_turn_imitation_brings_the_actors_turn_to_the_path_the_shield_let_fly(algo: str) -> None:
    gaps = {}
    for of in ("speed", "turn"):
        agent = sliding(algo, weight=50.0, of=of)
        fill(agent, steps=40)
        for _ in range(150):
            agent.update()
        batch = stored(agent)
        target, moved = flown_turn(agent.env_config, batch)
        _, cut = shield_cut(agent.env_config, batch)
        with torch.no_grad():
            fresh = torch.tanh(agent.actor_logits(agent.actor, batch, nxt=False))
        gap = (fresh[..., 1].T - target)[cut & moved]
        gaps[of] = gap.square().mean().item()
    assert gaps["turn"] < 0.5 * gaps["speed"]


def test_the_speed_and_the_turn_terms_add_up_to_both() -> None:
    agent = sliding(of="speed+turn")
    fill(agent, steps=20)
    batch = stored(agent)
    with torch.no_grad():
        fresh = torch.tanh(agent.actor_logits(agent.actor, batch, nxt=False))
    terms = {}
    for of in ("speed", "turn", "speed+turn"):
        terms[of] = shield_excess(agent.env_config, of, fresh, batch)
    assert (terms["speed"] > 0).all()
    assert (terms["turn"] > 0).all()
    torch.testing.assert_close(terms["speed+turn"], terms["speed"] + terms["turn"])


def test_turn_imitation_is_refused_without_the_slide() -> None:
    for of in ("turn", "speed+turn"):
        refusal = rf"shield_imitation_of: '{re.escape(of)}' .*shield_slide=true"
        with pytest.raises(ValueError, match=refusal):
            learner("maddpg", 1.0, {"shield_imitation_of": of})
    with pytest.raises(ValueError, match=r"shield_imitation_of: .*one of"):
        CONFIGS["cmd-maddpg"](shield_imitation_of="heading")


def test_a_turn_to_teach_without_a_teacher_is_refused() -> None:
    # Naming what to teach with no weight to teach it is a mistake, not a no-op.
    for of in ("turn", "speed+turn"):
        with pytest.raises(ValueError, match=rf"shield_imitation_of: '{re.escape(of)}' .* is 0"):
            CONFIGS["maddpg"](shield_imitation_of=of)
    assert CONFIGS["maddpg"]().shield_imitation_of == "speed"  # the default stands alone
