"""The replay keeps each observation once: next_obs (and CMD-MADDPG's next_delta) read back as
it was added, in every case."""

import pytest
import torch

from swarmdeck.algos.replay import SPILL_SHARE, ReplayBuffer

CPU = torch.device("cpu")
SPECS: dict[str, tuple[int, ...]] = {"obs": (2, 3), "action": (2, 2), "next_obs": (2, 3)}


def stream(steps: int, n_envs: int, end_every: int, seed: int = 0) -> list[dict[str, torch.Tensor]]:
    """One add per step of ``n_envs`` envs, as the training loop makes them: each env's next
    transition starts from the last one's next_obs, except after its episode ended (about
    one step in ``end_every``), when it starts from a fresh observation."""
    generator = torch.Generator().manual_seed(seed)
    obs = torch.randn(n_envs, 2, 3, generator=generator)
    batches = []
    for _ in range(steps):
        next_obs = torch.randn(n_envs, 2, 3, generator=generator)
        action = torch.randn(n_envs, 2, 2, generator=generator)
        batches.append({"obs": obs, "action": action, "next_obs": next_obs})
        ended = torch.rand(n_envs, generator=generator) < 1 / end_every
        fresh = torch.randn(n_envs, 2, 3, generator=generator)
        obs = torch.where(ended[:, None, None], fresh, next_obs)
    return batches


