"""What MADDPG and CMD-MADDPG share: batched networks, n-step windows, soft updates, noise.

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
    every agent uses (parameter sharing), stored once and broadcast over the agent axis;
    ``own_bias``: a shared layer whose bias is still each agent's own (an agent's identity,
    as a one-hot of its index in the input would be).
    ``full_precision``: an output layer, computed in float32 even inside an autocast to
    bfloat16 (``update_dtype``): the losses compare its values (Q, pre-tanh actions) at
    float32's resolution, and it is the smallest product of its network."""

    def __init__(
        self,
        n_agents: int,
        in_features: int,
        out_features: int,
        shared: bool = False,
        full_precision: bool = False,
        own_bias: bool = False,
    ) -> None:
        super().__init__()
        stacked = 1 if shared else n_agents
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation
        self.n_agents = n_agents
        self.weight = nn.Parameter(torch.empty(stacked, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n_agents if own_bias else stacked, 1, out_features))
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)
        self.full_precision = full_precision

    def forward(
        self, x: Tensor, first: bool = False, detached: bool = False, agents: int | None = None
    ) -> Tensor:
        """(A, b, in) -> (A, b, out); or (b, in), one input for all A agents (``agents``, by
        default the stack's size), as the critics' joint input is. ``first``: the first A
        layers of a larger stack (e.g. each agent's first twin critic); ``detached``: no
        gradient reaches the weights."""
        A = x.shape[0] if x.dim() == 3 else agents or self.n_agents
        weight, bias = (self.weight[:A], self.bias[:A]) if first else (self.weight, self.bias)
        if detached:
            weight, bias = weight.detach(), bias.detach()
        if self.full_precision and torch.is_autocast_enabled(x.device.type):
            with torch.autocast(x.device.type, enabled=False):  # leave it, for this layer
                return self._product(x.float(), weight, bias, A)
        return self._product(x, weight, bias, A)

    @staticmethod
    def _product(x: Tensor, weight: Tensor, bias: Tensor, A: int) -> Tensor:
        if x.dim() == 2 and weight.shape[0] == 1:
            # One input through one shared weight: a single product, each agent's bias added.
            y = torch.mm(x, weight[0])
            return (y + bias.to(y.dtype)).expand(A, -1, -1)
        x = x.expand(A, -1, -1)  # a no-op view where it is (A, b, in) already
        return torch.baddbmm(bias.expand(A, -1, -1), x, weight.expand(A, -1, -1))

    def agent(self, i: int, x: Tensor) -> Tensor:
        """Agent ``i``'s layer alone: (b, in) -> (b, out) (for acting, never autocast)."""
        w = i if self.weight.shape[0] > 1 else 0  # a shared layer is every agent's
        k = i if self.bias.shape[0] > 1 else 0
        return torch.addmm(self.bias[k], x, self.weight[w])


class BatchedMLP(nn.Module):
    """``A`` independent MLPs with ReLU hidden layers: (A, b, in) -> (A, b, out), or (b, in)
    -> (A, b, out) for one input to all; ``shared``: one MLP for every agent, and
    ``own_first_bias``: the first layer's bias each agent's own (the agent's identity).
    ``own_in``: a second input to the first layer, each agent's own (A, b, own_in), through
    one weight for all agents (``own_weight``, no bias), added to the first layer's output.
    The last layer is ``full_precision``."""

    def __init__(
        self,
        n_agents: int,
        sizes: list[int],
        shared: bool = False,
        own_first_bias: bool = False,
        own_in: int = 0,
    ) -> None:
        super().__init__()
        pairs = list(pairwise(sizes))
        self.layers = nn.ModuleList(
            BatchedLinear(
                n_agents,
                a,
                b,
                shared,
                full_precision=k == len(pairs) - 1,
                own_bias=own_first_bias and k == 0,
            )
            for k, (a, b) in enumerate(pairs)
        )
        self.own_weight: nn.Parameter | None = None
        if own_in > 0:
            bound = 1.0 / math.sqrt(own_in)
            self.own_weight = nn.Parameter(torch.empty(1, own_in, sizes[1]))
            nn.init.uniform_(self.own_weight, -bound, bound)

    def linears(self) -> list[BatchedLinear]:
        """The layers, first to last."""
        return [layer for layer in self.layers if isinstance(layer, BatchedLinear)]

    def forward(self, x: Tensor, own: Tensor | None = None) -> Tensor:
        first, *rest = self.layers
        x = first(x)
        if own is not None:
            x = x + self.own_product(own)
        for layer in rest:
            x = layer(torch.relu(x))
        return x

    def own_product(self, own: Tensor) -> Tensor:
        """(A, b, own_in) -> (A, b, hidden): the own input's part of the first layer."""
        assert self.own_weight is not None, "this MLP has no own input (own_in=0)"
        return torch.matmul(own, self.own_weight)


def clip_grad_per_agent(module: nn.Module, max_norm: float) -> None:
    """Clip each agent's gradient norm (over all its parameters) to ``max_norm``; a network
    whose parameters are not all stacked per agent (shared, with or without each agent's own
    biases) is clipped as one agent's."""
    grads = [p.grad for p in module.parameters() if p.grad is not None]
    if not grads:
        return
    if len({g.shape[0] for g in grads}) > 1:
        grads_flat = [g.reshape(1, -1) for g in grads]
    else:
        grads_flat = [g.reshape(g.shape[0], -1) for g in grads]
    squared = torch.stack([g.square().sum(1) for g in grads_flat]).sum(0)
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


def shield_fade_share(progress: float, fraction: float) -> float:
    """What ``shield_fade`` leaves of the environment's ``shield_share`` at the training's
    progress [0, 1]: the zone ramp run backwards, 1 until the last ``fraction``, then falling
    linearly to 0; always 1 when ``fraction`` is 0."""
    return ramp(1.0 - progress, fraction)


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
