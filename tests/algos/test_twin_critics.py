"""The TD3 options (Fujimoto et al. 2018; MATD3 for several agents): twin critics whose target
is the smaller of the two, target policy smoothing, and delayed actor updates."""

from collections.abc import Callable
from typing import Any

import pytest
import torch
from torch import Tensor, nn

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import make, scenario_config


def _filled(*learners: MADDPG, seed: int = 5) -> None:
    """The same 128 random transitions of 3a2o stored in every learner."""
    env = make("3a2o", n_envs=16, seed=seed)
    obs = env.obs
    for _ in range(8):
        actions = torch.rand(16, 3, 2) * 2 - 1
        out = env.step(actions)
        for learner in learners:
            learner.store(obs, actions, out)
        obs = out.obs


def _learner(seed: int = 5, **fields: Any) -> MADDPG:
    config = CONFIGS["maddpg"](hidden=16, buffer_size=1000, batch_size=64, grad_clip=1e3, **fields)
    return MADDPG(config, scenario_config("3a2o"), seed=seed)


def _grads_at_step(learner: MADDPG, net: str) -> list[Tensor]:
    """The gradients of ``net`` ("actor" or "critic") at its optimiser step of one update (the
    step itself skipped)."""
    seen: list[Tensor] = []
    module: nn.Module = getattr(learner, net)

    def record(*_: object) -> None:
        seen.extend(p.grad.clone() for p in module.parameters() if p.grad is not None)

    getattr(learner, f"{net}_opt").step = record
    learner.update()
    return seen


def _first_critics_of(twin: MADDPG, single: MADDPG, shift: Callable[[Tensor], None]) -> None:
    """Give ``single`` the twin's first critics (rows 0..N-1), their targets and the actors;
    make the twin's second target critics copies of its first, then ``shift`` their last
    layer's bias."""
    N = single.n_agents
    with torch.no_grad():
        for name in ("critic", "target_critic"):
            for mine, twins in zip(
                getattr(single, name).parameters(),
                getattr(twin, name).parameters(),
                strict=True,
            ):
                mine.copy_(twins[:N])
        # The twin's second target critics: copies of its first ones, then shifted.
        for twins in twin.target_critic.parameters():
            twins[N:] = twins[:N]
        shift(twin.target_critic.linears()[-1].bias[N:])
    single.actor.load_state_dict(twin.actor.state_dict())
    single.target_actor.load_state_dict(twin.target_actor.state_dict())


def test_twin_critics_are_two_per_uav_and_the_actor_is_unchanged() -> None:
    env_config = scenario_config("5a5o")
    for algo in ("maddpg", "cmd-maddpg"):
        for twin, stacked in ((False, 5), (True, 10)):
            config = CONFIGS[algo](hidden=16, buffer_size=1000, twin_critics=twin)
            learner = LEARNERS[algo](config, env_config)
            assert {p.shape[0] for p in learner.critic.parameters()} == {stacked}
            assert {p.shape[0] for p in learner.target_critic.parameters()} == {stacked}
            assert {p.shape[0] for p in learner.actor.parameters()} == {5}


@pytest.mark.parametrize("second_is", ["higher", "lower"])
def test_the_critics_learn_toward_the_smaller_of_the_two_targets(second_is: str) -> None:
    """The twin's first critics get the gradient a single critic gets from the smaller of
    the two target values: its own target when the second is higher, the second's (here: a
    copy lowered by 3) when it is lower."""
    twin, single = _learner(twin_critics=True), _learner()
    offset = 3.0 if second_is == "higher" else -3.0

    def shift(second_bias: Tensor) -> None:
        second_bias += offset
        if offset < 0:  # the smaller one is the lowered copy: give it to the single critic
            single.target_critic.linears()[-1].bias.add_(offset)

    _first_critics_of(twin, single, shift)
    _filled(twin, single)
    twin_grads, single_grads = _grads_at_step(twin, "critic"), _grads_at_step(single, "critic")
    N = single.n_agents
    for g_twin, g_single in zip(twin_grads, single_grads, strict=True):
        assert g_single.abs().sum() > 0
        torch.testing.assert_close(g_twin[:N], g_single, rtol=1e-4, atol=1e-6)


def test_the_actors_follow_the_first_critic_only() -> None:
    twin, single = _learner(twin_critics=True), _learner()
    _first_critics_of(twin, single, lambda bias: None)
    with torch.no_grad():  # the second critics differ, and must not matter to the actors
        for twins in twin.critic.parameters():
            twins[single.n_agents :] = torch.randn_like(twins[single.n_agents :])
    _filled(twin, single)
    for g_twin, g_single in zip(
        _grads_at_step(twin, "actor"), _grads_at_step(single, "actor"), strict=True
    ):
        assert g_single.abs().sum() > 0
        torch.testing.assert_close(g_twin, g_single, rtol=1e-4, atol=1e-7)


def _target_inputs(learner: MADDPG) -> Tensor:
    """The joint input (b, In) the target critics saw in one update (one for all)."""
    seen: list[Tensor] = []

    def hook(_: nn.Module, args: tuple[Tensor, ...]) -> None:
        seen.append(args[0].clone())

    handle = learner.target_critic.register_forward_pre_hook(hook)
    learner.update()
    handle.remove()
    return seen[0]


@pytest.mark.parametrize("clip", [0.0, 0.1])
def test_target_smoothing_noise_moves_only_the_actions_and_within_its_clip(clip: float) -> None:
    plain = _learner()
    smoothed = _learner(target_noise=1.0, target_noise_clip=clip)
    _filled(plain, smoothed)
    without, with_noise = _target_inputs(plain), _target_inputs(smoothed)
    N, D = plain.n_agents, plain.obs_dim
    actions = slice(N * D, N * D + 2 * N)
    torch.testing.assert_close(with_noise[:, : N * D], without[:, : N * D])  # same batch
    moved = (with_noise[:, actions] - without[:, actions]).abs()
    assert moved.max() <= clip + 1e-6
    if clip > 0:
        assert moved.mean() > clip / 4  # a std of 1 clipped at 0.1 mostly reaches the clip


def test_a_policy_delay_moves_the_actors_and_targets_every_second_update_only() -> None:
    learner = _learner(policy_delay=2)
    _filled(learner)

    def snapshot(name: str) -> list[Tensor]:
        return [p.detach().clone() for p in getattr(learner, name).parameters()]

    moved_at: dict[str, list[bool]] = {
        name: [] for name in ("actor", "critic", "target_actor", "target_critic")
    }
    for _ in range(4):
        before = {name: snapshot(name) for name in moved_at}
        learner.update()
        for name, old in before.items():
            changed = any(not torch.equal(a, b) for a, b in zip(old, snapshot(name), strict=True))
            moved_at[name].append(changed)
    assert moved_at["critic"] == [True] * 4
    for name in ("actor", "target_actor", "target_critic"):
        assert moved_at[name] == [False, True, False, True], name


def test_the_reported_q_is_each_uavs_first_critic() -> None:
    learner = _learner(twin_critics=True)
    env = make("3a2o", n_envs=4, seed=3)
    actions = torch.rand(4, 3, 2) * 2 - 1
    batch = learner.transition(env.obs, actions, env.step(actions))
    before = learner.critic_q(batch)
    assert before.shape == (3, 4)
    N = learner.n_agents
    last = learner.critic.linears()[-1].bias
    with torch.no_grad():
        last[N:] += 5.0  # the second critics
    torch.testing.assert_close(learner.critic_q(batch), before)
    with torch.no_grad():
        last[:N] += 5.0  # the first
    torch.testing.assert_close(learner.critic_q(batch), before + 5.0)
