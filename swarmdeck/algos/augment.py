"""Symmetry augmentation of sampled transitions (``symmetry_augment``; not in the paper).

The battlefield looks the same under the eight symmetries of the square arena (the dihedral
group D4: four rotations, four reflections) and under any renumbering of the threat zones: the
arena is centred on the origin, spawns are uniform, the targets' eight headings map onto each
other and the position noise is isotropic. So a transition seen through one of these
symmetries is another transition the environment could have produced, with the same reward.
``SymmetryAugment`` draws one symmetry and one zone order per sampled transition and rewrites
its observations (at t and t+1) and actions accordingly: every planar vector is rotated or
reflected, headings with it, the ego-frame "left" coordinate and the turn command change sign
under a reflection, and the zones' slots are permuted. Scalars (speeds, distances, flags,
time) are unchanged, and so are the rewards.

The rare states just before a zone entry are then seen up to 8 K! times as often, which is the
point: ``swarmdeck diagnose`` found the critics blind to them because they are rare.
"""

import torch
from torch import Tensor

from swarmdeck.env.config import EnvConfig
from swarmdeck.env.dynamics import obs_layout

#: The 2x2 matrices of D4 (rows), the first four rotations, the last four reflections.
D4 = (
    ((1.0, 0.0), (0.0, 1.0)),
    ((0.0, -1.0), (1.0, 0.0)),
    ((-1.0, 0.0), (0.0, -1.0)),
    ((0.0, 1.0), (-1.0, 0.0)),
    ((1.0, 0.0), (0.0, -1.0)),
    ((-1.0, 0.0), (0.0, 1.0)),
    ((0.0, 1.0), (1.0, 0.0)),
    ((0.0, -1.0), (-1.0, 0.0)),
)

#: Observation parts that hold planar vectors, laid out as all x, then all y.
VECTORS = (
    "own_pos",
    "own_heading",
    "assigned_offset",
    "mate_offsets",
    "mate_headings",
    "target_offsets",
    "threat_offsets",
)

#: Observation parts with one entry per threat zone (vectors: one x and one y per zone).
PER_ZONE = (
    "threat_offsets",
    "threat_visible",
    "threat_ego_offsets",
    "threat_edge_distance",
    "threat_inside",
    "threat_heading_contact",
)


class SymmetryAugment:
    """Rewrites a replay batch through a random symmetry per transition (module docstring)."""

    def __init__(self, env_config: EnvConfig, device: torch.device) -> None:
        self.layout = obs_layout(env_config)
        self.n_zones = env_config.n_threats
        self.matrices = torch.tensor(D4, device=device)  # (8, 2, 2)
        self.det = torch.linalg.det(self.matrices)  # (8,) +1 rotations, -1 reflections

    def draw(self, b: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """Random group elements (b,) indexing ``D4`` and zone orders (b, K)."""
        device = self.matrices.device
        element = torch.randint(0, len(D4), (b,), generator=generator, device=device)
        keys = torch.rand(b, self.n_zones, generator=generator, device=device)
        return element, keys.argsort(1)

    def __call__(self, batch: dict[str, Tensor], generator: torch.Generator) -> dict[str, Tensor]:
        """A copy of ``batch`` with ``obs``, ``next_obs`` and ``action`` rewritten (and the
        planner's move, ``teacher_action``, where ``planner_imitation`` stores it)."""
        element, order = self.draw(batch["obs"].shape[0], generator)
        out = dict(batch)
        for name in ("obs", "next_obs"):
            out[name] = self.observation(batch[name], element, order)
        for name in ("action", "teacher_action"):
            if name in batch:
                out[name] = self.action(batch[name], element)
        return out

    def observation(self, obs: Tensor, element: Tensor, order: Tensor) -> Tensor:
        """(b, N, D) observations seen through group elements (b,) and zone orders (b, K):
        ``order[j, k]`` is the old slot that new slot k takes."""
        out = obs.clone()
        g = self.matrices[element][:, None, None]  # (b, 1, 1, 2, 2): g[..., r, c] is (b, 1, 1)
        sign = self.det[element][:, None, None]  # (b, 1, 1)
        for name in VECTORS:
            part = self.layout[name]
            half = (part.stop - part.start) // 2
            x, y = obs[..., part.start : part.start + half], obs[..., part.start + half : part.stop]
            out[..., part.start : part.start + half] = g[..., 0, 0] * x + g[..., 0, 1] * y
            out[..., part.start + half : part.stop] = g[..., 1, 0] * x + g[..., 1, 1] * y
        if "threat_ego_offsets" in self.layout:  # (ahead, left): left flips under reflection
            part = self.layout["threat_ego_offsets"]
            left = slice(part.start + self.n_zones, part.stop)
            out[..., left] = sign * out[..., left]
        if self.n_zones > 1:
            out = self.permute_zones(out, order)
        return out

    def permute_zones(self, obs: Tensor, order: Tensor) -> Tensor:
        """Renumber the zones in every per-zone part of (b, N, D) observations."""
        out = obs.clone()
        K = self.n_zones
        index = order[:, None, :].expand(-1, obs.shape[1], -1)  # (b, N, K)
        for name in PER_ZONE:
            if name not in self.layout:
                continue
            part = self.layout[name]
            for start in range(part.start, part.stop, K):  # one block of K per coordinate
                out[..., start : start + K] = obs[..., start : start + K].gather(2, index)
        return out

    def action(self, action: Tensor, element: Tensor) -> Tensor:
        """(b, N, 2) actions (speed, turn): the turn changes sign under a reflection."""
        out = action.clone()
        out[..., 1] = self.det[element][:, None] * action[..., 1]
        return out