def held(buffer: ReplayBuffer, added: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """What a ring of ``buffer.capacity`` should hold of the transitions ``added``, row by
    row (transition k in row k % capacity)."""
    every = {name: torch.cat([batch[name] for batch in added]) for name in added[0]}
    total = len(every["obs"])
    kept = torch.arange(max(0, total - buffer.capacity), total)
    rows = kept % buffer.capacity
    order = torch.argsort(rows)
    return {name: values[kept[order]] for name, values in every.items()}


def stored(buffer: ReplayBuffer) -> dict[str, torch.Tensor]:
    return buffer.rows(torch.arange(buffer.size))


def loads_and_goes_on(
    old: ReplayBuffer,
    state: dict[str, object],
    new: ReplayBuffer,
    rest: list[dict[str, torch.Tensor]],
) -> None:
    """``new``, loaded from ``state`` (what ``old`` saved), holds what ``old`` holds, and
    still does after ``rest`` is added to both."""
    new.load_state_dict(state)
    assert all(torch.equal(stored(new)[k], v) for k, v in stored(old).items())
    for batch in rest:
        old.add(batch)
        new.add(batch)
    assert all(torch.equal(stored(new)[k], v) for k, v in stored(old).items())


@pytest.mark.parametrize(("capacity", "n_envs", "end_every"), [(40, 4, 5), (37, 4, 1), (9, 5, 3)])
def test_next_obs_reads_back_as_added_across_episode_ends_and_wraps(
    capacity: int, n_envs: int, end_every: int
) -> None:
    # end_every=1: nearly every step ends an episode, so the spills outgrow their first room;
    # 37 is no multiple of 4; a ring of 9 is overwritten by most of each add of 5.
    buffer = ReplayBuffer(capacity, SPECS, CPU, successors=[("obs", "next_obs")])
    assert "next_obs" not in buffer.data
    batches = stream(30, n_envs, end_every)
    for k in range(1, len(batches) + 1):
        buffer.add(batches[k - 1])
        expected = held(buffer, batches[:k])
        assert all(torch.equal(stored(buffer)[name], expected[name]) for name in SPECS), k
    live = buffer.stores[0].spill_count - buffer.stores[0].first_spill
    assert live == int((buffer.stores[0].spill_of >= 0).sum())  # one per spilled row
    if end_every == 1:
        assert len(buffer.stores[0].spill) > max(1, capacity // SPILL_SHARE)  # it grew


def test_adds_of_another_size_keep_their_next_obs_whole() -> None:
    buffer = ReplayBuffer(64, SPECS, CPU, successors=[("obs", "next_obs")])
    batches = stream(6, 4, 100)
    sizes = [4, 4, 3, 3, 4, 2]  # the successor is no longer n rows on: nothing is lost
    pairs = zip(batches, sizes, strict=True)
    cut = [{k: v[:size] for k, v in batch.items()} for batch, size in pairs]
    for batch in cut:
        buffer.add(batch)
    assert all(torch.equal(stored(buffer)[k], v) for k, v in held(buffer, cut).items())


def test_a_saved_ring_resumes_to_the_same_reads() -> None:
    batches = stream(24, 4, 4, seed=1)
    buffer = ReplayBuffer(30, SPECS, CPU, successors=[("obs", "next_obs")])
    for batch in batches[:10]:
        buffer.add(batch)
    restored = ReplayBuffer(30, SPECS, CPU, successors=[("obs", "next_obs")])
    restored.load_state_dict(buffer.state_dict())
    for batch in batches[10:]:
        buffer.add(batch)
        restored.add(batch)
    assert all(torch.equal(stored(restored)[k], v) for k, v in stored(buffer).items())
    assert all(torch.equal(stored(restored)[k], v) for k, v in held(buffer, batches).items())


def test_a_ring_saved_with_a_next_obs_column_loads_and_goes_on() -> None:
    # Checkpoints written before the successor store hold next_obs in the table.
    batches = stream(20, 4, 3, seed=2)
    old = ReplayBuffer(24, SPECS, CPU)
    for batch in batches[:12]:
        old.add(batch)
    state = old.state_dict()
    del state["added"]  # as those checkpoints were saved
    new = ReplayBuffer(24, SPECS, CPU, successors=[("obs", "next_obs")])
    loads_and_goes_on(old, state, new, batches[12:])
    a = old.sample(16, torch.Generator().manual_seed(5))
    b = new.sample(16, torch.Generator().manual_seed(5))
    assert all(torch.equal(a[k], b[k]) for k in SPECS)


def test_a_ring_without_the_column_does_not_load_where_one_is_needed() -> None:
    buffer = ReplayBuffer(8, SPECS, CPU, successors=[("obs", "next_obs")])
    buffer.add(stream(1, 4, 2)[0])
    with pytest.raises(ValueError, match="next_obs"):
        ReplayBuffer(8, SPECS, CPU).load_state_dict(buffer.state_dict())


TWO_STORES = [("obs", "next_obs"), ("delta", "next_delta")]


def with_delta(batches: list[dict[str, torch.Tensor]], seed: int) -> list[dict[str, torch.Tensor]]:
    """``batches`` with a second chained field, as CMD-MADDPG's δ: each env's next ``delta``
    is its ``next_delta`` except where its chain restarts, at steps of its own (so that the
    two stores spill different rows)."""
    generator = torch.Generator().manual_seed(seed)
    n_envs = len(batches[0]["obs"])
    delta = torch.rand(n_envs, 5, generator=generator)
    out = []
    for batch in batches:
        next_delta = torch.rand(n_envs, 5, generator=generator)
        out.append({**batch, "delta": delta, "next_delta": next_delta})
        restart = torch.rand(n_envs, generator=generator) < 0.25
        delta = torch.where(
            restart[:, None], torch.rand(n_envs, 5, generator=generator), next_delta
        )
    return out


def test_two_fields_kept_apart_at_once_read_back_as_added_and_resume() -> None:
    specs = {**SPECS, "delta": (5,), "next_delta": (5,)}
    batches = with_delta(stream(24, 4, 3, seed=3), seed=4)
    buffer = ReplayBuffer(30, specs, CPU, successors=TWO_STORES)
    assert not {"next_obs", "next_delta"} & set(buffer.data)
    for k in range(1, 13):
        buffer.add(batches[k - 1])
        assert all(torch.equal(stored(buffer)[n], v) for n, v in held(buffer, batches[:k]).items())
    restored = ReplayBuffer(30, specs, CPU, successors=TWO_STORES)
    restored.load_state_dict(buffer.state_dict())
    for batch in batches[12:]:
        buffer.add(batch)
        restored.add(batch)
    assert all(torch.equal(stored(restored)[n], v) for n, v in held(buffer, batches).items())
    spilled = [set((store.spill_of >= 0).nonzero().flatten().tolist()) for store in buffer.stores]
    assert spilled[0] != spilled[1]  # each store spilled where its own chain restarted


def test_a_ring_saved_with_one_store_loads_into_two_and_goes_on() -> None:
    # CMD-MADDPG's checkpoints from before next_delta had a store: a column for it, and the
    # one store of next_obs saved under "successor".
    specs = {**SPECS, "delta": (5,), "next_delta": (5,)}
    batches = with_delta(stream(20, 4, 3, seed=5), seed=6)
    old = ReplayBuffer(24, specs, CPU, successors=TWO_STORES[:1])
    for batch in batches[:12]:
        old.add(batch)
    state = old.state_dict()
    saved = state.pop("successors")
    assert isinstance(saved, list)
    assert len(saved) == 1
    state["successor"] = saved[0]
    loads_and_goes_on(old, state, ReplayBuffer(24, specs, CPU, successors=TWO_STORES), batches[12:])


def test_a_ring_without_a_kept_field_is_refused_before_anything_is_overwritten() -> None:
    specs = {**SPECS, "delta": (5,), "next_delta": (5,)}
    buffer = ReplayBuffer(24, specs, CPU, successors=TWO_STORES)
    batches = with_delta(stream(4, 4, 3, seed=7), seed=8)
    for batch in batches:
        buffer.add(batch)
    before = stored(buffer)
    other = ReplayBuffer(24, SPECS, CPU, successors=TWO_STORES[:1])  # a MADDPG replay
    other.add(stream(1, 4, 2)[0])
    with pytest.raises(ValueError, match="next_delta"):
        buffer.load_state_dict(other.state_dict())
    assert buffer.size == 16
    assert all(torch.equal(stored(buffer)[k], v) for k, v in before.items())
