"""``priority_replay``: draws in proportion to the TD errors, weights that undo the skew."""

import copy
import dataclasses
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import Tensor

from swarmdeck.algos import CONFIGS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.algos.replay import PRIORITY_EPS, ReplayBuffer
from swarmdeck.env import scenario_config
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.train import train
from tests.algos.rollout import explore_and_store
from tests.algos.test_train import Recorder, tiny


def buffer(alpha: float, rows: int = 4) -> ReplayBuffer:
    replay = ReplayBuffer(16, {"x": ()}, torch.device("cpu"), priority_exponent=alpha)
    replay.add({"x": torch.arange(rows, dtype=torch.float32)})
    return replay


def test_draws_follow_the_priorities_and_new_rows_enter_at_the_largest() -> None:
    replay = buffer(alpha=0.5)
    assert replay.priorities is not None
    replay.update_priorities(torch.arange(4), torch.tensor([0.0, 1.0, 4.0, 9.0]))
    p = (torch.tensor([0.0, 1.0, 4.0, 9.0]) + PRIORITY_EPS) ** 0.5
    torch.testing.assert_close(replay.priorities[:4], p)
    generator = torch.Generator().manual_seed(0)
    batch, rows, _ = replay.sample_prioritized(200_000, generator, beta=0.0)
    torch.testing.assert_close(batch["x"], rows.to(torch.float32))  # rows are the drawn ones
    share = torch.bincount(rows, minlength=4).to(torch.float32) / rows.numel()
    torch.testing.assert_close(share, p / p.sum(), atol=0.005, rtol=0)
    replay.add({"x": torch.tensor([7.0])})  # a new transition: the largest priority so far
    assert float(replay.priorities[4]) == pytest.approx(float(p.max()))


@pytest.mark.parametrize("beta", [0.0, 0.4, 1.0])
def test_importance_weights_undo_the_skew_and_stay_at_most_one(beta: float) -> None:
    replay = buffer(alpha=1.0)
    replay.update_priorities(torch.arange(4), torch.tensor([0.5, 1.0, 2.0, 4.0]))
    _, rows, weight = replay.sample_prioritized(64, torch.Generator().manual_seed(1), beta)
    assert replay.priorities is not None
    probability = replay.priorities[:4] / replay.priorities[:4].sum()
    expected = (4 * probability[rows]) ** -beta / (4 * probability.min()) ** -beta
    torch.testing.assert_close(weight, expected)
    assert float(weight.max()) <= 1.0 + 1e-6
    if beta == 1.0:  # full correction: weight x probability is the same for every row
        torch.testing.assert_close(
            weight * probability[rows], (weight * probability[rows])[0].expand(64)
        )


def filled_learner(**fields: Any) -> MADDPG:
    config = CONFIGS["maddpg"](hidden=16, buffer_size=1000, batch_size=64, **fields)
    env_config = scenario_config("3a2o")
    learner = MADDPG(config, env_config, seed=0)
    env = UAVSwarmEnv(env_config, n_envs=32, seed=0)
    explore_and_store(learner, env, steps=6, noise_std=0.5)
    return learner


