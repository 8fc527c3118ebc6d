"""Batched task assignment for the classical planner: an exact Hungarian algorithm run for
every environment at once, a greedy alternative, and the matching helpers around them.

Cost matrices are (B, N, M): UAVs by targets; a matching is (B, N) column indices.
"""

import math

import torch
from torch import Tensor

#: Cost of leaving a UAV without a living target of its own in the matching: above any sum of
#: distances that the config bounds allow (64 UAVs, arena half size 100, noise 10).
UNMATCHED_COST = 1e6


def hungarian(cost: Tensor) -> Tensor:
    """Exact minimum-cost assignment of every row to a distinct column, batched: ``cost``
    (B, n, m) with n <= m; returns (B, n) long, the column of each row (see
    ``hungarian_duals``)."""
    return hungarian_duals(cost)[0]


def hungarian_duals(cost: Tensor) -> tuple[Tensor, Tensor]:
    """Exact minimum-cost assignment of every row to a distinct column, batched, and the
    optimal column potentials.

    ``cost`` (B, n, m) with n <= m; returns the column of each row (B, n) long and the
    column potentials v (B, m) float64, all <= 0, for which ``matching_lower_bound(cost, v)``
    equals the optimal cost (LP duality), and stays a valid lower bound for any later cost. The
    shortest-augmenting-path Hungarian algorithm with potentials (Kuhn-Munkres in its
    O(n^2 m) form, as in Jonker-Volgenant), run in lockstep over the batch: every row first
    takes its cheapest column if no earlier row did (row reduction: the potentials stay
    feasible and every match tight), then each phase augments one still unmatched row in
    every environment that has one, the finished environments idling under a mask.
    """
    B, n, m = cost.shape
    if n > m:
        raise ValueError(f"cost: expected no more rows than columns, got shape {tuple(cost.shape)}")
    dev, f64 = cost.device, torch.float64
    a = torch.zeros(B, n + 1, m + 1, dtype=f64, device=dev)  # row 0 and column 0: virtual
    a[:, 1:, 1:] = cost.to(f64)
    cheapest = a[:, 1:, 1:].argmin(2)  # (B, n)
    u = torch.zeros(B, n + 1, dtype=f64, device=dev)  # row potentials
    u[:, 1:] = a[:, 1:, 1:].gather(2, cheapest[..., None])[..., 0]
    v = torch.zeros(B, m + 1, dtype=f64, device=dev)  # column potentials, always <= 0
    p = torch.zeros(B, m + 1, dtype=torch.long, device=dev)  # row holding each column (0: none)
    way = torch.zeros(B, m + 1, dtype=torch.long, device=dev)
    matched = torch.zeros(B, n + 1, dtype=torch.bool, device=dev)
    for i in range(1, n + 1):
        j = cheapest[:, i - 1 : i] + 1
        held = p.gather(1, j)
        p = p.scatter(1, j, torch.where(held == 0, i, held))
        matched[:, i] = held[:, 0] == 0
    inf = torch.tensor(math.inf, dtype=f64, device=dev)
    while True:
        pending = ~matched[:, 1:]
        active = pending.any(1, keepdim=True)  # (B, 1)
        if not bool(active.any()):
            break
        row = pending.to(torch.int8).argmax(1, keepdim=True) + 1  # each env's first unmatched
        p[:, :1] = row
        j0 = torch.zeros(B, 1, dtype=torch.long, device=dev)
        minv = torch.full((B, m + 1), math.inf, dtype=f64, device=dev)
        used = torch.zeros(B, m + 1, dtype=torch.bool, device=dev)
        searching = active.clone()
        while bool(searching.any()):  # Dijkstra on reduced costs to the nearest free column
            used = used.scatter(1, j0, used.gather(1, j0) | searching)
            i0 = p.gather(1, j0)  # (B, 1) the row holding column j0
            row_cost = a.gather(1, i0[..., None].expand(B, 1, m + 1))[:, 0]
            cur = row_cost - u.gather(1, i0) - v
            better = (cur < minv) & ~used & searching
            minv = torch.where(better, cur, minv)
            way = torch.where(better, j0, way)
            free_cost = torch.where(used, inf, minv)  # column 0 is always used by now
            j1 = free_cost.argmin(1, keepdim=True)
            delta = torch.where(searching, free_cost.gather(1, j1), 0.0)
            step = torch.where(used, delta, 0.0)
            u = u.scatter_add(1, p, step)
            v = v - step
            minv = minv - (delta - step)
            j0 = torch.where(searching, j1, j0)
            searching = searching & (p.gather(1, j0) != 0)
        moving = active & (j0 != 0)  # augment along the alternating path back to column 0
        while bool(moving.any()):
            j1 = way.gather(1, j0)
            p = p.scatter(1, j0, torch.where(moving, p.gather(1, j1), p.gather(1, j0)))
            j0 = torch.where(moving, j1, j0)
            moving = moving & (j0 != 0)
        matched = matched.scatter(1, row, matched.gather(1, row) | active)
    row_col = torch.zeros(B, n + 1, dtype=torch.long, device=dev)
    cols = torch.arange(m + 1, device=dev).expand(B, -1)
    row_col.scatter_(1, p[:, 1:], cols[:, 1:])  # unheld columns all write to the virtual row 0
    return row_col[:, 1:] - 1, v[:, 1:].clamp(max=0.0)


