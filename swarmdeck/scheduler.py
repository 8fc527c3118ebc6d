"""Training runs side by side on one machine, as many at once as its cores and memory hold.

A run's replay is allocated up front and is most of its memory (a 10a5o CMD-MADDPG run's is
7.4 GB), so the scheduler starts a run beside the running ones only while their needs fit
what the machine has available: two 10a5o runs side by side were killed for memory once.
"""

import math
import os
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from multiprocessing import active_children, get_context
from pathlib import Path
from types import FrameType

from swarmdeck.records import Unit
from swarmdeck.signals import stop_signals_handled

#: Memory a training process takes besides its replay (torch, the networks, the envs).
PROCESS_OVERHEAD_BYTES = 2_000_000_000


def unit_bytes(unit: Unit) -> int:
    """The memory a unit's training process needs: its replay, allocated up front, and the
    rest of the process."""
    from swarmdeck.algos import LEARNERS

    algo, config, env = unit.resolved()
    return LEARNERS[algo].replay_bytes(config, env) + PROCESS_OVERHEAD_BYTES


def available_bytes() -> int | None:
    """MemAvailable of /proc/meminfo, or None where there is none."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def next_fitting(pending: list[int], running: list[int], budget: float) -> int | None:
    """Which pending unit (by its memory need) to start beside the running ones: the first
    that fits the budget, None if none does. With nothing running, the first always starts,
    so a unit larger than the budget still runs, alone."""
    if not pending:
        return None
    if not running:
        return 0
    used = sum(running)
    return next((i for i, need in enumerate(pending) if used + need <= budget), None)


def _worker_init(threads: int) -> None:
    """``threads`` torch threads per worker process (1 unless asked: ``jobs`` runs share the
    cores). A Ctrl-C at the terminal is for a worker's run, which hears it
    (``stop_on_interrupt``): an idle worker ignores it, where it would die and break the
    pool."""
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(threads)


def set_threads(threads: int) -> None:
    """This process's torch threads (``--threads``), refused below 1 naming the flag."""
    if threads < 1:
        raise ValueError(f"threads: expected integer >= 1, got {threads}")
    import torch

    torch.set_num_threads(threads)


@contextmanager
def interrupted_by_signals() -> Iterator[None]:
    """While inside, SIGINT and SIGTERM raise KeyboardInterrupt (named after the signal), and
    after the first a second SIGINT does too while SIGTERM is ignored, so the stop is not
    cut short. Installed whatever the process inherited: a command started in the background
    from a script inherits SIGINT ignored, and Python then installs no handler of its own,
    so without this a grid that trains in worker processes would never hear its Ctrl-C, and
    a SIGTERM would kill it while its workers trained on."""

    def on_signal(signum: int, frame: FrameType | None) -> None:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt(signal.Signals(signum).name)

    with stop_signals_handled(on_signal):
        yield


def run_units(
    units: list[Unit], run: Callable[[Unit], Path], jobs: int, threads: int | None = None
) -> None:
    """``run`` every unit in order, ``jobs`` at a time in worker processes when more than
    one, never more at once than the machine's memory holds. Each run, and this process, has
    ``threads`` torch threads; None: one in each worker, and torch's own count (one per
    core) for runs made one at a time in this process. ``run`` must be picklable (a
    module-level function, or a ``functools.partial`` of one). SIGINT or SIGTERM stops it
    (``interrupted_by_signals``): a run training then stops after its step with a checkpoint
    (``stop_on_interrupt``), and KeyboardInterrupt is raised here."""
    if threads is not None:
        set_threads(threads)  # refused before any run starts; the workers get the same
    with interrupted_by_signals():
        _run_units(units, run, jobs, threads)


def _run_units(
    units: list[Unit], run: Callable[[Unit], Path], jobs: int, threads: int | None
) -> None:
    budget = available_bytes() or math.inf
    need = {id(unit): unit_bytes(unit) for unit in units}
    for unit in units:
        if need[id(unit)] > budget:
            print(
                f"reproduce: {unit.scenario} {unit.method} seed {unit.seed} needs "
                f"{need[id(unit)] / 1e9:.1f} GB, more than the {budget / 1e9:.1f} GB "
                "available; it runs alone and may be killed for memory",
                file=sys.stderr,
            )
    if jobs <= 1 or len(units) <= 1:
        for unit in units:
            run(unit)
        return
    # Spawned, not forked: torch's thread pools do not survive a fork.
    with ProcessPoolExecutor(
        jobs, mp_context=get_context("spawn"), initializer=_worker_init, initargs=(threads or 1,)
    ) as pool:
        pending = list(units)
        running: dict[Future[Path], int] = {}
        try:
            while pending or running:
                while len(running) < jobs:
                    i = next_fitting([need[id(u)] for u in pending], [*running.values()], budget)
                    if i is None:
                        break
                    unit = pending.pop(i)
                    running[pool.submit(run, unit)] = need[id(unit)]
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    del running[future]
                    future.result()
        except BaseException:
            # Ctrl-C, or a run that failed or was stopped: the others stop too, after their
            # step and with a checkpoint (SIGTERM, as ``stop_on_interrupt`` hears it; a
            # Ctrl-C at a terminal has reached them already, and twice is harmless), and
            # leaving the pool waits until they have.
            for child in active_children():
                if child.pid:
                    os.kill(child.pid, signal.SIGTERM)
            raise
