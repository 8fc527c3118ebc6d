"""``zone_critic``: one critic per UAV for the zone penalties, one for the rest, and actors
that follow their sum."""

import copy
from typing import Any

import pytest
import torch
from torch import Tensor, nn

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.common import clip_grad_per_agent
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import scenario_config
from swarmdeck.env.core import UAVSwarmEnv
from tests.algos.rollout import explore_and_store

B, N = 64, 3


def filled(algo: str = "maddpg", **fields: Any) -> MADDPG:
    config = CONFIGS[algo](hidden=16, buffer_size=1000, batch_size=B, zone_critic=True, **fields)
    env_config = scenario_config("3a2o")
    learner = LEARNERS[algo](config, env_config, seed=0)
    env = UAVSwarmEnv(env_config, n_envs=32, seed=0)
    explore_and_store(learner, env, steps=12, noise_std=0.5)
    return learner


def capture_grads(optimizer: torch.optim.Optimizer, into: list[list[Tensor]]) -> None:
    """Record the gradients ``optimizer`` is about to apply, at each of its steps."""
    step = optimizer.step

    def spy(*args: Any, **kwargs: Any) -> Any:
        into.append([p.grad.clone() for g in optimizer.param_groups for p in g["params"]])
        return step(*args, **kwargs)

    optimizer.step = spy  # type: ignore[method-assign]


def grads_of(loss: Tensor, module: nn.Module, clip: float) -> list[Tensor]:
    module.zero_grad()
    loss.backward()  # type: ignore[no-untyped-call]
    clip_grad_per_agent(module, clip)
    return [p.grad.clone() for p in module.parameters() if p.grad is not None]


def drawn_batch(learner: MADDPG) -> list[dict[str, Tensor]]:
    seen: list[dict[str, Tensor]] = []
    sample = learner.buffer.sample

    def spy(size: int, generator: torch.Generator) -> dict[str, Tensor]:
        seen.append(sample(size, generator))
        return seen[-1]

    learner.buffer.sample = spy  # type: ignore[method-assign, assignment]
    return seen


def inputs(learner: MADDPG, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """The critics' stored and next joint inputs (b, In) of ``batch``."""
    with torch.no_grad():
        nxt = torch.tanh(learner.actor_logits(learner.target_actor, batch, nxt=True))
    stored = learner._critic_input(
        batch["obs"].reshape(B, -1),
        batch["action"].reshape(B, -1),
        learner.critic_extra(batch, nxt=False),
    )
    next_in = learner._critic_input(
        batch["next_obs"].reshape(B, -1),
        nxt.transpose(0, 1).reshape(B, -1),
        learner.critic_extra(batch, nxt=True),
    )
    return stored, next_in


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_each_critic_learns_its_part_of_the_reward(algo: str) -> None:
    learner = filled(algo)
    assert learner.zone_q is not None
    assert bool((learner.buffer.data["zone_reward"][: learner.buffer.size] < 0).any())
    before = copy.deepcopy(learner)
    seen = drawn_batch(learner)
    critic_grads: list[list[Tensor]] = []
    zone_grads: list[list[Tensor]] = []
    capture_grads(learner.critic_opt, critic_grads)
    capture_grads(learner.zone_q_opt, zone_grads)
    learner.update()
    (batch,) = seen
    stored, next_in = inputs(before, batch)
    gamma, alive, clip = before.config.gamma, 1.0 - batch["terminated"], before.config.grad_clip
    zone = batch["zone_reward"].T
    assert before.zone_q is not None
    with torch.no_grad():
        y = (
            batch["reward"].T
            - zone
            + gamma * alive * before.target_critic(next_in.expand(N, -1, -1))[..., 0]
        )
        y_zone = zone + gamma * alive * before.target_zone_q(next_in.expand(N, -1, -1))[..., 0]
    loss = (before.critic(stored.expand(N, -1, -1))[..., 0] - y).square().mean(-1).sum()
    zone_loss = (before.zone_q(stored.expand(N, -1, -1))[..., 0] - y_zone).square().mean(-1).sum()
    for got, want in zip(critic_grads[0], grads_of(loss, before.critic, clip), strict=True):
        torch.testing.assert_close(got, want)
    for got, want in zip(zone_grads[0], grads_of(zone_loss, before.zone_q, clip), strict=True):
        torch.testing.assert_close(got, want)


def test_the_actors_follow_the_sum_with_the_zones_at_the_curriculums_share() -> None:
    learner = filled("maddpg", zone_penalty_ramp=0.5)
    learner.zone_penalty_scale = 0.3
    before = copy.deepcopy(learner)
    seen = drawn_batch(learner)
    actor_grads: list[list[Tensor]] = []
    capture_grads(learner.actor_opt, actor_grads)
    learner.update()
    (batch,) = seen
    # The critics' step comes first and moves them; the actors follow the moved critics.
    after_critics = copy.deepcopy(before)
    after_critics.buffer.sample = lambda size, generator: batch  # type: ignore[method-assign, assignment]
    after_critics.actor_opt.step = lambda *a, **k: None  # type: ignore[method-assign]
    after_critics.update()
    assert after_critics.zone_q is not None
    logits = before.actor(batch["obs"].transpose(0, 1))  # (N, b, 2)
    fresh = torch.tanh(logits)
    rows = []
    for i in range(N):  # the textbook path: agent i's action replaced in a copy of the input
        joint = batch["action"].clone()
        joint[:, i] = fresh[i]
        x = torch.cat((batch["obs"].reshape(B, -1), joint.reshape(B, -1)), -1)
        q, z = x, x
        critic_layers = after_critics.critic.linears()
        zone_layers = after_critics.zone_q.linears()
        for k, (layer_q, layer_z) in enumerate(zip(critic_layers, zone_layers, strict=True)):
            if k > 0:
                q, z = torch.relu(q), torch.relu(z)
            q, z = layer_q.agent(i, q), layer_z.agent(i, z)
        rows.append(q[:, 0] + 0.3 * z[:, 0])
    c = before.config
    loss = (-torch.stack(rows).mean(1) + c.action_reg * logits.square().mean((1, 2))).sum()
    for got, want in zip(actor_grads[0], grads_of(loss, before.actor, c.grad_clip), strict=True):
        torch.testing.assert_close(got, want)


def test_the_value_reported_is_the_sum_and_checkpoints_keep_both() -> None:
    learner = filled("maddpg")
    learner.update()
    batch = learner.buffer.sample(B, torch.Generator().manual_seed(0))
    stored, _ = inputs(learner, batch)
    assert learner.zone_q is not None
    with torch.no_grad():
        expected = (
            learner.critic(stored.expand(N, -1, -1))[..., 0]
            + learner.zone_q(stored.expand(N, -1, -1))[..., 0]
        )
    torch.testing.assert_close(learner.critic_q(batch), expected)
    restored = filled("maddpg")
    restored.load_state_dict(copy.deepcopy(learner.state_dict()))
    assert restored.zone_q is not None
    torch.testing.assert_close(restored.critic_q(batch), learner.critic_q(batch))
    plain = LEARNERS["maddpg"](
        CONFIGS["maddpg"](hidden=16, buffer_size=1000), scenario_config("3a2o")
    )
    assert plain.zone_q is None
    assert "zone_reward" not in plain.buffer.data  # the default keeps no zone part
