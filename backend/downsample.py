"""Downsampling of long series for charts, keeping the extremes (MinMax-LTTB)."""

import numpy as np
from tsdownsample import MinMaxLTTBDownsampler

_SAMPLER = MinMaxLTTBDownsampler()  # type: ignore[no-untyped-call]


def downsample(steps: np.ndarray, values: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` points of (steps, values); NaNs are left out."""
    finite = np.flatnonzero(np.isfinite(values))
    if len(finite) <= max_points:
        return finite
    chosen = _SAMPLER.downsample(steps[finite].astype(np.float64), values[finite], n_out=max_points)
    return finite[np.asarray(chosen, dtype=np.int64)]
