"""Filling a learner's replay the way training does, and reading one update's gradients,
for the learners' unit tests."""

from torch import Tensor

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


def gradients_at_step(learner: MADDPG, net: str) -> list[Tensor]:
    """The gradients of ``net`` ("actor" or "critic") at its optimiser step of one update,
    in its parameters' order (the step itself skipped, so the weights stay as they were)."""
    seen: list[Tensor] = []
    module = getattr(learner, net)

    def record(*_: object) -> None:
        seen.extend(p.grad.clone() for p in module.parameters() if p.grad is not None)

    getattr(learner, f"{net}_opt").step = record
    learner.update()
    return seen
