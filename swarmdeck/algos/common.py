"""What MADDPG and CMD-MADDPG share: batched networks, replay, soft updates, noise.

Every network here holds one set of weights per agent, stacked on a leading agent axis, so a
forward pass for all agents is one batched matmul (``torch.baddbmm``), not a Python loop over
small modules. Shapes: A = agents, b = batch.
"""

import math
from itertools import pairwise

import torch
from torch import Tensor, nn


class BatchedLinear(nn.Module):
    """``A`` independent linear layers: (A, b, in) -> (A, b, out). ``shared``: one layer that
    every agent uses (parameter sharing), stored once and broadcast over the agent axis."""

    def __init__(
        self, n_agents: int, in_features: int, out_features: int, shared: bool = False
    ) -> None:
        super().__init__()
        stacked = 1 if shared else n_agents
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation
        self.weight = nn.Parameter(torch.empty(stacked, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(stacked, 1, out_features))
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        A = x.shape[0]  # expanding to the stack's own size is a no-op view
        return torch.baddbmm(self.bias.expand(A, -1, -1), x, self.weight.expand(A, -1, -1))

    def agent(self, i: int, x: Tensor) -> Tensor:
        """Agent ``i``'s layer alone: (b, in) -> (b, out)."""
        k = i if self.weight.shape[0] > 1 else 0  # a shared layer is every agent's
        return torch.addmm(self.bias[k], x, self.weight[k])


class BatchedMLP(nn.Module):
    """``A`` independent MLPs with ReLU hidden layers: (A, b, in) -> (A, b, out); ``shared``:
    one MLP for every agent."""

    def __init__(self, n_agents: int, sizes: list[int], shared: bool = False) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            BatchedLinear(n_agents, a, b, shared) for a, b in pairwise(sizes)
        )

    def linears(self) -> list[BatchedLinear]:
        """The layers, first to last."""
        return [layer for layer in self.layers if isinstance(layer, BatchedLinear)]

    def forward(self, x: Tensor) -> Tensor:
        *hidden, last = self.layers
        for layer in hidden:
            x = torch.relu(layer(x))
        out: Tensor = last(x)
        return out