def greedy(cost: Tensor) -> Tensor:
    """Greedy assignment, batched: repeatedly take the cheapest pair of a free row and a free
    column. ``cost`` (B, n, m) with n <= m; returns (B, n) long. Not optimal in general."""
    B, n, m = cost.shape
    if n > m:
        raise ValueError(f"cost: expected no more rows than columns, got shape {tuple(cost.shape)}")
    batch = torch.arange(B, device=cost.device)
    work = cost.to(torch.float64).clone()
    out = torch.zeros(B, n, dtype=torch.long, device=cost.device)
    for _ in range(n):
        flat = work.reshape(B, -1).argmin(1)
        row, col = flat // m, flat % m
        out[batch, row] = col
        work[batch, row, :] = math.inf
        work[batch, :, col] = math.inf
    return out


def assignment_cost_matrix(dist: Tensor, alive: Tensor) -> Tensor:
    """(B, N, S) float64, S = max(N, M): the cost of matching each UAV to each target column.

    Columns 0..M-1 are the targets, at their distance while alive; dead targets and the
    virtual columns M..S-1 (room for the UAVs left over when targets are fewer) cost
    UNMATCHED_COST, more than any sum of distances, so a minimum-cost matching first gives as
    many UAVs as possible distinct living targets, then minimises their total distance. (A
    constant, not one scaled to the data: the potentials of one step's solve then stay a
    tight lower bound at the next.)
    """
    B, N, M = dist.shape
    S = max(N, M)
    cost = torch.full((B, N, S), UNMATCHED_COST, dtype=torch.float64, device=dist.device)
    cost[..., :M] = torch.where(alive[:, None], dist.to(torch.float64), UNMATCHED_COST)
    return cost


def match(cost: Tensor, rule: str = "hungarian") -> Tensor:
    """(B, N) long: the matching column of each UAV under ``rule`` ('hungarian': exact,
    'greedy': closest pair first), from an ``assignment_cost_matrix``."""
    if rule == "hungarian":
        return hungarian(cost)
    if rule == "greedy":
        return greedy(cost)
    raise ValueError(f"rule: expected 'hungarian' or 'greedy', got {rule!r}")


def targets_of(cols: Tensor, dist: Tensor, alive: Tensor) -> Tensor:
    """(B, N) each UAV's target from its matching column: the matched target if it lives,
    else (a UAV left over) its nearest living target; target 0 where none lives."""
    M = dist.shape[2]
    real = cols.clamp(max=M - 1)
    matched = (cols < M) & alive.gather(1, real)
    nearest = torch.where(alive[:, None], dist, math.inf).argmin(2)
    return torch.where(matched, real, nearest)


def assign_targets(dist: Tensor, alive: Tensor, rule: str = "hungarian") -> Tensor:
    """Each UAV's target, (B, N) long, from UAV-target distances ``dist`` (B, N, M) and the
    living targets ``alive`` (B, M): as many UAVs as possible get distinct living targets at
    the least total distance (exact with 'hungarian', greedy with 'greedy'); the UAVs left
    over, when fewer targets live than UAVs fly, take their nearest living target."""
    cols = match(assignment_cost_matrix(dist, alive), rule)
    return targets_of(cols, dist, alive)


def matching_cost(cost: Tensor, cols: Tensor) -> Tensor:
    """(B,) the total cost of the matching ``cols`` (B, N) under ``cost`` (B, N, S)."""
    return cost.gather(2, cols[..., None])[..., 0].sum(1)


def matching_lower_bound(cost: Tensor, v: Tensor) -> Tensor:
    """(B,) a lower bound on the cost of every matching under ``cost`` (B, N, S), from any
    column potentials ``v`` (B, S) <= 0 (the LP dual: each row's cheapest reduced cost plus
    the potentials); v = 0 gives the sum of the row minima."""
    return (cost - v[:, None]).amin(2).sum(1) + v.sum(1)
