"""MADDPG's update: the actors' path through the critics equals the textbook one."""

import math
from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.own_action import q_with_own_action
from swarmdeck.env import make, scenario_config


@pytest.mark.parametrize("shared_critic", [False, True])
@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_actor_q_equals_the_critic_on_the_joint_input_with_the_own_action_replaced(
    algo: str, shared_critic: bool
) -> None:
    config = CONFIGS[algo](
        n_envs=4, buffer_size=1000, batch_size=32, hidden=16, shared_critic=shared_critic
    )
    env_config = scenario_config("5a5o")
    learner = LEARNERS[algo](config, env_config, seed=3)
    env = make("5a5o", n_envs=4, seed=3)
    learner.begin(4)
    obs = env.obs
    for _ in range(10):
        actions = learner.act(obs, 0.5)
        out = env.step(actions)
        learner.store(obs, actions, out)
        obs = out.obs
    learner.update()  # weights away from their initialisation
    batch = learner.buffer.sample(32, torch.Generator().manual_seed(0))
    N, b = learner.n_agents, 32
    stored_in = learner._critic_input(
        batch["obs"].reshape(b, -1),
        batch["action"].reshape(b, -1),
        learner.critic_extra(batch, nxt=False),
    )
    fresh = torch.tanh(torch.randn(N, b, 2)).requires_grad_()

    # The textbook path: agent i's copy of the joint input with its own action replaced.
    joint = batch["action"][None].repeat(N, 1, 1, 1)  # (N copies, b, N, 2)
    for i in range(N):
        joint[i, :, i] = fresh[i]
    copies = stored_in[None].repeat(N, 1, 1)
    start = N * learner.obs_dim
    copies[..., start : start + 2 * N] = joint.reshape(N, b, -1)
    # A shared critic also reads each UAV's own observation and (fresh) action.
    own_copies = torch.cat((batch["obs"].transpose(0, 1), fresh), -1) if shared_critic else None
    expected = learner.critic(copies, own_copies)[..., 0]
    (expected_grad,) = torch.autograd.grad(expected.sum(), fresh)

    own = learner.own_input(batch["obs"], batch["action"])
    assert (own is not None) == shared_critic
    q = q_with_own_action(learner.critic, stored_in, fresh, batch["action"], learner.obs_dim, own)
    (grad,) = torch.autograd.grad(q.sum(), fresh, retain_graph=True)
    torch.testing.assert_close(q, expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad, expected_grad, rtol=1e-5, atol=1e-6)
    # Agent i's Q moves with agent i's fresh action alone.
    (first_grad,) = torch.autograd.grad(q[0].sum(), fresh)
    assert first_grad[0].abs().sum() > 0
    assert first_grad[1:].abs().sum() == 0

    # The critics' weights are outside the graph: the actors' step cannot move them.
    q = q_with_own_action(learner.critic, stored_in, fresh, batch["action"], learner.obs_dim, own)
    params = list(learner.critic.parameters())
    assert all(g is None for g in torch.autograd.grad(q.sum(), params, allow_unused=True))


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_replay_bytes_is_what_the_replay_allocates(algo: str) -> None:
    config = CONFIGS[algo](buffer_size=1000, hidden=16)
    env_config = scenario_config("7a5o")
    learner = LEARNERS[algo](config, env_config)
    buffer = learner.buffer
    assert LEARNERS[algo].replay_bytes(config, env_config) == buffer.nbytes
    # Each observation is kept once: no column holds next_obs, a successor store does (and
    # CMD-MADDPG's next_delta likewise).
    kept_apart = {"next_obs", "next_delta"} if algo == "cmd-maddpg" else {"next_obs"}
    assert {store.name for store in buffer.stores} == kept_apart
    assert not kept_apart & set(buffer.data)
    obs_bytes = 4 * 1000 * math.prod(buffer.specs["obs"])
    assert buffer.table.nbytes + obs_bytes > buffer.nbytes > buffer.table.nbytes


@pytest.mark.parametrize(
    ("algo", "reward_mode"),
    [("maddpg", "global"), ("maddpg", "global+local"), ("cmd-maddpg", "global+local")],
)
def test_the_zone_curriculum_scales_exactly_the_zone_penalties(algo: str, reward_mode: str) -> None:
    # A wide warning ring, so that the zone terms are not all zero in a few steps.
    env_fields: dict[str, Any] = {
        "warning_margin": 0.4,
        "threat_penalty": 2.0,
        "warning_penalty": 0.3,
    }
    config = CONFIGS[algo](
        n_envs=8, buffer_size=1000, batch_size=64, hidden=16, reward_mode=reward_mode
    )
    ramped = CONFIGS[algo](**{**config.__dict__, "zone_penalty_ramp": 0.5})
    weights = config.env_overrides()
    full = make("5a5o", n_envs=8, seed=5, **env_fields, **weights)
    penalty_free: dict[str, Any] = {**env_fields, "threat_penalty": 0.0, "warning_penalty": 0.0}
    free = make("5a5o", n_envs=8, seed=5, **penalty_free, **weights)
    learner = LEARNERS[algo](ramped, full.config, seed=5)
    plain = LEARNERS[algo](config, full.config, seed=5)
    assert "zone_reward" in learner.buffer.data
    assert "zone_reward" not in plain.buffer.data  # off: the replay's layout is unchanged
    learner.begin(8)
    obs, zone_seen = full.obs, 0.0
    for _ in range(12):
        actions = learner.act(obs, 0.5)
        out, out_free = full.step(actions), free.step(actions)
        # The zone part is what the penalties add to the reward, under either reward mode.
        zone = learner.zone_reward(out.reward_terms)
        torch.testing.assert_close(out.reward - zone, out_free.reward, rtol=0, atol=1e-5)
        zone_seen += float(zone.abs().sum())
        learner.store(obs, actions, out)
        obs = out.obs
    assert zone_seen > 0

    batch = learner.buffer.sample(64, torch.Generator().manual_seed(0))
    for scale in (0.0, 0.25, 1.0):
        learner.zone_penalty_scale = scale
        expected = batch["reward"] - (1 - scale) * batch["zone_reward"]
        torch.testing.assert_close(learner.training_reward(batch), expected)
    plain.zone_penalty_scale = 0.0  # without the ramp's replay field the reward is as stored
    del batch["zone_reward"]
    assert torch.equal(plain.training_reward(batch), batch["reward"])
