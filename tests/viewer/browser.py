"""Headless Chromium (Debian's /usr/bin/chromium) on the viewer's page, over DevTools.

``screenshot(url, path)`` opens the page, waits until viser's client shows the run live, hides
the notice viser raises about software WebGL (headless Chromium renders with SwiftShader),
and saves a PNG. ``python -m tests.viewer.browser docs/img/viewer.png`` makes the screenshot
of docs/viewer.md: a real backend, a run reporting an episode recorded from the environment
(5a5o, the scripted pursuit policy), and the viewer, run in-process to pause it at one step.
"""

import asyncio
import base64
import concurrent.futures
import itertools
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import websockets.asyncio.client

from backend.viewer.api import Api
from backend.viewer.cli import LocalViserServer
from backend.viewer.viewer import Viewer
from tests.support import stop_group
from tests.viewer.conftest import ADMIN_TOKEN, running_backend

CHROMIUM = Path("/usr/bin/chromium")


def chromium_available() -> bool:
    return CHROMIUM.exists() and shutil.which(str(CHROMIUM)) is not None


class DevTools:
    """One page target's DevTools connection: send a command, get its result."""

    def __init__(self, connection: websockets.asyncio.client.ClientConnection) -> None:
        self.connection = connection
        self.ids = itertools.count(1)

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        ident = next(self.ids)
        await self.connection.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            reply = json.loads(await self.connection.recv())
            if reply.get("id") == ident:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                result: dict[str, Any] = reply.get("result", {})
                return result

    async def evaluate(self, expression: str) -> Any:
        result = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")


CLICK_PAUSE = (
    "(() => { const b = [...document.querySelectorAll('button')]"
    ".find(e => e.innerText.trim() === 'Pause'); if (b) { b.click(); } return Boolean(b); })()"
)
HIDE_NOTICES = (
    "document.querySelectorAll('.mantine-Notifications-root').forEach(e => e.remove()); true"
)


async def _wait_for_text(tools: DevTools, wanted: str, deadline: float, canvas: bool) -> str:
    text = ""
    while time.monotonic() < deadline:
        text = await tools.evaluate("document.body ? document.body.innerText : ''") or ""
        drawn = await tools.evaluate("document.querySelectorAll('canvas').length")
        if wanted in text and (drawn or not canvas):
            return text
        await asyncio.sleep(0.25)
    raise TimeoutError(f"the page never showed {wanted!r}; it shows: {text[:500]!r}")


async def _capture(
    debug_port: int,
    url: str,
    path: Path,
    size: tuple[int, int],
    ready_text: str,
    settle_s: float,
    timeout_s: float,
    when_ready: Callable[[], None] | None,
    then_text: str | None,
    pause: bool,
) -> str:
    targets = httpx.get(f"http://127.0.0.1:{debug_port}/json/list", timeout=10).json()
    page = next(t for t in targets if t.get("type") == "page")
    async with websockets.asyncio.client.connect(
        page["webSocketDebuggerUrl"], max_size=2**28
    ) as connection:
        tools = DevTools(connection)
        await tools.call("Page.enable")
        await tools.call(
            "Emulation.setDeviceMetricsOverride",
            width=size[0],
            height=size[1],
            deviceScaleFactor=1,
            mobile=False,
        )
        await tools.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        text = await _wait_for_text(tools, ready_text, deadline, canvas=True)
        if when_ready is not None:
            await asyncio.to_thread(when_ready)
        if then_text is not None:
            text = await _wait_for_text(tools, then_text, deadline, canvas=True)
        await asyncio.sleep(settle_s)
        if pause:  # and let a software-rendered canvas catch up with the panel
            if not await tools.evaluate(CLICK_PAUSE):
                raise RuntimeError("no Pause button on the page")
            await asyncio.sleep(2.0)
        await tools.evaluate(HIDE_NOTICES)
        await asyncio.sleep(0.3)
        shot = await tools.call("Page.captureScreenshot", format="png")
        path.write_bytes(base64.b64decode(shot["data"]))
        return text


def screenshot(
    url: str,
    path: Path,
    size: tuple[int, int] = (1400, 860),
    ready_text: str = "live: connected",
    settle_s: float = 3.0,
    timeout_s: float = 60.0,
    when_ready: Callable[[], None] | None = None,
    then_text: str | None = None,
    pause: bool = False,
) -> str:
    """Save ``url`` as rendered by headless Chromium to ``path``; the page's text. Once the
    page shows ``ready_text``, ``when_ready()`` runs (a test reports frames then), the page is
    awaited until it shows ``then_text``, and the picture is taken ``settle_s`` later (after
    pressing Pause, with ``pause``)."""
    with tempfile.TemporaryDirectory() as profile:
        process = subprocess.Popen(
            [
                str(CHROMIUM),
                "--headless",
                "--no-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--hide-scrollbars",
                "--no-first-run",
                f"--window-size={size[0]},{size[1]}",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={profile}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            active = Path(profile) / "DevToolsActivePort"
            deadline = time.monotonic() + 30
            while not active.exists() or not active.read_text().strip():
                if process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("chromium did not open its DevTools port")
                time.sleep(0.1)
            port = int(active.read_text().split()[0])
            # In a thread of its own: a test session may already run an event loop in this
            # one (Playwright's sync API does, for the dashboard's tests).
            with concurrent.futures.ThreadPoolExecutor(1) as pool:
                return pool.submit(
                    asyncio.run,
                    _capture(
                        port,
                        url,
                        path,
                        size,
                        ready_text,
                        settle_s,
                        timeout_s,
                        when_ready,
                        then_text,
                        pause,
                    ),
                ).result()
        finally:
            stop_group(process, 20)  # its whole group: the zygote and GPU helpers too


def _documentation_shot(out: Path) -> None:
    """The viewer in-process (so the picture is of one chosen frame), paused at step 24 of a
    5a5o episode that a real backend serves."""
    from swarmdeck.env import make
    from swarmdeck.env.render import pursuit_policy, record_episode

    env = make("5a5o", n_envs=1, seed=3, auto_reset=False)
    frames = record_episode(env, pursuit_policy)
    with tempfile.TemporaryDirectory() as directory, running_backend(Path(directory)) as backend:
        run = backend.create_run(algo="cmd-maddpg", scenario="5a5o", episodes=200)
        attempt = backend.claim(run["id"])
        backend.report(run["id"], attempt, range(60), {59: frames})
        api = Api(backend.url, ADMIN_TOKEN)
        server = LocalViserServer(
            host="127.0.0.1", port=0, label=f"swarmdeck · run {run['id']}", verbose=False
        )
        viewer = Viewer(api, server, api.run(run["id"]))
        viewer.toggle_play()  # pause
        viewer.show_episode(59, frame=24)
        loop, stop = asyncio.new_event_loop(), asyncio.Event()
        following = threading.Thread(target=loop.run_until_complete, args=(viewer.serve(stop),))
        following.start()
        try:
            screenshot(f"http://127.0.0.1:{server.get_port()}", out, settle_s=3.0)
        finally:
            loop.call_soon_threadsafe(stop.set)
            following.join(timeout=10)
            loop.close()
            server.stop()
            api.close()
    print(f"wrote {out}")


if __name__ == "__main__":
    _documentation_shot(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img/viewer.png"))
