"""What every benchmark prints about the machine, and how busy the machine was meanwhile.

Shared by the scripts in bench/ so that each figure comes with the same machine description
and the same reading of other processes' CPU use (multi-threaded torch slows far more than in
proportion when its threads share cores, so a busy row is flagged, not quoted).
"""

from __future__ import annotations

import math
import os
import platform
import socket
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


# ------------------------------------------------------------------------------ processes
def free_port() -> int:
    """A free TCP port on the loopback interface, for a server the benchmark starts."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def rss_mb(pid: int) -> tuple[float, float]:
    """(current, peak) resident memory of ``pid`` in MB, from /proc."""
    values = {}
    with open(f"/proc/{pid}/status", encoding="utf-8") as status:
        for line in status:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = int(rest.split()[0]) / 1024
    return values["VmRSS"], values["VmHWM"]


def process_cpu_s(pid: int) -> float:
    """User and system CPU seconds that process ``pid`` has used."""
    with open(f"/proc/{pid}/stat", encoding="utf-8") as stat:
        fields = stat.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# ------------------------------------------------------------------------------- timing
def percentile(values: list[float], q: float) -> float:
    """The ``q`` quantile (0 to 1) of ``values``, interpolated between the closest ranks
    (numpy's default); NaN for no values."""
    ordered = sorted(values)
    if not ordered:
        return math.nan
    k = (len(ordered) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def cpu_times(mine: tuple[int, ...] = ()) -> tuple[float, float, float] | None:
    """(busy, total) CPU seconds of the whole machine from /proc/stat, and those of this
    process and of the processes ``mine`` (a server the benchmark started, say)."""
    try:
        with open("/proc/stat", encoding="utf-8") as f:
            fields = [float(x) for x in f.readline().split()[1:9]]
        theirs = sum(process_cpu_s(pid) for pid in mine)
    except (OSError, ValueError):
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = fields
    tick = float(os.sysconf("SC_CLK_TCK"))
    busy = (user + nice + system + irq + softirq + steal) / tick
    own = os.times()
    return busy, busy + (idle + iowait) / tick, own.user + own.system + theirs


def others_share(
    start: tuple[float, float, float] | None, mine: tuple[int, ...] = ()
) -> float | None:
    """Share of all CPUs that processes other than this one and ``mine`` (and the
    hypervisor's steal) used since ``start``, which ``cpu_times(mine)`` gave."""
    end = cpu_times(mine)
    if start is None or end is None or end[1] <= start[1]:
        return None
    others = (end[0] - start[0]) - (end[2] - start[2])
    return max(0.0, others / (end[1] - start[1]))
