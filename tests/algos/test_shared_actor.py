"""``shared_actor``: one actor network that every UAV uses, learning from their mean gradient."""

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.cmd_maddpg import MemoryActor
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import make, scenario_config
from tests.algos.rollout import gradients_at_step


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_a_shared_actor_stores_one_set_of_weights(algo: str) -> None:
    env_config = scenario_config("5a5o")
    for shared, stacked in ((False, 5), (True, 1)):
        config = CONFIGS[algo](hidden=16, buffer_size=1000, shared_actor=shared)
        learner = LEARNERS[algo](config, env_config)
        assert {p.shape[0] for p in learner.actor.parameters()} == {stacked}
        assert {p.shape[0] for p in learner.critic.parameters()} == {5}  # critics stay per UAV


@pytest.mark.parametrize("shared", [False, True])
def test_uavs_that_see_the_same_choose_the_same_only_when_shared(shared: bool) -> None:
    config = CONFIGS["maddpg"](hidden=16, buffer_size=1000, shared_actor=shared)
    learner = MADDPG(config, scenario_config("3a2o"), seed=1)
    obs = torch.randn(4, 1, learner.obs_dim).expand(4, 3, -1)  # every UAV the same view
    actions = learner.act(obs)
    same = torch.allclose(actions[:, 0], actions[:, 1]) and torch.allclose(
        actions[:, 0], actions[:, 2]
    )
    assert same == shared


@pytest.mark.parametrize("shared", [False, True])
def test_the_shared_memory_actor_is_one_policy_taken_in_turn(shared: bool) -> None:
    actor = MemoryActor(3, obs_dim=7, memory=4, hidden=8, shared=shared)
    obs, memory = torch.randn(5, 7), torch.randn(5, 4)
    first, second = actor.agent(0, obs, memory), actor.agent(2, obs, memory)
    same = all(torch.allclose(a, b) for a, b in zip(first, second, strict=True))
    assert same == shared
    # The batched pass (every UAV with the memory it saw) is the per-UAV one.
    batch_obs, seen = torch.randn(3, 5, 7), torch.randn(3, 5, 4)
    logits, written = actor(batch_obs, seen)
    for i in range(3):
        one_logits, one_written = actor.agent(i, batch_obs[i], seen[i])
        torch.testing.assert_close(logits[i], one_logits)
        torch.testing.assert_close(written[i], one_written)


def test_the_shared_actor_follows_the_mean_of_the_agents_gradients() -> None:
    """A shared actor and separate actors that all start as copies of it, on the same critics
    and the same replay: the shared gradient is the mean of the separate ones."""
    env_config = scenario_config("3a2o")
    configs = [
        CONFIGS["maddpg"](hidden=16, buffer_size=1000, batch_size=64, grad_clip=1e3, shared_actor=s)
        for s in (False, True)
    ]
    separate, shared = (MADDPG(config, env_config, seed=5) for config in configs)
    for name in ("critic", "target_critic"):
        getattr(shared, name).load_state_dict(getattr(separate, name).state_dict())
    with torch.no_grad():
        for net in ("actor", "target_actor"):
            for mine, one in zip(
                getattr(separate, net).parameters(), getattr(shared, net).parameters(), strict=True
            ):
                mine.copy_(one.expand_as(mine))
    env = make("3a2o", n_envs=16, seed=5)
    obs = env.obs
    for _ in range(8):
        actions = torch.rand(16, 3, 2) * 2 - 1
        out = env.step(actions)
        separate.store(obs, actions, out)
        shared.store(obs, actions, out)
        obs = out.obs
    per_agent, one = gradients_at_step(separate, "actor"), gradients_at_step(shared, "actor")
    assert len(per_agent) == len(one) == 6
    for g_agents, g_shared in zip(per_agent, one, strict=True):
        assert g_shared.abs().sum() > 0
        torch.testing.assert_close(g_shared, g_agents.mean(0, keepdim=True), rtol=1e-4, atol=1e-7)
