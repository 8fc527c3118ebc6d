"""Live streams: each WebSocket subscriber gets a bounded queue of the newest messages.

Publishing never blocks and never grows memory without bound: when a subscriber's queue is
full (a slow browser), its oldest message is dropped and the next message it receives says
how many it missed (``"dropped"``), so the client can refetch the series if it cares. A run's
messages go to the run's subscribers and to its experiment's.
"""

import asyncio
import contextlib
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

QUEUE_LIMIT = 256  # messages per subscriber


@dataclass(eq=False)
class Subscriber:
    """One WebSocket's mailbox."""

    topics: frozenset[str]
    limit: int = QUEUE_LIMIT
    messages: deque[dict[str, Any]] = field(default_factory=deque)
    dropped: int = 0
    wake: asyncio.Event = field(default_factory=asyncio.Event)

    def offer(self, message: dict[str, Any]) -> None:
        if len(self.messages) >= self.limit:
            self.messages.popleft()
            self.dropped += 1
        self.messages.append(message)
        self.wake.set()

    async def next_batch(self) -> list[dict[str, Any]]:
        """Wait for messages, then take all of them (oldest first)."""
        while not self.messages:
            self.wake.clear()
            await self.wake.wait()
        batch = list(self.messages)
        self.messages.clear()
        if self.dropped:
            batch[0] = {**batch[0], "dropped": self.dropped}
            self.dropped = 0
        return batch


class Hub:
    """Topic-based fan-out, fed from the request threads, drained by the event loop."""

    def __init__(self) -> None:
        self.loop: asyncio.AbstractEventLoop | None = None
        self.subscribers: set[Subscriber] = set()
        self._lock = threading.Lock()

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop

    def subscribe(self, topics: set[str], limit: int = QUEUE_LIMIT) -> Subscriber:
        subscriber = Subscriber(frozenset(topics), limit)
        with self._lock:
            self.subscribers.add(subscriber)
        return subscriber

    def unsubscribe(self, subscriber: Subscriber) -> None:
        with self._lock:
            self.subscribers.discard(subscriber)

    def publish(self, topics: set[str], message: dict[str, Any]) -> None:
        """Safe from any thread; delivery happens on the event loop."""
        if self.loop is None or self.loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed since the check
            self.loop.call_soon_threadsafe(self._deliver, frozenset(topics), message)

    def _deliver(self, topics: frozenset[str], message: dict[str, Any]) -> None:
        with self._lock:
            targets = [s for s in self.subscribers if s.topics & topics]
        for subscriber in targets:
            subscriber.offer(message)


def run_topics(run_id: int, experiment_id: int | None) -> set[str]:
    topics = {f"run:{run_id}"}
    if experiment_id is not None:
        topics.add(f"experiment:{experiment_id}")
    return topics
