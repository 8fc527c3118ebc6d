"""``update_dtype=bfloat16``: the updates' hidden layers in bfloat16, everything else float32."""

from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.algos.own_action import q_with_own_action
from swarmdeck.env import make, scenario_config
from tests.algos.rollout import explore_and_store

SETTINGS = [
    ("maddpg", {}),
    ("cmd-maddpg", {}),
    ("maddpg", {"zone_critic": True, "twin_critics": True}),
]


def learner_after_steps(algo: str, fields: dict[str, Any], update_dtype: str) -> MADDPG:
    config = CONFIGS[algo](
        n_envs=4, buffer_size=1000, batch_size=64, hidden=32, update_dtype=update_dtype, **fields
    )
    learner = LEARNERS[algo](config, scenario_config("3a2o"), seed=5)
    learner.begin(4)
    explore_and_store(learner, make("3a2o", n_envs=4, seed=5), 30, noise_std=0.5)
    return learner


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), dim=0))


@pytest.mark.parametrize(("algo", "fields"), SETTINGS)
def test_a_bfloat16_update_follows_the_float32_one_closely_but_not_exactly(
    algo: str, fields: dict[str, Any]
) -> None:
    full = learner_after_steps(algo, fields, "float32")
    low = learner_after_steps(algo, fields, "bfloat16")
    # Acting and storing are float32 either way: the same transitions went in.
    index = torch.arange(full.buffer.size)
    for name, value in full.buffer.rows(index).items():
        assert torch.equal(value, low.buffer.rows(index)[name]), name

    stats_full, stats_low = full.update(), low.update()

    networks = ["critic", "actor", *(["zone_q"] if "zone_critic" in fields else [])]
    for name in networks:
        pairs = zip(getattr(full, name).parameters(), getattr(low, name).parameters(), strict=True)
        grads = [(a.grad, b.grad) for a, b in pairs if a.grad is not None]
        assert grads, name
        for (a, b), p in zip(grads, getattr(low, name).parameters(), strict=False):
            assert p.dtype == b.dtype == torch.float32  # weights and gradients stay float32
            assert cosine(a, b) > 0.98, name
        # Not bit for bit: the hidden layers did run in bfloat16.
        assert any(not torch.equal(a, b) for a, b in grads), name
    assert stats_low["q_mean"] == pytest.approx(stats_full["q_mean"], rel=0.05, abs=1e-2)


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_only_the_hidden_layers_are_lowered(algo: str) -> None:
    learner = learner_after_steps(algo, {}, "bfloat16")
    batch = learner.buffer.sample(64, torch.Generator().manual_seed(0))
    stored_in = learner._critic_input(
        batch["obs"].reshape(64, -1),
        batch["action"].reshape(64, -1),
        learner.critic_extra(batch, nxt=False),
    )
    joint = stored_in.expand(learner.n_critics, -1, -1)
    with learner.lowered():
        hidden = learner.critic.linears()[0](joint)
        q = learner.critic(joint)
        logits = learner.actor_logits(learner.actor, batch, nxt=False)
        fresh = torch.tanh(logits)
        actor_q = q_with_own_action(
            learner.critic, stored_in, fresh, batch["action"], learner.obs_dim
        )
    assert hidden.dtype == torch.bfloat16
    assert q.dtype == logits.dtype == actor_q.dtype == torch.float32
    # Outside the update's context the same networks compute in float32 throughout.
    assert learner.critic.linears()[0](joint).dtype == torch.float32
    torch.testing.assert_close(q, learner.critic(joint), rtol=0.05, atol=0.05)


def test_float32_updates_leave_autocast_off() -> None:
    learner = learner_after_steps("maddpg", {}, "float32")
    x = torch.zeros(3, 2, 2)
    with learner.lowered():
        assert not torch.is_autocast_enabled(x.device.type)
