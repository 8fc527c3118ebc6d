"""What a run still has to send, in order: metric reports and checkpoint uploads.

The reader of the runner's events puts points, trajectories and checkpoints in; the
supervisor takes one item at a time, delivers it (retrying as long as it takes) and takes the
next. Points are gathered into reports of at most ``max_points`` points or ``max_age_s``
seconds, whichever comes first; a report carries at most one trajectory. A checkpoint seals the
report before it, so it is uploaded only after every point up to its episode was delivered.
Nothing is dropped, with one exception: a checkpoint still waiting when a newer one arrives is
superseded (its file deleted) and the newer one is queued last, behind its own points; the
backend only needs the newest to resume.
"""

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Report:
    """One POST .../report: points [{"step", "values"}] and trajectories [{"episode", "frames"}]."""

    points: list[dict[str, Any]] = field(default_factory=list)
    frames: list[dict[str, Any]] = field(default_factory=list)
    opened_at: float = 0.0


@dataclass(frozen=True)
class CheckpointUpload:
    """One PUT .../checkpoint of the file at ``path`` (deleted once uploaded)."""

    episode: int
    path: Path


Item = Report | CheckpointUpload


class Outbox:
    """A thread-safe FIFO of reports and uploads for one producer and one consumer."""

    def __init__(
        self,
        max_points: int = 500,
        max_age_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_points = max_points
        self.max_age_s = max_age_s
        self.clock = clock
        self.queue: deque[Item] = deque()
        self.open: Report | None = None
        self.closed = False
        self.lock = threading.Condition()

    def add_point(self, step: int, values: dict[str, float | None]) -> None:
        with self.lock:
            report = self._open_report()
            report.points.append({"step": step, "values": values})
            if len(report.points) >= self.max_points:
                self._seal()

    def add_trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        with self.lock:
            if self.open is not None and self.open.frames:
                self._seal()
            self._open_report().frames.append({"episode": episode, "frames": frames})

    def add_checkpoint(self, episode: int, path: Path) -> None:
        with self.lock:
            self._seal()
            for item in list(self.queue):
                if isinstance(item, CheckpointUpload):
                    self.queue.remove(item)
                    item.path.unlink(missing_ok=True)
            self.queue.append(CheckpointUpload(episode, path))
            self.lock.notify_all()

    def close(self) -> None:
        """No more input: the open report is sealed and ``drained`` becomes true once empty."""
        with self.lock:
            self._seal()
            self.closed = True
            self.lock.notify_all()

    def take(self, timeout: float) -> Item | None:
        """The next item to deliver (removed from the box), or None after ``timeout``."""
        deadline = self.clock() + timeout
        with self.lock:
            while True:
                if self.open is not None and (
                    not self.queue and self.clock() - self.open.opened_at >= self.max_age_s
                ):
                    self._seal()
                if self.queue:
                    return self.queue.popleft()
                left = deadline - self.clock()
                if left <= 0:
                    return None
                if self.open is not None:
                    left = min(left, max(0.0, self.open.opened_at + self.max_age_s - self.clock()))
                self.lock.wait(max(left, 0.001))

    @property
    def drained(self) -> bool:
        """Closed and nothing left to take."""
        with self.lock:
            return self.closed and not self.queue and self.open is None

    def drop_all(self) -> int:
        """Forgets everything still queued (a stale attempt); returns how many points."""
        with self.lock:
            self._seal()
            dropped = 0
            for item in self.queue:
                if isinstance(item, CheckpointUpload):
                    item.path.unlink(missing_ok=True)
                else:
                    dropped += len(item.points)
            self.queue.clear()
            self.closed = True
            self.lock.notify_all()
            return dropped

    def _open_report(self) -> Report:
        if self.open is None:
            self.open = Report(opened_at=self.clock())
            self.lock.notify_all()
        return self.open

    def _seal(self) -> None:
        if self.open is not None and (self.open.points or self.open.frames):
            self.queue.append(self.open)
            self.lock.notify_all()
        self.open = None
