"""Filling a learner's replay the way training does, reading one update's gradients, and a
run that trains in seconds, for the learners' unit tests."""

from pathlib import Path

from torch import Tensor

from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.cli import main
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


#: The fields of a run that trains in seconds through the command line.
TINY = ("n_envs=8", "max_steps=30", "warmup_transitions=64", "batch_size=32", "buffer_size=2000")


def train_tiny(out: Path, algo: str, *pairs: str, episodes: int = 16) -> None:
    """Train ``algo`` into ``out`` with ``swarmdeck train`` on a tiny budget, with ``TINY``,
    16 hidden units and the further ``pairs`` (FIELD=VALUE)."""
    argv = ["train", "--algo", algo, "--episodes", str(episodes), "--out", str(out), "--quiet"]
    for pair in (*TINY, "hidden=16", *pairs):
        argv += ["--set", pair]
    assert main(argv) == 0
