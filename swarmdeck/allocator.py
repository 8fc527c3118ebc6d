"""Keep the memory a training process frees for its next allocation (glibc's malloc only).

An update allocates and frees the same few hundred tensors every time, most of them between
128 KiB and a few MiB. glibc's malloc serves blocks of that size from fresh pages the kernel
must fault in and zero, or hands the freed top of its heap back to the kernel, so that the
next update faults the pages in again: about 600 page faults per MADDPG update on 3a2o, and
5-10 % of its time (docs/benchmarks.md). With a larger mmap threshold and trim threshold the
freed blocks stay in the heap and are reused. Nothing changes in what is computed.
"""

import ctypes
import ctypes.util
import sys

# mallopt's parameter numbers (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 32 * 2**20
"""Blocks smaller than this come from the heap: glibc's largest allowed threshold on 64-bit.
The replay's table, far larger, is still its own mapping."""
TRIM_THRESHOLD = 256 * 2**20
"""Free memory at the heap's top kept for reuse, at most: more than one update's churn even at
20 UAVs, and an upper bound on what the setting adds to the resident size."""

_kept = False


def keep_freed_memory() -> bool:
    """Set glibc's thresholds once per process; True if they are set (False elsewhere: on
    another C library or platform the call does nothing)."""
    global _kept
    if _kept:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # no glibc (musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _kept = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
    return _kept
