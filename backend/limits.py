"""Body limits, content types and JSON nesting, enforced before any route reads a byte.

A pure ASGI middleware:
- a declared ``Content-Length`` over the limit is refused at once (413); a chunked body is
  counted as it streams and refused at the limit (413);
- writes on JSON routes must say ``application/json`` (415); only the checkpoint upload
  takes raw bytes, streamed through with its own, larger limit;
- a JSON body is read whole (it is small, by the limit) and refused when nested deeper than
  ``MAX_DEPTH`` (422, before the parser could recurse on it), then handed to the route.

A failed-token limiter (``FailureLimiter``) lives here too: a client that keeps presenting
unknown tokens is answered 429 for a while, so share tokens cannot be guessed at speed.
"""

import json
import threading
import time
from collections import deque
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

UPLOAD_SUFFIX = "/checkpoint"
MAX_DEPTH = 64


async def reply(
    send: Send, status: int, detail: object, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def nesting_depth(body: bytes) -> int:
    """The deepest nesting of arrays and objects in a JSON text (strings skipped)."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in body:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):  # ] }
            depth -= 1
    return deepest


class BodyLimit:
    def __init__(self, app: ASGIApp, json_limit: int, upload_limit: int) -> None:
        self.app = app
        self.json_limit = json_limit
        self.upload_limit = upload_limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH", "DELETE"):
            await self.app(scope, receive, send)
            return
        path: str = scope["path"]
        upload = scope["method"] == "PUT" and path.endswith(UPLOAD_SUFFIX)
        limit = self.upload_limit if upload else self.json_limit
        headers = {k.decode().lower(): v.decode("latin-1") for k, v in scope["headers"]}
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                await reply(send, 400, "content-length: not a number")
                return
            if int(length) > limit:
                await reply(send, 413, f"body: {length} bytes is over the limit of {limit}")
                return
        chunked = "chunked" in headers.get("transfer-encoding", "").lower()
        has_body = (length is not None and int(length) > 0) or chunked
        if upload:
            await self._stream(scope, receive, send, limit)
            return
        if has_body and path.startswith("/api/"):
            kind = headers.get("content-type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                shown = kind or "none"
                await reply(send, 415, f"content-type: expected application/json, got {shown!r}")
                return
        body = bytearray()
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > limit:
                await reply(send, 413, f"body: over the limit of {limit} bytes")
                return
        depth = nesting_depth(bytes(body))
        if depth > MAX_DEPTH:
            detail = [
                {
                    "loc": ["body"],
                    "msg": f"JSON nested {depth} levels deep; the limit is {MAX_DEPTH}",
                    "type": "value_error",
                }
            ]
            await reply(send, 422, detail)
            return
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if sent:
                return await receive()
            sent = True
            return {"type": "http.request", "body": bytes(body), "more_body": False}

        await self.app(scope, replay, send)

    async def _stream(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        seen = 0
        refused = False

        async def counted() -> Message:
            nonlocal seen, refused
            if refused:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    # Answer 413 now; the route sees a client that went away, and whatever it
                    # tries to send is dropped by ``guarded``.
                    refused = True
                    await reply(send, 413, f"body: over the limit of {limit} bytes")
                    return {"type": "http.disconnect"}
            return message

        async def guarded(message: Message) -> None:
            if not refused:
                await send(message)

        await self.app(scope, counted, guarded)


class FailureLimiter:
    """At most ``limit`` failed token checks per client address in ``window_s`` seconds.
    ``clock`` gives the time in seconds (tests hold it still)."""

    def __init__(
        self, limit: int = 30, window_s: float = 60.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.limit = limit
        self.window_s = window_s
        self.clock = clock
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, client: str, now: float) -> deque[float]:
        times = self._failures.setdefault(client, deque(maxlen=self.limit))
        while times and times[0] < now - self.window_s:
            times.popleft()
        return times

    def blocked(self, client: str) -> float:
        """Seconds until ``client`` may try again (0: not blocked)."""
        now = self.clock()
        with self._lock:
            times = self._recent(client, now)
            if len(times) < self.limit:
                return 0.0
            return max(times[0] + self.window_s - now, 0.1)

    def fail(self, client: str) -> None:
        now = self.clock()
        with self._lock:
            self._recent(client, now).append(now)
            if len(self._failures) > 10_000:  # forget the quietest clients; memory stays bounded
                for key in [k for k, v in self._failures.items() if not v][:5_000]:
                    del self._failures[key]