def test_an_update_weighs_its_loss_and_writes_back_each_rows_largest_td_error() -> None:
    learner = filled_learner(priority_replay=0.6)
    learner.priority_beta = 0.7
    learner.update()  # the rows it drew now hold their own priorities, the rest the first's
    before = copy.deepcopy(learner)
    drawn: list[tuple[dict[str, Tensor], Tensor, Tensor]] = []
    written: list[tuple[Tensor, Tensor]] = []
    draw, write = learner.buffer.sample_prioritized, learner.buffer.update_priorities

    def spy_draw(
        size: int, generator: torch.Generator, beta: float
    ) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        assert beta == 0.7
        drawn.append(draw(size, generator, beta))
        return drawn[-1]

    def spy_write(rows: Tensor, td: Tensor) -> None:
        written.append((rows, td))
        write(rows, td)

    learner.buffer.sample_prioritized = spy_draw  # type: ignore[method-assign, assignment]
    learner.buffer.update_priorities = spy_write  # type: ignore[method-assign, assignment]
    loss = learner.update()["critic_loss"]
    ((batch, rows, weight),) = drawn
    ((written_rows, td),) = written
    assert torch.equal(written_rows, rows)

    # The same quantities from the learner as it was before the update.
    b, N = 64, 3
    with torch.no_grad():
        nxt = torch.tanh(before.actor_logits(before.target_actor, batch, nxt=True))
        next_in = torch.cat(
            (batch["next_obs"].reshape(b, -1), nxt.transpose(0, 1).reshape(b, -1)), -1
        )
        next_q = before.target_critic(next_in.expand(N, -1, -1))[..., 0]
        y = batch["reward"].T + before.config.gamma * (1 - batch["terminated"]) * next_q
        stored = torch.cat((batch["obs"].reshape(b, -1), batch["action"].reshape(b, -1)), -1)
        error = before.critic(stored.expand(N, -1, -1))[..., 0] - y  # (N, b)
    torch.testing.assert_close(td, error.abs().amax(0))
    assert loss == pytest.approx(float((weight * error.square()).mean(-1).sum() / N), rel=1e-5)
    assert not torch.allclose(weight, torch.ones_like(weight))
    assert learner.buffer.priorities is not None
    expected = (error.abs().amax(0) + PRIORITY_EPS) ** 0.6
    last = {int(r): i for i, r in enumerate(rows)}  # a row drawn twice keeps its last value
    picked = torch.tensor(list(last.values()))
    torch.testing.assert_close(learner.buffer.priorities[rows[picked]], expected[picked])


def test_the_default_draws_uniformly_and_keeps_no_priorities() -> None:
    learner = filled_learner()
    assert learner.buffer.priorities is None
    assert "priorities" not in learner.buffer.state_dict()


def test_bad_settings_name_the_field() -> None:
    with pytest.raises(ValueError, match="priority_replay"):
        CONFIGS["maddpg"](priority_replay=0.6, zone_replay_share=0.25)
    with pytest.raises(ValueError, match="priority_replay"):
        CONFIGS["maddpg"](priority_replay=1.5)
    with pytest.raises(ValueError, match="priority_beta"):
        CONFIGS["cmd-maddpg"](priority_beta=-0.1)
    uniform = filled_learner()
    prioritized = filled_learner(priority_replay=0.6)
    with pytest.raises(ValueError, match="priority_replay"):
        prioritized.buffer.load_state_dict(uniform.buffer.state_dict())


def test_a_checkpoint_keeps_the_priorities() -> None:
    learner = filled_learner(priority_replay=0.6)
    learner.update()
    state = learner.buffer.state_dict()
    fresh = filled_learner(priority_replay=0.6)
    fresh.buffer.load_state_dict(copy.deepcopy(state))
    assert fresh.buffer.priorities is not None
    assert learner.buffer.priorities is not None
    torch.testing.assert_close(fresh.buffer.priorities, learner.buffer.priorities)
    assert fresh.buffer.max_priority == learner.buffer.max_priority
    assert dataclasses.replace(learner.config).priority_replay == 0.6


def test_training_raises_beta_from_its_start_to_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[float] = []
    update = MADDPG.update

    def spy(self: MADDPG) -> dict[str, float]:
        seen.append(self.priority_beta)
        return update(self)

    monkeypatch.setattr(MADDPG, "update", spy)
    train(tiny("maddpg", tmp_path, episodes=32, priority_replay=0.6, priority_beta=0.2), Recorder())
    assert seen == sorted(seen)
    # Episodes finish 8 at a time: beta = 0.2 + 0.8 * (episodes done) / 32.
    steps = [0.2 + 0.8 * k / 32 for k in range(0, 33, 8)]
    assert all(any(b == pytest.approx(step) for step in steps) for b in seen)
    assert len({round(b, 6) for b in seen}) >= 3
