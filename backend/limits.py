"""Body limits and content types, enforced before any route reads a byte.

A pure ASGI middleware: a declared ``Content-Length`` over the limit is refused at once
(413), and a chunked body is counted as it streams and cut off at the limit (413). Writes on
JSON routes must say ``application/json`` (415); only the checkpoint upload takes raw bytes,
with its own, larger limit.
"""

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send

UPLOAD_SUFFIX = "/checkpoint"


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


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
                await _reply(send, 400, "content-length: not a number")
                return
            if int(length) > limit:
                await _reply(send, 413, f"body: {length} bytes is over the limit of {limit}")
                return
        has_body = (length is not None and int(length) > 0) or "chunked" in headers.get(
            "transfer-encoding", ""
        )
        if has_body and not upload and path.startswith("/api/"):
            kind = headers.get("content-type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                await _reply(
                    send, 415, f"content-type: expected application/json, got {kind or 'none'!r}"
                )
                return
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
                    # Answer 413 now; the app sees a client that went away, and whatever it
                    # tries to send is dropped by ``guarded``.
                    refused = True
                    await _reply(send, 413, f"body: over the limit of {limit} bytes")
                    return {"type": "http.disconnect"}
            return message

        async def guarded(message: Message) -> None:
            if not refused:
                await send(message)

        await self.app(scope, counted, guarded)