def clip_grad_per_agent(module: nn.Module, max_norm: float) -> None:
    """Clip each agent's gradient norm (over all its parameters) to ``max_norm``; a shared
    network's is clipped as one agent's."""
    grads = [p.grad for p in module.parameters() if p.grad is not None]
    if not grads:
        return
    squared = torch.stack([g.reshape(g.shape[0], -1).square().sum(1) for g in grads]).sum(0)
    scale = (max_norm / (squared.sqrt() + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.reshape(-1, *([1] * (g.dim() - 1))))


def adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam over ``module``'s parameters, stepping them all at once (``foreach``): the same
    numbers as the loop over them that the CPU gets by default, in less time."""
    return torch.optim.Adam(module.parameters(), lr, foreach=True)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau source, for every parameter at once."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def ramp(progress: float, fraction: float) -> float:
    """A weight rising linearly from 0 to 1 over the first ``fraction`` of the training's
    progress [0, 1], then held at 1; always 1 when ``fraction`` is 0."""
    if fraction <= 0:
        return 1.0
    return min(progress / fraction, 1.0)


def exploration_std(start: float, end: float, decay_fraction: float, progress: float) -> float:
    """Linear schedule of the Gaussian exploration noise over the training's progress [0, 1]."""
    return start + (end - start) * ramp(progress, decay_fraction)


class NStepWindow:
    """Turns the stream of one-step transitions of B parallel envs into n-step ones.

    ``push`` takes one step's transitions (fields (B, ...)); once it holds ``n`` steps it
    returns the oldest step's n-step transition: its own fields, with the ``SUMMED`` fields
    replaced by their discounted sums over the window, cut at the step where the env's
    episode ended (``done``), the ``next_*`` fields and ``terminated`` taken from that last
    counted step, and ``discount`` = gamma ** (steps counted), the bootstrap's factor. The
    flags (rare events, ``ReplayBuffer``) of the counted steps are or-ed.
    """

    SUMMED = ("reward", "zone_reward")

    def __init__(self, n: int, gamma: float) -> None:
        self.n = n
        self.gamma = gamma
        self.steps: list[dict[str, Tensor]] = []
        """The held steps, oldest first: each step's fields plus ``done`` (and ``flags``)."""

    def push(
        self, batch: dict[str, Tensor], done: Tensor, flags: Tensor | None = None
    ) -> tuple[dict[str, Tensor], Tensor | None] | None:
        """Add one step; the oldest step's n-step transition (and flags) once ``n`` are held."""
        step = {**batch, "done": done}
        if flags is not None:
            step["flags"] = flags
        self.steps.append(step)
        if len(self.steps) < self.n:
            return None
        out = self._oldest()
        self.steps.pop(0)
        return out

    def _oldest(self) -> tuple[dict[str, Tensor], Tensor | None]:
        first = self.steps[0]
        dones = torch.stack([step["done"] for step in self.steps])  # (n, B)
        # Steps counted: up to and including the first that ended the episode.
        ended_before = torch.cumsum(dones.long(), 0) - dones.long()  # episodes ended earlier
        counted = ended_before == 0  # (n, B)
        last = counted.long().sum(0) - 1  # (B,) index of the last counted step
        envs = torch.arange(dones.shape[1], device=dones.device)
        powers = self.gamma ** torch.arange(self.n, dtype=torch.float32, device=dones.device)
        weight = counted.to(torch.float32) * powers[:, None]  # (n, B)
        out: dict[str, Tensor] = {}
        for name, value in first.items():
            if name in ("done", "flags"):
                continue
            if name in self.SUMMED:
                stacked = torch.stack([step[name] for step in self.steps])
                w = weight.reshape(*weight.shape, *([1] * (stacked.dim() - 2)))
                out[name] = (w * stacked).sum(0)
            elif name.startswith("next_") or name == "terminated":
                out[name] = torch.stack([step[name] for step in self.steps])[last, envs]
            else:
                out[name] = value
        out["discount"] = self.gamma ** (last + 1).to(torch.float32)
        flags = None
        if "flags" in first:
            flags = (torch.stack([step["flags"] for step in self.steps]) & counted).any(0)
        return out, flags

    def state_dict(self) -> dict[str, dict[str, Tensor]]:
        """The held steps, for checkpoints that resume exactly."""
        return {str(i): dict(step) for i, step in enumerate(self.steps)}

    def load_state_dict(self, state: dict[str, dict[str, Tensor]]) -> None:
        """Restore what ``state_dict`` saved."""
        self.steps = [dict(state[str(i)]) for i in range(len(state))]


#: Added to every |TD error| before it becomes a priority, so that none is never drawn.
PRIORITY_EPS = 1e-3


class ReplayBuffer:
    """A ring of preallocated transitions; ``add`` writes a batch of them, ``sample`` reads.

    ``specs`` maps each field to the shape of one transition's value (e.g. obs: (N, D)). The
    ring is one float32 table, a row per transition with every field's values side by side,
    and ``data[name]`` is the view of its field's columns, shaped (capacity, *shape): a batch
    is drawn with one gather of whole rows, not one per field (from a full 3a2o replay of a
    million CMD-MADDPG transitions, 1.35 ms a batch against 3.35 ms, docs/benchmarks.md).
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
    ) -> None:
        self.capacity = capacity
        self.device = device
        self.columns: dict[str, tuple[slice, tuple[int, ...]]] = {}
        """Each field's columns of the table and the shape of one transition's value."""
        width = 0
        for name, shape in specs.items():
            size = math.prod(shape)
            self.columns[name] = (slice(width, width + size), shape)
            width += size
        self.table = torch.zeros((capacity, width), device=device)
        self.data = {name: self._field(self.table, name) for name in specs}
        self.cursor = 0
        self.size = 0
        self.flagged_share = flagged_share
        # The flagged transitions as insertion numbers (transition k sits in row k % capacity),
        # oldest first, in a ring of their own: entries first_flag .. flag_count - 1 are live.
        # An entry goes stale when the main ring overwrites its row, oldest first, so the
        # stale ones are always a prefix and dropping them is a count, not a search.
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
        window = min(self.flagged, n)
        if window > 0 and oldest_kept > 0:
            slots = (self.first_flag + torch.arange(window, device=self.device)) % self.capacity
            self.first_flag += int((self.flag_ids[slots] < oldest_kept).sum())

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
        """The transitions in rows ``index`` (b,), each field (b, *shape), contiguous."""
        rows = self.table[index]
        return {name: self._field(rows, name).contiguous() for name in self.columns}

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
        gigabytes (10a5o: 8.1 GB for MADDPG at the default capacity; a run was killed for
        memory that way). The rows past ``size`` are saved too, as zeros. ``data`` holds each
        field's view of ``table`` (for readers by field name, and loaders from before the
        table); the file stores the table once."""
        state: dict[str, object] = {
            "cursor": self.cursor,
            "size": self.size,
            "table": self.table,
            "fields": list(self.columns),
            "data": dict(self.data),
        }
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
        """Restore what ``state_dict`` saved."""
        self.cursor = int(state["cursor"])  # type: ignore[call-overload]
        self.size = int(state["size"])  # type: ignore[call-overload]
        table = state.get("table")
        same_layout = state.get("fields") == list(self.columns)
        if isinstance(table, Tensor) and same_layout and table.shape[1:] == self.table.shape[1:]:
            self.table[: self.size] = table[: self.size]
        else:  # saved before the ring was one table (or by another layout): field by field
            data = state["data"]
            assert isinstance(data, dict)
            for name, values in data.items():
                self.data[name][: self.size] = values[: self.size]
        flags = state.get("flags")
        if self.flag_ids is not None:
            if not isinstance(flags, dict):
                raise ValueError(
                    "zone_replay_share: the checkpoint's replay was saved without the flagged "
                    "transitions' positions (trained with zone_replay_share=0)"
                )
            self.added, self.first_flag = int(flags["added"]), int(flags["first"])
            self.flag_count = int(flags["count"])
            self.flag_ids.copy_(flags["ids"])
        if self.priorities is not None:
            priorities = state.get("priorities")
            if not isinstance(priorities, dict):
                raise ValueError(
                    "priority_replay: the checkpoint's replay was saved without priorities "
                    "(trained with priority_replay=0)"
                )
            self.priorities[: self.size] = priorities["values"][: self.size]
            self.max_priority = float(priorities["max"])
