"""The replay ring: uniform sampling, and the share drawn from flagged transitions."""

from typing import Any

import pytest
import torch

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.replay import ReplayBuffer
from swarmdeck.env import make, scenario_config

CPU = torch.device("cpu")


def filled(share: float, capacity: int, batches: list[list[bool]]) -> ReplayBuffer:
    """A ring whose one field ``id`` holds each transition's insertion number; ``batches``
    are the flags of the transitions added, one ``add`` per list."""
    buffer = ReplayBuffer(capacity, {"id": ()}, CPU, flagged_share=share)
    added = 0
    for flags in batches:
        ids = torch.arange(added, added + len(flags), dtype=torch.float32)
        buffer.add({"id": ids}, torch.tensor(flags))
        added += len(flags)
    return buffer


def flagged_ids(batches: list[list[bool]], capacity: int) -> set[int]:
    """The insertion numbers of the flagged transitions still in a ring of ``capacity``."""
    flags = [f for batch in batches for f in batch]
    kept = range(max(0, len(flags) - capacity), len(flags))
    return {i for i in kept if flags[i]}


# Flags over 5 adds into a ring of 10: 23 transitions, so the first 13 are overwritten,
# including flagged ones at the ring's wrap and in the middle of an add.
BATCHES = [
    [True, False, False, True, True],
    [False, True, False, False, False, True, False],
    [True, True, False],
    [False, False, False, True],
    [False, True, False, False],
]


def test_the_ring_tracks_exactly_the_flagged_transitions_it_still_holds() -> None:
    for k in range(1, len(BATCHES) + 1):  # after every add, wraps included
        assert filled(0.5, 10, BATCHES[:k]).flagged == len(flagged_ids(BATCHES[:k], 10))
    buffer = filled(0.5, 10, BATCHES)
    ids = buffer.sample(400, torch.Generator().manual_seed(0))["id"].long().tolist()
    held = set(range(13, 23))
    assert flagged_ids(BATCHES, 10) == {13, 18, 20}  # 0, 3, 4 and 12 were overwritten
    assert set(ids) <= held  # nothing overwritten is ever drawn
    assert set(ids[:200]) == {13, 18, 20}  # the flagged share: every flagged one, only them
    assert set(ids[200:]) == held  # the rest uniformly from the whole ring


def test_without_flagged_transitions_the_batch_is_uniform() -> None:
    buffer = filled(0.5, 10, [[False] * 6])
    assert buffer.flagged == 0
    ids = buffer.sample(200, torch.Generator().manual_seed(0))["id"].long().tolist()
    assert set(ids) == set(range(6))


def test_share_zero_samples_as_the_plain_ring_does() -> None:
    plain = filled(0.0, 10, BATCHES)
    assert plain.flag_ids is None  # nothing kept
    ordinary = ReplayBuffer(10, {"id": ()}, CPU)
    added = 0
    for flags in BATCHES:
        ordinary.add({"id": torch.arange(added, added + len(flags), dtype=torch.float32)})
        added += len(flags)
    a = plain.sample(64, torch.Generator().manual_seed(1))["id"]
    b = ordinary.sample(64, torch.Generator().manual_seed(1))["id"]
    assert torch.equal(a, b)


def test_the_flagged_positions_survive_a_state_round_trip() -> None:
    buffer = filled(0.25, 10, BATCHES)
    restored = ReplayBuffer(10, {"id": ()}, CPU, flagged_share=0.25)
    restored.load_state_dict(buffer.state_dict())
    assert restored.flagged == buffer.flagged
    a = buffer.sample(64, torch.Generator().manual_seed(2))["id"]
    b = restored.sample(64, torch.Generator().manual_seed(2))["id"]
    assert torch.equal(a, b)
    more = [False, True, False]  # and both go on alike
    buffer.add({"id": torch.tensor([23.0, 24.0, 25.0])}, torch.tensor(more))
    restored.add({"id": torch.tensor([23.0, 24.0, 25.0])}, torch.tensor(more))
    assert restored.flagged == buffer.flagged == len(flagged_ids([*BATCHES, more], 10))


