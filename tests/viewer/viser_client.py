"""A minimal client of viser's own WebSocket protocol that mirrors the scene it is sent.

viser sends binary frames: the sizes of a zstd-compressed msgpack payload, the payload, then
the raw numpy buffers its messages point at (``{"__binary_index", "dtype"}`` placeholders).
The mirror applies the scene messages (``*Message`` that add a node, ``SceneNodeUpdateMessage``,
``SetSceneNodeVisibilityMessage``, ``RemoveSceneNodeMessage``) and the GUI ones to plain
dicts, so a test can ask what a browser would now be drawing.
"""

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec.msgpack
import numpy as np
import viser
import websockets.asyncio.client
import zstandard
from websockets.typing import Subprotocol


def decode(frame: bytes) -> list[dict[str, Any]]:
    """One binary WebSocket frame from viser to its messages, arrays as flat numpy arrays."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    payload = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], size)
    body = msgspec.msgpack.decode(payload)
    buffers, offset = [], 16 + compressed
    for length in body["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(frame[offset : offset + length])
        offset += length

    def resolve(value: Any) -> Any:
        if isinstance(value, dict):
            if "__binary_index" in value and "dtype" in value:
                return np.frombuffer(buffers[value["__binary_index"]], dtype=value["dtype"])
            return {k: resolve(v) for k, v in value.items()}
        if isinstance(value, list):
            return [resolve(v) for v in value]
        return value

    messages: list[dict[str, Any]] = resolve(body["messages"])
    return messages


class SceneMirror:
    """Connects to a viser server in a background thread and mirrors its scene and GUI."""

    def __init__(self, url: str) -> None:
        self.url = url.replace("http://", "ws://")
        self.lock = threading.RLock()
        self.nodes: dict[str, dict[str, Any]] = {}  # name -> {"type", "props", "visible"}
        self.gui: dict[str, dict[str, Any]] = {}  # uuid -> {"type", "props", "value"}
        self.counts: dict[str, int] = {}  # message type -> how many arrived
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "SceneMirror":
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        try:
            asyncio.run(self._receive())
        except BaseException as error:  # surfaced by wait_for
            self.error = error

    async def _receive(self) -> None:
        async with websockets.asyncio.client.connect(
            self.url,
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            max_size=2**28,
        ) as stream:
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(stream.recv(), timeout=0.2)
                except TimeoutError:
                    continue
                assert isinstance(frame, bytes)
                with self.lock:
                    for message in decode(frame):
                        self._apply(message)

    def _apply(self, message: dict[str, Any]) -> None:
        kind = message["type"]
        self.counts[kind] = self.counts.get(kind, 0) + 1
        name = message.get("name")
        if kind == "SceneNodeUpdateMessage" and name in self.nodes:
            self.nodes[name]["props"].update(message["updates"])
            self.nodes[name]["updates"] += 1
        elif kind == "SetSceneNodeVisibilityMessage" and name in self.nodes:
            self.nodes[name]["visible"] = message["visible"]
        elif kind == "RemoveSceneNodeMessage" and isinstance(name, str):
            self.nodes.pop(name, None)
        elif kind == "GuiUpdateMessage" and message["uuid"] in self.gui:
            entry = self.gui[message["uuid"]]
            updates = dict(message["updates"])
            if "value" in updates:
                entry["value"] = updates.pop("value")
            entry["props"].update(updates)
        elif kind.startswith("Gui") and "uuid" in message and "props" in message:
            self.gui[message["uuid"]] = {
                "type": kind,
                "props": dict(message["props"]),
                "value": message.get("value"),
            }
        elif isinstance(name, str) and "props" in message:
            self.nodes[name] = {
                "type": kind,
                "props": dict(message["props"]),
                "visible": True,
                "updates": 0,
            }

    def wait_for(
        self, predicate: Callable[["SceneMirror"], bool], timeout: float = 30, what: str = ""
    ) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.error is not None:
                raise AssertionError(f"viser client failed: {self.error!r}")
            with self.lock:
                if predicate(self):
                    return
            time.sleep(0.05)
        with self.lock:
            names = sorted(self.nodes)
        raise AssertionError(f"timed out waiting for {what or predicate}; nodes: {names}")

    def props(self, name: str) -> dict[str, Any]:
        with self.lock:
            return dict(self.nodes[name]["props"])

    def gui_by_label(self, label: str) -> dict[str, Any]:
        with self.lock:
            for entry in self.gui.values():
                if entry["props"].get("label") == label or entry["props"].get("title") == label:
                    return {**entry, "props": dict(entry["props"])}
        raise KeyError(label)
