"""The PettingZoo view passes PettingZoo's own API tests."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from swarmdeck.env import parallel_env


@pytest.mark.parametrize("scenario", ["3a2o", "5a5o"])
def test_parallel_api(scenario: str) -> None:
    parallel_api_test(parallel_env(scenario, seed=0, max_steps=40), num_cycles=120)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: parallel_env("3a2o", max_steps=30))


def test_episode_runs_to_the_end_and_reports_metrics() -> None:
    env = parallel_env("3a2o", seed=1, max_steps=15)
    obs, infos = env.reset(seed=3)
    assert set(obs) == {"uav_0", "uav_1", "uav_2"}
    steps = 0
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
        assert all(isinstance(r, float) for r in rewards.values())
        assert "threat_collision" in infos["uav_0"]
    assert steps <= 15
    assert truncations["uav_0"] or terminations["uav_0"]
    assert set(infos["uav_0"]["episode"]) >= {"tec", "capture_rate", "efficiency"}
    assert env.state().shape == (3 * env.observation_space("uav_0").shape[0],)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"uav_0": np.zeros(2, dtype=np.float32)})


def test_unknown_agent_is_refused() -> None:
    env = parallel_env("3a2o", seed=1)
    env.reset()
    with pytest.raises(ValueError, match="unknown agent 'uav_9'"):
        env.step({"uav_9": np.zeros(2, dtype=np.float32)})
