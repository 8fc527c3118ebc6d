"""The complex memory driver, the δ estimator and what the replay stores."""

import math

import pytest
import torch

from swarmdeck.algos.cmd_maddpg import CMDMADDPG, HeadingEstimator, MemoryActor
from swarmdeck.algos.configs import CmdMaddpgConfig
from swarmdeck.env import make, scenario_config
from tests.algos.rollout import explore_and_store


def small_config(**overrides: object) -> CmdMaddpgConfig:
    base: dict[str, object] = {
        "n_envs": 4,
        "buffer_size": 1000,
        "batch_size": 16,
        "warmup_transitions": 0,
        "memory_size": 8,
        "hidden": 16,
    }
    return CmdMaddpgConfig(**{**base, **overrides})  # type: ignore[arg-type]


def test_memory_is_read_before_it_is_written_in_agent_order() -> None:
    torch.manual_seed(0)
    actor = MemoryActor(n_agents=3, obs_dim=5, memory=4, hidden=8)
    obs = torch.randn(2, 3, 5)
    start = torch.randn(2, 4)
    logits, seen, final = actor.in_turn(obs, start)
    assert logits.shape == (2, 3, 2)
    assert seen.shape == (2, 3, 4)
    assert torch.equal(seen[:, 0], start)  # UAV 0 sees the memory as the step found it
    # UAV 1 sees exactly what UAV 0 wrote, UAV 2 what UAV 1 wrote.
    _, after_0 = actor.agent(0, obs[:, 0], start)
    _, after_1 = actor.agent(1, obs[:, 1], after_0)
    _, after_2 = actor.agent(2, obs[:, 2], after_1)
    torch.testing.assert_close(seen[:, 1], after_0)
    torch.testing.assert_close(seen[:, 2], after_1)
    torch.testing.assert_close(final, after_2)
    # The batched forward with the memories each agent saw gives the same actions.
    batched, written = actor(obs.transpose(0, 1), seen.transpose(0, 1))
    torch.testing.assert_close(batched.transpose(0, 1), logits)
    torch.testing.assert_close(written[2], final)


def test_changing_a_later_agents_observation_does_not_change_earlier_reads() -> None:
    torch.manual_seed(1)
    actor = MemoryActor(n_agents=3, obs_dim=5, memory=4, hidden=8)
    obs = torch.randn(1, 3, 5)
    other = obs.clone()
    other[:, 2] += 1.0
    _, seen_a, _ = actor.in_turn(obs, torch.zeros(1, 4))
    _, seen_b, _ = actor.in_turn(other, torch.zeros(1, 4))
    assert torch.equal(seen_a, seen_b)  # UAV 2 writes last: nobody read its write this step


def test_replay_stores_the_memory_seen_at_t_and_t_plus_1() -> None:
    env = make("3a2o", n_envs=4, seed=0)
    learner = CMDMADDPG(small_config(), env.config, seed=0)
    learner.begin(4)
    obs = env.obs
    actions = learner.act(obs)
    seen_t = learner._seen.clone()
    memory_after_t = learner.memory.clone()
    out = env.step(actions)
    learner.store(obs, actions, out)
    stored = learner.buffer.data
    torch.testing.assert_close(stored["memory"][:4], seen_t)
    assert torch.equal(stored["memory"][:4, 0], torch.zeros(4, 8))  # episodes start empty
    # At t+1 UAV 0 sees the memory the last UAV wrote at t; acting at t+1 sees the same.
    torch.testing.assert_close(stored["next_memory"][:4, 0], memory_after_t)
    learner.act(out.obs)
    torch.testing.assert_close(stored["next_memory"][:4], learner._seen)


def test_memory_is_emptied_when_an_episode_ends() -> None:
    env = make("3a2o", n_envs=2, seed=0, max_steps=3)
    learner = CMDMADDPG(small_config(n_envs=2), env.config, seed=0)
    learner.begin(2)
    obs = env.obs
    for _ in range(3):
        actions = learner.act(obs)
        out = env.step(actions)
        learner.store(obs, actions, out)
        obs = out.obs
    assert bool(out.done.all())
    assert torch.equal(learner.memory, torch.zeros(2, 8))
    learner.act(obs)
    assert torch.equal(learner._seen[:, 0], torch.zeros(2, 8))


def test_delta_concentrates_on_the_heading_a_target_follows() -> None:
    # One target moving steadily east (heading 0), fuzzy noise 0.02: δ should find east.
    config = scenario_config("3a2o", n_uavs=1, n_targets=1, n_threats=0, target_position_noise=0.02)
    env = make(
        "3a2o",
        n_envs=64,
        seed=3,
        n_uavs=1,
        n_targets=1,
        n_threats=0,
        target_position_noise=0.02,
        target_turn_prob=0.0,
        target_min_speed=0.008,
        target_max_speed=0.008,
        max_steps=1000,
    )
    env.place(
        target_pos=torch.full((64, 1, 2), -0.6).index_fill(2, torch.tensor([1]), 0.0),
        target_heading=torch.zeros(64, 1, dtype=torch.long),
        uav_pos=torch.full((64, 1, 2), 0.8),
    )
    estimator = HeadingEstimator(config, 0.3, 0.05, speed=0.008, device=torch.device("cpu"))
    estimator.reset(env.obs)
    for _ in range(25):
        env.step(torch.full((64, 1, 2), -1.0))
        delta = estimator.update(env.obs)
    assert delta.shape == (64, 1, 8)
    torch.testing.assert_close(delta.sum(-1), torch.ones(64, 1))
    east = delta[:, 0, 0]
    assert east.mean().item() > 0.6
    assert (delta[:, 0].argmax(-1) == 0).float().mean().item() > 0.8
    features = estimator.features(delta)
    assert features.shape == (64, 10)
    assert features[:, 8].mean().item() > 0.6  # the δ-weighted heading points east


def test_delta_stays_uniform_without_evidence() -> None:
    config = scenario_config("3a2o")
    estimator = HeadingEstimator(config, 0.3, 0.05, 0.007, torch.device("cpu"))
    env = make("3a2o", n_envs=2, seed=0)
    estimator.reset(env.obs)
    torch.testing.assert_close(estimator.delta, torch.full((2, 3, 8), 1 / 8))  # no history yet
    delta = estimator.update(env.obs)
    assert math.isclose(float(delta.sum()), 6.0, rel_tol=1e-5)


def test_critic_gets_delta_features_and_update_runs() -> None:
    env = make("3a2o", n_envs=4, seed=0)
    learner = CMDMADDPG(small_config(), env.config, seed=0)
    learner.begin(4)
    explore_and_store(learner, env, steps=8, noise_std=0.3)
    assert learner.buffer.size == 32
    assert learner.buffer.data["delta"].shape[1:] == (3 * 10,)
    before = [p.clone() for p in learner.actor.parameters()]
    stats = learner.update()
    assert all(math.isfinite(v) for v in stats.values())
    assert any(
        not torch.equal(a, b) for a, b in zip(before, learner.actor.parameters(), strict=True)
    )


@pytest.mark.parametrize("mode", ["global", "global+local"])
def test_reward_mode_sets_the_environments_weights(mode: str) -> None:
    overrides = small_config(reward_mode=mode).env_overrides()
    assert overrides["local_reward_weight"] == (1.0 if mode == "global+local" else 0.0)
