"""Filling a learner's replay the way training does, for the learners' unit tests."""

from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env.core import UAVSwarmEnv


def explore_and_store(learner: MADDPG, env: UAVSwarmEnv, steps: int, noise_std: float) -> None:
    """Act in ``env`` with the learner's exploring policy for ``steps`` steps, storing each."""
    obs = env.obs
    for _ in range(steps):
        actions = learner.act(obs, noise_std=noise_std)
        out = env.step(actions)
        learner.store(obs, actions, out)
        obs = out.obs
