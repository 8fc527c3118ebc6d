"""``n_step``: critic targets from n steps of real reward, cut at each episode's end."""

import pytest
import torch

from swarmdeck.algos import CONFIGS
from swarmdeck.algos.common import NStepWindow
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import make, scenario_config
from swarmdeck.env.core import UAVSwarmEnv


def _step(
    t: int, done: list[bool], terminated: list[bool]
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Step ``t`` of two envs with one UAV each: reward t + 1 (env 0) and 10 (t + 1) (env 1),
    next_obs t + 1, obs t."""
    batch = {
        "obs": torch.full((2, 1, 1), float(t)),
        "reward": torch.tensor([[t + 1.0], [10.0 * (t + 1)]]),
        "next_obs": torch.full((2, 1, 1), float(t + 1)),
        "terminated": torch.tensor(terminated, dtype=torch.float32),
    }
    return batch, torch.tensor(done)


def test_the_window_sums_discounted_rewards_and_stops_at_the_episode_end() -> None:
    window = NStepWindow(3, gamma=0.5)
    # Env 0 runs on; env 1's episode ends (captured) at step 1 and a new one starts at 2.
    steps = [
        _step(0, [False, False], [False, False]),
        _step(1, [False, True], [False, True]),
        _step(2, [False, False], [False, False]),
        _step(3, [False, False], [False, False]),
    ]
    assert window.push(*steps[0]) is None
    assert window.push(*steps[1]) is None
    ready = window.push(*steps[2])
    assert ready is not None
    first, flags = ready
    assert flags is None
    assert first["obs"][:, 0, 0].tolist() == [0.0, 0.0]  # step 0's own
    # Env 0: 1 + 0.5 * 2 + 0.25 * 3, then bootstraps from step 2's next_obs with 0.5 ** 3.
    # Env 1: 10 + 0.5 * 20, its episode ended at step 1: next_obs 2, terminated, 0.5 ** 2.
    assert first["reward"][:, 0].tolist() == [2.75, 20.0]
    assert first["next_obs"][:, 0, 0].tolist() == [3.0, 2.0]
    assert first["terminated"].tolist() == [0.0, 1.0]
    assert first["discount"].tolist() == [0.125, 0.25]
    second, _ = window.push(*steps[3]) or ({}, None)
    # From step 1: env 1's step 1 ends its episode at once.
    assert second["reward"][:, 0].tolist() == [2 + 0.5 * 3 + 0.25 * 4, 20.0]
    assert second["discount"].tolist() == [0.125, 0.5]


def test_flags_count_only_the_steps_of_the_same_episode() -> None:
    window = NStepWindow(2, gamma=0.9)
    batch, done = _step(0, [True, False], [True, False])
    window.push(batch, done, torch.tensor([False, False]))
    batch, done = _step(1, [False, False], [False, False])
    ready = window.push(batch, done, torch.tensor([True, True]))
    assert ready is not None
    _, flags = ready
    assert flags is not None
    assert flags.tolist() == [False, True]  # env 0's flagged step is the next episode's


def _store_random_steps(learner: MADDPG, env: UAVSwarmEnv, steps: int) -> None:
    """Step ``env`` with random actions and store each step's transitions in ``learner``."""
    for _ in range(steps):
        actions = torch.rand(env.n_envs, env.n_uavs, 2) * 2 - 1
        obs = env.obs
        learner.store(obs, actions, env.step(actions))


def _learner(n_step: int, seed: int = 2) -> MADDPG:
    config = CONFIGS["maddpg"](hidden=8, buffer_size=1000, batch_size=32, n_step=n_step)
    return MADDPG(config, scenario_config("3a2o", max_steps=6), seed=seed)


@pytest.mark.parametrize("n_step", [1, 4])
def test_the_replay_holds_each_step_once_its_n_steps_are_complete(n_step: int) -> None:
    learner = _learner(n_step)
    env = make("3a2o", n_envs=5, seed=2, max_steps=6)
    for t in range(10):
        _store_random_steps(learner, env, 1)
        assert learner.buffer.size == 5 * max(0, t + 2 - n_step)
    assert ("discount" in learner.buffer.data) == (n_step > 1)
    if n_step > 1:  # episodes of 6 steps: a window starting at step 3-5 is cut at the end
        stored = learner.buffer.data["discount"][: learner.buffer.size]
        assert float(stored.min()) == pytest.approx(0.95**4)  # windows within an episode
        assert float(stored.max()) == pytest.approx(0.95)  # one cut after its first step
        assert len(set(stored.tolist())) == 4


def test_the_critic_target_bootstraps_with_the_stored_discount() -> None:
    """On the same replayed transitions, a stored discount of gamma gives the one-step
    learner's update, and a discount of 0 the update of transitions that all terminated."""
    one = _learner(1)
    _store_random_steps(one, make("3a2o", n_envs=8, seed=2, max_steps=6), 6)

    def critic_loss(learner: MADDPG) -> float:
        return learner.update()["critic_loss"]

    for discount, terminated in ((0.95, None), (0.0, 1.0)):
        first, n_step = _learner(1), _learner(3)  # the same initial weights and generator
        replayed = one.buffer.rows(torch.arange(one.buffer.size))
        stored_discount = torch.full_like(replayed["terminated"], discount)
        n_step.buffer.add({**replayed, "discount": stored_discount})
        if terminated is not None:
            replayed["terminated"] = torch.full_like(replayed["terminated"], terminated)
        first.buffer.add(replayed)
        assert critic_loss(n_step) == pytest.approx(critic_loss(first), rel=1e-6)
