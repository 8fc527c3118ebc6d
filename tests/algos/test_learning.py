"""Learning, measured: a short MADDPG run beats the random policy by a clear margin."""

from pathlib import Path
from typing import Any

import pytest

from swarmdeck.env import make
from swarmdeck.evaluate import evaluate, run_episodes
from swarmdeck.train import TrainSpec, train
from tests.algos.test_train import Recorder

PURSUIT: dict[str, Any] = {"n_uavs": 1, "n_targets": 1, "n_threats": 0, "max_steps": 50}


@pytest.mark.slow
def test_maddpg_learns_to_capture_within_a_minute(tmp_path: Path) -> None:
    import torch

    overrides = {
        **PURSUIT,
        "episodes": 1500,
        "n_envs": 32,
        "warmup_transitions": 2000,
        "batch_size": 256,
        "buffer_size": 100_000,
        "noise_decay": 0.3,
    }
    train(TrainSpec(algo="maddpg", seed=0, overrides=overrides, out=tmp_path), Recorder())
    learned = evaluate(200, checkpoint=tmp_path, seed=99)["capture_rate"]["mean"]

    env = make("3a2o", n_envs=100, seed=99, **PURSUIT)
    generator = torch.Generator().manual_seed(0)
    random = run_episodes(env, lambda e: torch.rand(100, 1, 2, generator=generator) * 2 - 1, 200)
    random_rate = sum(random["capture_rate"]) / 200
    assert random_rate < 0.3
    assert learned > random_rate + 0.4
