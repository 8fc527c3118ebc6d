"""What every benchmark prints about the machine, and how busy the machine was meanwhile.

Shared by the scripts in bench/ so that each figure comes with the same machine description
and the same reading of other processes' CPU use (multi-threaded torch slows far more than in
proportion when its threads share cores, so a busy row is flagged, not quoted).
"""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata
from typing import Any

import torch


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, Any]:
    return {
        "nproc": len(os.sched_getaffinity(0)),
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu_model(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "numpy": version("numpy"),
        "swarmdeck": version("swarmdeck"),
        "vmas": version("vmas"),
        "mpe2": version("mpe2"),
        "pettingzoo": version("pettingzoo"),
        "load_average_start": list(os.getloadavg()),
    }


# ------------------------------------------------------------------------------- timing
def cpu_times() -> tuple[float, float, float] | None:
    """(busy, total) CPU seconds of the whole machine from /proc/stat, and this process's."""
    try:
        with open("/proc/stat", encoding="utf-8") as f:
            fields = [float(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = fields
    tick = float(os.sysconf("SC_CLK_TCK"))
    busy = (user + nice + system + irq + softirq + steal) / tick
    own = os.times()
    return busy, busy + (idle + iowait) / tick, own.user + own.system


def others_share(start: tuple[float, float, float] | None) -> float | None:
    """Share of all CPUs that processes other than this one (and the hypervisor's steal) used
    since ``start``."""
    end = cpu_times()
    if start is None or end is None or end[1] <= start[1]:
        return None
    others = (end[0] - start[0]) - (end[2] - start[2])
    return max(0.0, others / (end[1] - start[1]))
