"""The step's geometry of straight moves and the separation layer (``EnvConfig.uav_separation``).

``flown_before`` is the first crossing of a straight move into a circle, which both safety
layers use: the threat shield (``StepKernel._shield``) against the zones, and ``separate``
against the teammates. Plain functions of tensors in the step's env-minor layout (see
``swarmdeck.env.dynamics``), so they run eagerly or inside ``torch.compile``.
"""

import torch
from torch import Tensor

from swarmdeck.env.config import EnvConfig


def flown_before(start: Tensor, step: Tensor, radius: float, guarded: Tensor) -> Tensor:
    """The fraction of a straight move ``step`` (2, ...) flown before it first comes within
    ``radius`` of each obstacle (``start``: from the obstacle to the mover, (2, ...)): 1
    where it never does or the obstacle is not ``guarded``, 0 for a move inward from within
    ``radius``. The first root f of |start + f step| = radius, a f^2 + 2 b f + q = 0."""
    a = step.square().sum(0).clamp(min=1e-12)
    b = (start * step).sum(0)
    q = start.square().sum(0) - radius**2
    disc = b.square() - a * q
    first = (-b - disc.clamp(min=0.0).sqrt()) / a
    crosses = guarded & (b < 0) & (disc > 0) & (first < 1.0)
    return torch.where(crosses, first.clamp(min=0.0), 1.0)


def separate(
    config: EnvConfig, s: dict[str, Tensor], moved: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """``EnvConfig.uav_separation``: the UAVs' positions after their moves (2, N, B) with
    no pair brought into contact, the fraction of each move's length flown (N, B), and
    where a move was cut (N, B). UAV i moves after UAVs 0..i-1 and before i+1..N-1: its
    straight move from its position to ``moved`` stops at the first point within
    2 uav_radius + shield_margin of a teammate, the earlier ones where they now stand
    and the later ones where they stand yet (each of those then keeps clear of it in
    turn). One already that close may only move away, one in contact is free. A point
    that rounding leaves in contact, or (after a sliding shield's move, not a straight
    one) inside a zone the UAV was outside of, gives way to staying put, which every
    earlier UAV kept clear of."""
    c = config
    pos = s["uav_pos"]
    touch_sq = (2 * c.uav_radius) ** 2
    guard_zones = c.threat_shield and c.shield_slide and c.n_threats > 0
    placed: list[Tensor] = []
    cut: list[Tensor] = []
    for i in range(c.n_uavs):
        mates = torch.cat((torch.stack(placed, 1), pos[:, i + 1 :]), 1) if placed else pos[:, 1:]
        here, step = pos[:, i], moved[:, i] - pos[:, i]  # (2, B)
        start = here[:, None] - mates  # (2, N - 1, B) teammate to UAV
        apart = start.square().sum(0) >= touch_sq
        keep = flown_before(start, step[:, None], 2 * c.uav_radius + c.shield_margin, apart)
        keep = keep.min(0).values  # (B,)
        end = here + keep * step
        stay = (((end[:, None] - mates).square().sum(0) < touch_sq) & apart).any(0)
        if guard_zones:
            reach_sq = (c.uav_radius + c.threat_radius) ** 2
            was = (here[:, None] - s["threat_pos"]).square().sum(0) >= reach_sq  # (K, B)
            now = (end[:, None] - s["threat_pos"]).square().sum(0) < reach_sq
            stay = stay | ((was & now).any(0) & (keep < 1.0) & s["shield_on"])
        placed.append(torch.where(stay, here, end))
        cut.append((keep < 1.0) | stay)
    separated = torch.stack(placed, 1)
    return separated, share_flown(pos, moved, separated), torch.stack(cut)


def share_flown(pos: Tensor, moved: Tensor, end: Tensor) -> Tensor:
    """The share of each commanded move's length (``pos`` to ``moved``, (2, N, B)) that the
    UAV flew to ``end``, at most 1; 1 for a move of no length. A safety layer's move need
    not lie on the commanded segment (a slide), so it is measured by length."""
    length = (moved - pos).norm(dim=0)
    flown = (end - pos).norm(dim=0) / length.clamp(min=1e-12)
    return torch.where(length > 1e-12, flown.clamp(max=1.0), 1.0)
