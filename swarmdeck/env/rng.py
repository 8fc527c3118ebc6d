"""Counter-based random numbers: a hash of (env key, step counter, lane).

Each environment owns a 32-bit key derived from the seed and its index; the uniforms of a step
are a pure function of that key, the env's step counter and the lane. So a step needs no
generator state, runs the same eagerly and under ``torch.compile`` (where the hash fuses into
the step's kernel instead of costing a pass over memory per draw), and draws bit-identical
numbers in both. All arithmetic stays below 2**63 in int64: no overflow anywhere.
"""

import torch
from torch import Tensor

MASK32 = 0xFFFFFFFF
GOLDEN32 = 0x9E3779B9


def mulmod32(x: Tensor, c: int) -> Tensor:
    """(x * c) mod 2**32 for x in [0, 2**32), splitting c in 16-bit halves to avoid overflow."""
    return (x * (c & 0xFFFF) + (((x * (c >> 16)) & 0xFFFF) << 16)) & MASK32


def hash32(x: Tensor) -> Tensor:
    """Wellons' lowbias32 integer hash of x in [0, 2**32), as int64."""
    x = x ^ (x >> 16)
    x = mulmod32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = mulmod32(x, 0x846CA68B)
    return x ^ (x >> 16)


def env_keys(seed: int, n_envs: int, device: torch.device) -> Tensor:
    """(B,) int64 keys, one per environment, from a seed."""
    seed_hash = hash32(torch.tensor(seed & MASK32, dtype=torch.int64))
    index = torch.arange(n_envs, dtype=torch.int64, device=device)
    return hash32((hash32(index) ^ seed_hash.to(device)) & MASK32)


def lane_offsets(n_lanes: int, device: torch.device) -> Tensor:
    """(L,) int64 spread lane offsets to add to a step's base hash."""
    return mulmod32(torch.arange(n_lanes, dtype=torch.int64, device=device), GOLDEN32)


def uniforms(keys: Tensor, counter: Tensor, lanes: Tensor) -> Tensor:
    """(B, L) float32 uniforms in [0, 1) for step ``counter`` (B,) of each environment."""
    base = hash32((keys ^ mulmod32(counter & MASK32, GOLDEN32)) & MASK32)
    bits = hash32((base[:, None] + lanes) & MASK32)
    return (bits >> 8).to(torch.float32) * (1.0 / 16777216.0)
