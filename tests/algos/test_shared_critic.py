"""``shared_critic``: one critic network for every UAV, its first-layer bias each UAV's own."""

from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.common import BatchedMLP, clip_grad_per_agent
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import make, scenario_config
from tests.algos.rollout import gradients_at_step


def _learner(algo: str = "maddpg", seed: int = 5, **fields: Any) -> MADDPG:
    config = CONFIGS[algo](hidden=16, buffer_size=1000, batch_size=64, **fields)
    return LEARNERS[algo](config, scenario_config("3a2o"), seed=seed)


def _filled(*learners: MADDPG, seed: int = 5) -> None:
    """The same 8 steps of random actions in 16 envs stored in every learner (each acts
    too, as CMD-MADDPG's memory and δ follow acting)."""
    env = make("3a2o", n_envs=16, seed=seed)
    generator = torch.Generator().manual_seed(seed)
    for learner in learners:
        learner.begin(16)
    obs = env.obs
    for _ in range(8):
        actions = torch.rand(16, 3, 2, generator=generator) * 2 - 1
        out = env.step(actions)
        for learner in learners:
            learner.act(obs)
            learner.store(obs, actions, out)
        obs = out.obs


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_a_shared_critic_stores_its_weights_once_and_a_bias_per_uav(algo: str) -> None:
    learner = _learner(algo, shared_critic=True, zone_critic=True)
    for critic in (learner.critic, learner.zone_q, learner.target_critic):
        assert isinstance(critic, BatchedMLP)
        first, *rest = critic.linears()
        assert first.weight.shape[0] == 1
        assert first.bias.shape[0] == 3
        assert {p.shape[0] for layer in rest for p in layer.parameters()} == {1}
        # Each UAV's own observation and action, through one weight for all.
        assert critic.own_weight is not None
        assert critic.own_weight.shape == (1, learner.obs_dim + 2, 16)
    assert {p.shape[0] for p in learner.actor.parameters()} == {3}  # the actors stay per UAV


def test_the_one_product_is_each_uavs_critic_on_the_joint_input() -> None:
    """The joint input (b, In) through the shared first weight once, each UAV's bias and own
    input added, is the stacked pass over every UAV's copy of the input; UAVs with the same
    own input differ by their biases alone."""
    learner = _learner(shared_critic=True)
    critic = learner.critic
    joint = torch.randn(10, critic.linears()[0].weight.shape[1])
    own = torch.randn(3, 10, learner.obs_dim + 2)
    q = critic(joint, own)
    assert q.shape == (3, 10, 1)
    torch.testing.assert_close(q, critic(joint.expand(3, -1, -1), own), rtol=1e-6, atol=1e-6)
    # By hand, UAV 2: the joint input, its own bias and its own input, then the shared layers.
    first, hidden, last = critic.linears()
    assert critic.own_weight is not None
    x = torch.relu(joint @ first.weight[0] + first.bias[2] + own[2] @ critic.own_weight[0])
    x = torch.relu(x @ hidden.weight[0] + hidden.bias[0])
    torch.testing.assert_close(q[2], x @ last.weight[0] + last.bias[0], rtol=1e-5, atol=1e-6)
    same_own = own[:1].expand(3, -1, -1)
    q = critic(joint, same_own)
    assert not torch.allclose(q[0], q[1])
    with torch.no_grad():
        first.bias[1] = first.bias[0]
    q = critic(joint, same_own)
    torch.testing.assert_close(q[0], q[1], rtol=0, atol=0)


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_the_shared_critic_follows_the_mean_of_the_uavs_gradients(algo: str) -> None:
    """A shared critic and separate critics that all start as copies of it (each with the
    bias of its UAV; the shared one's own-input weight zero, so both give the same values),
    on the same actors and the same replay: the shared weights' gradient is the mean of the
    separate critics' and each UAV's bias gets its own critic's, over N."""
    separate, shared = (
        _learner(algo, grad_clip=1e3, shared_critic=s, reward_mode="global+local")
        for s in (False, True)
    )
    for name in ("actor", "target_actor"):
        getattr(shared, name).load_state_dict(getattr(separate, name).state_dict())
    with torch.no_grad():
        for net in ("critic", "target_critic"):
            shared_net = getattr(shared, net)
            shared_net.own_weight.zero_()
            layers = [p for layer in shared_net.linears() for p in layer.parameters()]
            for mine, one in zip(getattr(separate, net).parameters(), layers, strict=True):
                mine.copy_(one.expand_as(mine))
    _filled(separate, shared)
    per_uav = gradients_at_step(separate, "critic")
    own, *one = gradients_at_step(shared, "critic")  # the own-input weight comes first
    assert len(per_uav) == len(one) == 6
    assert own.abs().sum() > 0  # the own-input weight learns too
    N = separate.n_agents
    for k, (g_uavs, g_shared) in enumerate(zip(per_uav, one, strict=True)):
        assert g_shared.abs().sum() > 0
        if k == 1:  # the first layer's bias: each UAV's own
            torch.testing.assert_close(g_shared, g_uavs / N, rtol=1e-4, atol=1e-7)
        else:
            expected = g_uavs.mean(0, keepdim=True)
            torch.testing.assert_close(g_shared, expected, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_a_shared_critic_learns_the_value_of_a_fixed_batch(algo: str) -> None:
    """Repeated updates of the shared critic on one replay drive its TD error down."""
    learner = _learner(algo, shared_critic=True, critic_lr=3e-3)
    _filled(learner)
    losses = [learner.update()["critic_loss"] for _ in range(150)]
    assert sum(losses[-10:]) < 0.5 * sum(losses[:10])


def test_the_whole_network_is_clipped_as_one_where_it_is_shared() -> None:
    net = BatchedMLP(3, [4, 8, 1], shared=True, own_first_bias=True)
    net(torch.randn(5, 4)).square().sum().mul(1e3).backward()
    before = [p.grad.clone() for p in net.parameters() if p.grad is not None]
    clip_grad_per_agent(net, 0.5)
    after = [p.grad for p in net.parameters() if p.grad is not None]
    norm = torch.cat([g.reshape(-1) for g in after]).norm()
    torch.testing.assert_close(norm, torch.tensor(0.5), rtol=1e-4, atol=0)
    scale = after[0].reshape(-1)[0] / before[0].reshape(-1)[0]
    for g_before, g_after in zip(before, after, strict=True):  # one scale for all
        torch.testing.assert_close(g_after, scale * g_before)


def test_a_shared_critic_is_not_combined_with_twin_critics() -> None:
    with pytest.raises(ValueError, match="shared_critic"):
        CONFIGS["maddpg"](shared_critic=True, twin_critics=True)
