"""The replay ring: preallocated transitions in one table, uniform, flagged or prioritized
sampling, and each observation stored once (``SuccessorStore``)."""

import math
from collections.abc import Sequence

import torch
from torch import Tensor

#: Added to every |TD error| before it becomes a priority, so that none is never drawn.
PRIORITY_EPS = 1e-3

SPILL_SHARE = 16
"""A ``SuccessorStore`` starts with room for the next values of 1 in ``SPILL_SHARE``
transitions (those that ended an episode, mostly): episodes of 16 steps or more on average
never make it grow. ``ReplayBuffer.allocated_bytes`` counts that room."""


def stale_prefix(ids: Tensor, first: int, live: int, overwritten: int, oldest_kept: int) -> int:
    """How many of a ring's ``live`` entries, insertion numbers oldest first from slot
    ``first`` (mod its size), name transitions older than ``oldest_kept``, which an add of
    ``overwritten`` rows has just overwritten. They are a prefix, and at most one per
    overwritten row, so dropping them is a count, not a search."""
    window = min(live, overwritten)
    if window <= 0 or oldest_kept <= 0:
        return 0
    slots = (first + torch.arange(window, device=ids.device)) % len(ids)
    return int((ids[slots] < oldest_kept).sum())


class SuccessorStore:
    """A field's next value kept without a column of its own, where it is the value the env's
    next transition starts from: ``next_obs`` of env e's transition at step t is ``obs`` of
    its transition at t + 1, except where the episode ended at t (``next_obs`` is then the
    last observation, and the next transition starts from the reset one). Storing both holds
    every observation twice: most of a MADDPG replay's memory.

    Each ``add`` of n transitions (one per env, in env order) settles the previous add's:
    where its next value equals, bit for bit, this add's first value for the same env, it
    is read later from the row ``stride`` = n rows on; elsewhere (and wherever two adds
    differ in size) it is *spilled* to a ring of its own. The newest add's next values wait
    in ``pending``. The spills are made, and die, in the order of their transitions, so
    their ring's live entries are a range of spill numbers: spill j sits in slot j % its
    size, and ``spill_of[row]`` is the row's spill number, or -1. The ring doubles when it
    would overwrite a live spill. A read gives the value that was added, whatever the case.
    """

    def __init__(
        self, source: str, name: str, capacity: int, shape: tuple[int, ...], device: torch.device
    ) -> None:
        self.source = source
        """The field whose value the next transition starts from (``obs``)."""
        self.name = name
        """The field this store keeps (``next_obs``)."""
        self.capacity = capacity
        self.width = math.prod(shape)
        self.stride: int | None = None
        """The size of the adds whose rows read the next value from the row ``stride`` on."""
        rows = self.first_room(capacity)
        self.spill = torch.zeros((rows, self.width), device=device)
        self.spill_ids = torch.zeros(rows, dtype=torch.int64, device=device)
        """The insertion number of each slot's transition (transition k sits in row k %
        capacity)."""
        self.first_spill = 0
        self.spill_count = 0
        self.spill_of = torch.full((capacity,), -1, dtype=torch.int64, device=device)
        self.pending: Tensor | None = None
        """(n, width) the newest add's next values, whose successors are not stored yet."""
        self.pending_start = 0
        """The insertion number of the newest add's first transition."""

    @staticmethod
    def first_room(capacity: int) -> int:
        """How many spills the ring has room for at first."""
        return max(1, capacity // SPILL_SHARE)

    @classmethod
    def allocated_bytes(cls, capacity: int, shape: tuple[int, ...]) -> int:
        """What a new store allocates: the spill numbers and the spills' first room."""
        return 8 * capacity + cls.first_room(capacity) * (4 * math.prod(shape) + 8)

    def add(self, added: int, index: Tensor, first: Tensor, following: Tensor) -> None:
        """Before ``index`` (n,) rows are written with transitions ``added`` .. ``added`` +
        n - 1, whose own values are ``first`` (n, width) and next values ``following``."""
        n = index.shape[0]
        if self.pending is not None:
            previous = self.pending
            if previous.shape[0] == n and self.stride in (None, n):
                self.stride = n
                differs = (previous.view(torch.int32) != first.view(torch.int32)).any(1)
                spilled = differs.nonzero().squeeze(1)
                self.spill_values(self.pending_start + spilled, previous[spilled])
            else:  # no successor n rows on: keep them all
                every = torch.arange(len(previous), device=previous.device)
                self.spill_values(self.pending_start + every, previous)
        self.spill_of[index] = -1  # those rows' transitions are overwritten now
        live = self.spill_count - self.first_spill
        oldest_kept = added + n - self.capacity
        self.first_spill += stale_prefix(self.spill_ids, self.first_spill, live, n, oldest_kept)
        self.pending = following.clone()
        self.pending_start = added

    def spill_values(self, ids: Tensor, values: Tensor) -> None:
        """Keep ``values`` (k, width) apart for transitions ``ids``, oldest first, newer than
        those kept so far (also how a replay saved with a column for them loads)."""
        k = len(ids)
        if k == 0:
            return
        live = self.spill_count - self.first_spill
        if live + k > len(self.spill):
            self._grow(live + k)
        numbers = self.spill_count + torch.arange(k, device=ids.device)
        slots = numbers % len(self.spill)
        self.spill[slots] = values
        self.spill_ids[slots] = ids
        self.spill_of[ids % self.capacity] = numbers
        self.spill_count += k

    def _grow(self, needed: int) -> None:
        size = len(self.spill)
        while size < needed:
            size *= 2
        numbers = torch.arange(self.first_spill, self.spill_count, device=self.spill.device)
        old, new = numbers % len(self.spill), numbers % size
        spill = torch.zeros((size, self.width), device=self.spill.device)
        spill[new] = self.spill[old]
        ids = torch.zeros(size, dtype=torch.int64, device=self.spill.device)
        ids[new] = self.spill_ids[old]
        self.spill, self.spill_ids = spill, ids

    def read(self, table: Tensor, columns: slice, index: Tensor) -> Tensor:
        """(b, width) the next values of the transitions in rows ``index``: from the row
        ``stride`` on, from the spills, or from ``pending``."""
        values = table[(index + (self.stride or 0)) % self.capacity, columns]
        numbers = self.spill_of[index]
        spilled = numbers >= 0
        if bool(spilled.any()):
            values[spilled] = self.spill[numbers[spilled] % len(self.spill)]
        if self.pending is not None:
            position = (index - self.pending_start) % self.capacity
            newest = position < len(self.pending)
            if bool(newest.any()):
                values[newest] = self.pending[position[newest]]
        return values

    @property
    def nbytes(self) -> int:
        """The memory its tensors hold."""
        held = (self.spill, self.spill_ids, self.spill_of, self.pending)
        return sum(t.nbytes for t in held if t is not None)

    def state_dict(self) -> dict[str, object]:
        return {
            "stride": self.stride,
            "spill": self.spill,
            "ids": self.spill_ids,
            "first": self.first_spill,
            "count": self.spill_count,
            "spill_of": self.spill_of,
            "pending": self.pending,
            "pending_start": self.pending_start,
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        stride, pending = state["stride"], state["pending"]
        spill, ids, spill_of = state["spill"], state["ids"], state["spill_of"]
        assert isinstance(spill, Tensor)
        assert isinstance(ids, Tensor)
        assert isinstance(spill_of, Tensor)
        assert isinstance(stride, int | None)
        assert isinstance(pending, Tensor | None)
        self.stride = stride
        self.spill, self.spill_ids = spill.clone(), ids.clone()
        self.first_spill = int(state["first"])  # type: ignore[call-overload]
        self.spill_count = int(state["count"])  # type: ignore[call-overload]
        self.spill_of.copy_(spill_of)
        self.pending = None if pending is None else pending.clone()
        self.pending_start = int(state["pending_start"])  # type: ignore[call-overload]


class ReplayBuffer:
    """A ring of preallocated transitions; ``add`` writes a batch of them, ``sample`` reads.

    ``specs`` maps each field to the shape of one transition's value (e.g. obs: (N, D)). The
    ring is one float32 table, a row per transition with every field's values side by side,
    and ``data[name]`` is the view of its field's columns, shaped (capacity, *shape): a batch
    is drawn with one gather of whole rows, not one per field (from a full 3a2o replay of a
    million CMD-MADDPG transitions, 1.35 ms a batch against 3.35 ms, docs/benchmarks.md).
    Each pair of ``successors``, (field, next field) such as ("obs", "next_obs"), gives the
    next field no columns: a ``SuccessorStore`` keeps it, and the batches hold it as if it had
    them. That is exact whatever is added; it saves the memory where each ``add`` is one step
    of one-step transitions, one per env in env order, as the training loop's are.
    With ``flagged_share`` > 0 the ring also keeps the positions of the transitions ``add``
    was told are flagged (rare events, such as a UAV meeting a threat zone), and ``sample``
    draws that share of each batch from them, the rest uniformly from all. With
    ``priority_exponent`` α > 0 it is a prioritized replay (Schaul et al. 2016):
    ``sample_prioritized`` draws transition i with probability p_i / Σ p, p_i = (|TD error|
    + ``PRIORITY_EPS``)^α as last reported by ``update_priorities`` (a new transition enters
    at the largest p seen), and returns the importance weights that undo the skew.
    """

    def __init__(
        self,
        capacity: int,
        specs: dict[str, tuple[int, ...]],
        device: torch.device,
        flagged_share: float = 0.0,
        priority_exponent: float = 0.0,
        successors: Sequence[tuple[str, str]] = (),
    ) -> None:
        self.capacity = capacity
        self.device = device
        self.specs = dict(specs)
        self.columns: dict[str, tuple[slice, tuple[int, ...]]] = {}
        """Each field's columns of the table and the shape of one transition's value."""
        kept_apart = {following for _, following in successors}
        width = 0
        for name, shape in specs.items():
            if name in kept_apart:
                continue
            size = math.prod(shape)
            self.columns[name] = (slice(width, width + size), shape)
            width += size
        self.table = torch.zeros((capacity, width), device=device)
        self.data = {name: self._field(self.table, name) for name in self.columns}
        self.stores: list[SuccessorStore] = []
        """A ``SuccessorStore`` per pair of ``successors``."""
        for source, following in successors:
            if specs[source] != specs[following]:
                raise ValueError(f"successors: {source} and {following} differ in shape")
            self.stores.append(
                SuccessorStore(source, following, capacity, specs[following], device)
            )
        self.cursor = 0
        self.size = 0
        self.flagged_share = flagged_share
        # The flagged transitions as insertion numbers (transition k sits in row k % capacity),
        # oldest first, in a ring of their own: entries first_flag .. flag_count - 1 are live.
        # An entry goes stale when the main ring overwrites its row (``stale_prefix``).
        self.added = 0
        self.flag_ids = (
            torch.zeros(capacity, dtype=torch.int64, device=device) if flagged_share > 0 else None
        )
        self.first_flag = 0
        self.flag_count = 0
        self.priority_exponent = priority_exponent
        self.priorities = torch.zeros(capacity, device=device) if priority_exponent > 0 else None
        """Each row's p_i = (|TD error| + eps)^α (prioritized replay only)."""
        self.max_priority = 1.0

    @staticmethod
    def allocated_bytes(
        capacity: int,
        specs: dict[str, tuple[int, ...]],
        flagged: bool = False,
        prioritized: bool = False,
        successors: Sequence[tuple[str, str]] = (),
    ) -> int:
        """What ``nbytes`` is right after construction with these arguments (``flagged``:
        a ``flagged_share`` > 0, ``prioritized``: a ``priority_exponent`` > 0), counted
        without allocating: the table, the flags' int64 and the priorities' float32 rings,
        and the successor stores' first room."""
        kept_apart = {following for _, following in successors}
        width = sum(math.prod(shape) for name, shape in specs.items() if name not in kept_apart)
        per_row = 4 * width + (8 if flagged else 0) + (4 if prioritized else 0)
        stores = sum(
            SuccessorStore.allocated_bytes(capacity, specs[following])
            for _, following in successors
        )
        return capacity * per_row + stores

    @property
    def nbytes(self) -> int:
        """The memory the ring holds: the table, the flags' and priorities' rings, and the
        successor stores."""
        held = (self.table, self.flag_ids, self.priorities)
        stores = sum(store.nbytes for store in self.stores)
        return sum(t.nbytes for t in held if t is not None) + stores

    @property
    def flagged(self) -> int:
        """How many of the stored transitions are flagged."""
        return self.flag_count - self.first_flag

    def add(self, batch: dict[str, Tensor], flags: Tensor | None = None) -> None:
        """Append ``batch[name]`` (n, *shape) for every field, overwriting the oldest;
        ``flags`` (n,) bool marks the flagged ones (kept only with ``flagged_share`` > 0)."""
        n = next(iter(batch.values())).shape[0]
        index = (self.cursor + torch.arange(n, device=self.device)) % self.capacity
        rows = [batch[name].reshape(n, -1).to(self.table.dtype) for name in self.columns]
        for store in self.stores:
            source, following = (
                batch[name].reshape(n, -1).to(self.table.dtype)
                for name in (store.source, store.name)
            )
            store.add(self.added, index, source, following)
        self.table[index] = torch.cat(rows, 1)
        if self.priorities is not None:
            self.priorities[index] = self.max_priority
        self.cursor = (self.cursor + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        if self.flag_ids is not None:
            self._add_flags(n, flags)
        self.added += n

    def _add_flags(self, n: int, flags: Tensor | None) -> None:
        assert self.flag_ids is not None
        if flags is not None:
            ids = self.added + flags.nonzero().squeeze(1)
            slots = (self.flag_count + torch.arange(len(ids), device=self.device)) % self.capacity
            self.flag_ids[slots] = ids
            self.flag_count += len(ids)
        # Rows older than the newest ``capacity`` transitions were just overwritten.
        oldest_kept = self.added + n - self.capacity
        self.first_flag += stale_prefix(
            self.flag_ids, self.first_flag, self.flagged, n, oldest_kept
        )

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, Tensor]:
        """``batch_size`` transitions drawn with replacement: uniformly, or, while there are
        flagged ones, the first ``flagged_share`` of the batch from them."""
        index = torch.randint(0, self.size, (batch_size,), generator=generator, device=self.device)
        n_flagged = round(self.flagged_share * batch_size) if self.flagged > 0 else 0
        if n_flagged > 0:
            assert self.flag_ids is not None
            pick = torch.randint(
                0, self.flagged, (n_flagged,), generator=generator, device=self.device
            )
            slots = (self.first_flag + pick) % self.capacity
            index[:n_flagged] = self.flag_ids[slots] % self.capacity
        return self.rows(index)

    def rows(self, index: Tensor) -> dict[str, Tensor]:
        """The transitions in rows ``index`` (b,), each field (b, *shape), contiguous, in the
        order of ``specs``."""
        rows = self.table[index]
        fields = {name: self._field(rows, name).contiguous() for name in self.columns}
        for store in self.stores:
            values = store.read(self.table, self.columns[store.source][0], index)
            fields[store.name] = values.view(len(index), *self.specs[store.name])
        return {name: fields[name] for name in self.specs}

    def _field(self, rows: Tensor, name: str) -> Tensor:
        """Field ``name``'s view of ``rows`` (n, width): (n, *shape)."""
        columns, shape = self.columns[name]
        return rows[:, columns].view(rows.shape[0], *shape)

    def sample_prioritized(
        self, batch_size: int, generator: torch.Generator, beta: float
    ) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        """``batch_size`` transitions drawn with replacement in proportion to their
        priorities, their rows, and their importance weights (size P(i))^-β over the largest
        any stored row could have, so that each is at most 1."""
        assert self.priorities is not None
        p = self.priorities[: self.size].to(torch.float64)
        cdf = p.cumsum(0)
        total = cdf[-1]
        u = torch.rand(batch_size, generator=generator, device=self.device, dtype=torch.float64)
        index = torch.searchsorted(cdf, u * total).clamp_(max=self.size - 1)
        weight = (p[index] / p.min()).pow(-beta).to(torch.float32)
        return self.rows(index), index, weight

    def update_priorities(self, index: Tensor, td_error: Tensor) -> None:
        """Set rows ``index`` to the priority of their latest |TD errors| (same shape)."""
        assert self.priorities is not None
        p = (td_error.abs() + PRIORITY_EPS).pow(self.priority_exponent)
        self.priorities[index] = p.to(self.priorities.dtype)
        self.max_priority = max(self.max_priority, float(p.max()))

    def state_dict(self) -> dict[str, object]:
        """The stored transitions, for checkpoints that resume exactly: the ring's own
        tensors, whole, not copies. A copy of the used rows would double the replay's memory
        while a checkpoint is written, and on the larger scenarios the replay alone is
        gigabytes (10a5o: 4.4 GB for MADDPG and 7.4 GB for CMD-MADDPG at the default
        capacity; a run was killed for memory that way when they were 8.1 and 11.5 GB). The
        rows past ``size`` are saved too, as zeros. ``data`` holds each field's view of
        ``table`` (for readers by field name, and loaders from before the table); the file
        stores the table once."""
        state: dict[str, object] = {
            "cursor": self.cursor,
            "size": self.size,
            "added": self.added,
            "table": self.table,
            "fields": list(self.columns),
            "data": dict(self.data),
        }
        if self.stores:
            state["successors"] = [
                {"fields": [store.source, store.name], **store.state_dict()}
                for store in self.stores
            ]
        if self.flag_ids is not None:
            state["flags"] = {
                "added": self.added,
                "first": self.first_flag,
                "count": self.flag_count,
                "ids": self.flag_ids,
            }
        if self.priorities is not None:
            state["priorities"] = {"values": self.priorities, "max": self.max_priority}
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore what ``state_dict`` saved, or what it saved before a next field had a
        ``SuccessorStore`` (a column of its own) or before the ring was one table (a tensor
        per field)."""
        saved = self._saved_stores(state)
        data = state["data"]
        assert isinstance(data, dict)
        # Refused before anything is overwritten.
        for name in saved:
            if name in self.columns:
                raise ValueError(
                    f"the checkpoint's replay keeps {name} without a column of its own; this "
                    "replay needs one (n_step > 1?)"
                )
        for store in self.stores:
            if store.name not in saved and store.name not in data:
                raise ValueError(f"the checkpoint's replay has no {store.name}")
        flags, priorities = state.get("flags"), state.get("priorities")
        if self.flag_ids is not None and not isinstance(flags, dict):
            raise ValueError(
                "zone_replay_share: the checkpoint's replay was saved without the flagged "
                "transitions' positions (trained with zone_replay_share=0)"
            )
        if self.priorities is not None and not isinstance(priorities, dict):
            raise ValueError(
                "priority_replay: the checkpoint's replay was saved without priorities "
                "(trained with priority_replay=0)"
            )
        self.cursor = int(state["cursor"])  # type: ignore[call-overload]
        self.size = int(state["size"])  # type: ignore[call-overload]
        self.added = self._saved_added(state)
        table = state.get("table")
        same_layout = state.get("fields") == list(self.columns)
        if isinstance(table, Tensor) and same_layout and table.shape[1:] == self.table.shape[1:]:
            self.table[: self.size] = table[: self.size]
        else:  # saved by another layout: field by field
            for name in self.columns:
                self.data[name][: self.size] = data[name][: self.size]
        self._load_stores(saved, data)
        if self.flag_ids is not None:
            assert isinstance(flags, dict)
            self.added, self.first_flag = int(flags["added"]), int(flags["first"])
            self.flag_count = int(flags["count"])
            self.flag_ids.copy_(flags["ids"])
        if self.priorities is not None:
            assert isinstance(priorities, dict)
            self.priorities[: self.size] = priorities["values"][: self.size]
            self.max_priority = float(priorities["max"])

    def _saved_added(self, state: dict[str, object]) -> int:
        """How many transitions the saved ring was given. Saved since the successor store;
        before, kept only with the flags. Otherwise any count that puts the oldest row where
        it is serves (transition k sits in row k % capacity)."""
        added, flags = state.get("added"), state.get("flags")
        if isinstance(added, int):
            return added
        if isinstance(flags, dict):
            return int(flags["added"])
        return self.size if self.size < self.capacity else self.capacity + self.cursor

    @staticmethod
    def _saved_stores(state: dict[str, object]) -> dict[str, dict[str, object]]:
        """The saved successor stores by the field each keeps: a list of them, or the one
        ``successor`` that replays saved before there could be more."""
        saved = state.get("successors", [])
        if isinstance(state.get("successor"), dict):
            saved = [state["successor"]]
        assert isinstance(saved, list)
        return {store["fields"][1]: store for store in saved}

    def _load_stores(self, saved: dict[str, dict[str, object]], data: dict[str, Tensor]) -> None:
        for store in self.stores:
            if store.name in saved:
                store.load_state_dict(saved[store.name])
            else:  # saved with a column: spill every stored transition's
                ids = torch.arange(self.added - self.size, self.added, device=self.device)
                values = data[store.name][ids % self.capacity].reshape(self.size, -1)
                store.spill_values(ids, values.to(self.table.dtype))