def test_a_replay_saved_without_flags_is_refused_naming_the_field() -> None:
    plain = filled(0.0, 10, BATCHES)
    shared = filled(0.25, 10, BATCHES[:1])
    held = shared.rows(torch.arange(shared.size))["id"]
    with pytest.raises(ValueError, match="zone_replay_share"):
        shared.load_state_dict(plain.state_dict())
    # Refused before anything was overwritten.
    assert torch.equal(shared.rows(torch.arange(shared.size))["id"], held)


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_the_learner_flags_the_steps_where_a_uav_paid_a_zone_penalty(algo: str) -> None:
    # A wide warning ring, so that some steps pay the zone terms and some do not.
    env_fields: dict[str, Any] = {"warning_margin": 0.2}
    config = CONFIGS[algo](n_envs=8, buffer_size=1000, batch_size=64, hidden=16)
    shared = CONFIGS[algo](**{**config.__dict__, "zone_replay_share": 0.5})
    env = make("5a5o", n_envs=8, seed=5, **env_fields, **config.env_overrides())
    learner = LEARNERS[algo](shared, env.config, seed=5)
    learner.begin(8)
    obs, paid = env.obs, 0
    for _ in range(12):
        actions = learner.act(obs, 0.5)
        out = env.step(actions)
        terms = out.reward_terms
        paid += int(((terms["threat_collision"] + terms["early_warning"]) != 0).any(1).sum())
        learner.store(obs, actions, out)
        obs = out.obs
    assert 0 < paid < 12 * 8
    assert learner.buffer.flagged == paid
    learner.update()  # the mixed batch trains


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_replay_bytes_counts_the_flag_ring(algo: str) -> None:
    config = CONFIGS[algo](buffer_size=1000, hidden=16, zone_replay_share=0.1)
    env_config = scenario_config("7a5o")
    learner = LEARNERS[algo](config, env_config)
    buffer = learner.buffer
    assert buffer.flag_ids is not None
    assert LEARNERS[algo].replay_bytes(config, env_config) == buffer.nbytes
    without = LEARNERS[algo](CONFIGS[algo](buffer_size=1000, hidden=16), env_config).buffer
    assert buffer.nbytes - without.nbytes == buffer.flag_ids.nbytes == 8 * 1000


@pytest.mark.parametrize("flagged", [False, True])
@pytest.mark.parametrize("prioritized", [False, True])
@pytest.mark.parametrize("successors", [(), (("obs", "next_obs"),)], ids=["plain", "successor"])
def test_allocated_bytes_is_what_a_new_ring_holds(
    flagged: bool, prioritized: bool, successors: tuple[tuple[str, str], ...]
) -> None:
    specs = {"obs": (3, 4), "action": (3, 2), "reward": (3,), "next_obs": (3, 4)}
    buffer = ReplayBuffer(
        500,
        specs,
        torch.device("cpu"),
        flagged_share=0.1 if flagged else 0.0,
        priority_exponent=0.6 if prioritized else 0.0,
        successors=successors,
    )
    counted = ReplayBuffer.allocated_bytes(500, specs, flagged, prioritized, successors)
    assert counted == buffer.nbytes


SPECS = {"obs": (2, 3), "action": (2, 2), "done": ()}


def numbered(start: int, n: int) -> dict[str, torch.Tensor]:
    """``n`` transitions whose every value encodes its transition's number (start, ...)."""
    ids = torch.arange(start, start + n, dtype=torch.float32)
    return {
        "obs": ids[:, None, None] + torch.arange(6.0).reshape(2, 3) / 10,
        "action": -ids[:, None, None] - torch.arange(4.0).reshape(2, 2) / 10,
        "done": ids,
    }


def test_a_sampled_transitions_fields_all_come_from_the_one_transition_added() -> None:
    buffer = ReplayBuffer(8, SPECS, CPU)
    buffer.add(numbered(0, 5))
    buffer.add(numbered(5, 6))  # wraps: 11 added, rows hold 3..10
    batch = buffer.sample(64, torch.Generator().manual_seed(0))
    ids = batch["done"]
    assert set(ids.long().tolist()) <= set(range(3, 11))
    expected = numbered(0, 11)
    for name, values in batch.items():
        assert values.shape == (64, *SPECS[name])
        assert values.is_contiguous()
        assert torch.equal(values, expected[name][ids.long()])


def test_the_fields_are_views_of_one_table_saved_once() -> None:
    buffer = ReplayBuffer(8, SPECS, CPU)
    buffer.add(numbered(0, 5))
    assert buffer.table.shape == (8, 6 + 4 + 1)
    for view in buffer.data.values():
        assert view.untyped_storage().data_ptr() == buffer.table.untyped_storage().data_ptr()
    state = buffer.state_dict()
    restored = ReplayBuffer(8, SPECS, CPU)
    restored.load_state_dict(state)
    assert torch.equal(restored.table, buffer.table)


def test_a_replay_saved_field_by_field_loads_into_the_table() -> None:
    # Checkpoints written before the ring was one table hold a tensor per field.
    buffer = ReplayBuffer(8, SPECS, CPU)
    buffer.add(numbered(0, 5))
    old = {"cursor": 5, "size": 5, "data": {k: v.clone() for k, v in buffer.data.items()}}
    restored = ReplayBuffer(8, SPECS, CPU)
    restored.load_state_dict(old)
    assert torch.equal(restored.table, buffer.table)
    a = buffer.sample(32, torch.Generator().manual_seed(3))
    b = restored.sample(32, torch.Generator().manual_seed(3))
    assert all(torch.equal(a[k], b[k]) for k in SPECS)
