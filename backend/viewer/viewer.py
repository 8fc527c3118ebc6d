"""The viewer: one run's battlefield, its playback controls and curves, following it live.

State lives here and nowhere else: the run, the stored episode numbers, a small cache of
parsed episodes, the episode and frame on screen, play/pause and speed. Three kinds of caller
change it, all under one lock: viser's GUI callbacks (its thread pool), the playback ticker
and the live stream (both on the asyncio loop that :meth:`Viewer.serve` runs).

Live: the backend pushes a whole episode's frames when the worker finishes recording it. With
"Follow live" on, each new episode is shown and played at once; moving the episode slider
turns following off. A (re)connect or a ``dropped`` note refetches the curves and the episode
list, so nothing missed while away stays missing.
"""

import asyncio
import bisect
import contextlib
import threading
import traceback
from collections import OrderedDict
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import viser
import websockets.exceptions

from backend.viewer.api import Api, ApiError
from backend.viewer.curves import MAX_POINTS, Curves
from backend.viewer.frames import Episode, FrameError, Geometry
from backend.viewer.scene import LAYERS, Battlefield

BASE_FPS = 20.0  # frames per second at 1x: 100 steps (the default episode) in 5 s
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
CACHE_EPISODES = 16  # parsed episodes kept in memory (one is ~10 UAVs x 1,000 steps)
T = TypeVar("T")


def set_value(handle: viser.GuiInputHandle[T], value: T) -> None:
    """``handle.value = value``: viser 1.1.1 declares the setter away from its getter, so
    mypy sees the property as read-only; the assignment itself is viser's public API."""
    handle.value = value  # type: ignore[misc]


def run_label(run: dict[str, Any]) -> str:
    """How a run reads in the selector (without its status, which changes)."""
    return f"#{run['id']} · {run['algo']} · {run['scenario']} · seed {run['seed']}"


class Viewer:
    """Everything ``swarmdeck view`` shows, for one run at a time."""

    def __init__(self, api: Api, server: viser.ViserServer, run: dict[str, Any]) -> None:
        self.api = api
        self.server = server
        self.lock = threading.RLock()
        self.run = run
        self.episodes: list[int] = []  # every stored episode number, ascending
        self.cache: OrderedDict[int, Episode] = OrderedDict()
        self.episode: Episode | None = None
        self.frame = 0
        self.playing = True
        self.speed = 1.0
        self.follow = True
        self.live_note = "connecting…"
        self._quiet = 0  # > 0 while the viewer itself sets a GUI value
        self._run_ids: dict[str, int] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._switched: asyncio.Event | None = None
        self.battlefield = Battlefield(server.scene)
        self._build_gui()
        self.load(run)

    @property
    def run_id(self) -> int:
        return int(self.run["id"])

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="medium", show_share_button=False, show_logo=False)
        self.header = gui.add_markdown("")
        label = run_label(self.run)
        self._run_ids = {label: self.run_id}
        self.run_select = gui.add_dropdown("Run", [label], initial_value=label)
        self.refresh_button = gui.add_button("Refresh runs", icon=viser.Icon.REFRESH)
        with gui.add_folder("Playback"):
            self.follow_box = gui.add_checkbox(
                "Follow live", True, hint="Show each new episode as the worker reports it"
            )
            self.episode_slider = gui.add_slider(
                "Episode", 0, 0, 1, 0, hint="Stored episodes, oldest to newest"
            )
            self.frame_slider = gui.add_slider("Step", 0, 0, 1, 0)
            self.play_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.speed_select = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self.episode_text = gui.add_markdown("")
        with gui.add_folder("Curves"):
            self.curves = Curves(gui)
        with gui.add_folder("Layers", expand_by_default=False):
            self.layer_boxes = {
                layer: gui.add_checkbox(layer.replace("_", " ").capitalize(), True)
                for layer in LAYERS
            }
        self.run_select.on_update(self._guarded(self._on_run_selected))
        self.refresh_button.on_click(lambda _: self.refresh_runs())
        self.follow_box.on_update(self._guarded(self._on_follow))
        self.episode_slider.on_update(self._guarded(self._on_episode_slider))
        self.frame_slider.on_update(self._guarded(self._on_frame_slider))
        self.play_button.on_click(lambda _: self.toggle_play())
        self.speed_select.on_update(self._guarded(self._on_speed))
        for layer, box in self.layer_boxes.items():
            box.on_update(self._guarded(self._layer_toggle(layer)))
        h = Geometry.of_run(self.run).arena_half_size
        camera = self.server.initial_camera
        camera.position = (0.0, -0.15 * h, 2.1 * h)  # nearly top-down, the arena filling it
        camera.look_at = (0.0, 0.0, 0.0)
        camera.up = (0.0, 0.0, 1.0)

    def _guarded(self, handler: Callable[[Any], None]) -> Callable[[viser.GuiEvent[Any]], None]:
        """A GUI callback that ignores the values the viewer sets itself."""

        def callback(event: viser.GuiEvent[Any]) -> None:
            with self.lock:
                if self._quiet:
                    return
                handler(event.target.value)

        return callback

    @contextlib.contextmanager
    def _setting(self) -> Iterator[None]:
        with self.lock:
            self._quiet += 1
            try:
                yield
            finally:
                self._quiet -= 1

    def _layer_toggle(self, layer: str) -> Callable[[Any], None]:
        return lambda visible: self.battlefield.set_layer(layer, bool(visible))

    def _on_run_selected(self, label: str) -> None:
        run_id = self._run_ids.get(label)
        if run_id is not None and run_id != self.run_id:
            self.switch(run_id)

    def _on_follow(self, follow: bool) -> None:
        self.follow = bool(follow)
        if (
            self.follow
            and self.episodes
            and (self.episode is None or self.episode.number != self.episodes[-1])
        ):
            self.show_episode(self.episodes[-1])

    def _on_episode_slider(self, index: int) -> None:
        if not self.episodes:
            return
        self._set_follow(False)
        self.show_episode(self.episodes[min(max(int(index), 0), len(self.episodes) - 1)])

    def _on_frame_slider(self, frame: int) -> None:
        self.frame = int(frame)
        self._render()

    def _on_speed(self, label: str) -> None:
        self.speed = float(label.rstrip("x"))

    def _set_follow(self, follow: bool) -> None:
        self.follow = follow
        with self._setting():
            set_value(self.follow_box, follow)

    def _update_header(self) -> None:
        run = self.run
        self.header.content = (
            f"**swarmdeck run {run['id']}** · {run['algo']} · {run['scenario']} · seed "
            f"{run['seed']}  \n{run['status']} · {run['episodes_done']}/{run['total_episodes']} "
            f"episodes · live: {self.live_note}"
        )

    def _update_episode_text(self) -> None:
        if self.episode is None:
            self.episode_text.content = (
                "No episode recorded yet: the worker records environment 0 every "
                "`trajectory_every` episodes."
            )
            return
        self.episode_text.content = (
            f"episode **{self.episode.number}** ({len(self.episodes)} stored) · step "
            f"{int(self.episode.t[self.frame])} · frame {self.frame + 1}/{self.episode.length}"
        )

    # ------------------------------------------------------------------ runs
    def load(self, run: dict[str, Any]) -> None:
        """Show ``run`` from scratch: its geometry, curves and newest stored episode."""
        run_id = int(run["id"])
        geometry = Geometry.of_run(run)
        series = self.api.metrics(run_id, self.curves.names, MAX_POINTS)
        stored = self.api.trajectories(run_id, last=1)
        with self.lock:
            self.run = run
            self.cache.clear()
            self.episodes = []
            self.episode, self.frame = None, 0
            self.battlefield.configure(geometry)
            self.curves.replace(series)
            self._merge_stored(stored)
            self._update_header()
            if self.episodes:
                self.playing = True
                self.show_episode(self.episodes[-1])
            else:
                self.battlefield.clear()
                self._update_episode_text()
            self._sync_play_button()
        self.refresh_runs()

    def switch(self, run_id: int) -> None:
        """Show another run (the selector); on failure keep the current one and say why."""
        try:
            self.load(self.api.run(run_id))
        except (ApiError, FrameError) as error:
            with self.lock:
                self.live_note = f"could not open run {run_id}: {error}"
                self._update_header()
                with self._setting():
                    set_value(self.run_select, run_label(self.run))
            return
        if self._loop is not None and self._switched is not None:
            self._loop.call_soon_threadsafe(self._switched.set)

    def refresh_runs(self) -> None:
        """Fill the run selector with the newest runs this token may see."""
        try:
            runs = self.api.runs(limit=100)
        except ApiError as error:
            runs = []
            with self.lock:
                self.live_note = f"could not list runs: {error}"
        with self.lock:
            if all(int(r["id"]) != self.run_id for r in runs):
                runs = [self.run, *runs]
            labels = [run_label(r) for r in runs]
            self._run_ids = {run_label(r): int(r["id"]) for r in runs}
            with self._setting():
                self.run_select.options = labels
                set_value(self.run_select, run_label(self.run))

    # ------------------------------------------------------------------ episodes
    def _merge_stored(self, stored: dict[str, Any]) -> None:
        """Take a ``/trajectories`` answer: the episode list and any frames it carries."""
        self.episodes = sorted({*self.episodes, *(int(e) for e in stored.get("episodes", []))})
        for trajectory in stored.get("trajectories", []):
            self._remember(Episode.of_frames(int(trajectory["episode"]), trajectory["frames"]))
        self._sync_episode_slider()

    def _remember(self, episode: Episode) -> None:
        self.cache[episode.number] = episode
        self.cache.move_to_end(episode.number)
        while len(self.cache) > CACHE_EPISODES:
            self.cache.popitem(last=False)
        if episode.number not in self.episodes:
            bisect.insort(self.episodes, episode.number)
            self._sync_episode_slider()

    def _sync_episode_slider(self) -> None:
        with self._setting():
            self.episode_slider.max = max(len(self.episodes) - 1, 0)
            self.episode_slider.disabled = len(self.episodes) < 2

    def _fetch(self, number: int) -> Episode | None:
        if number in self.cache:
            self.cache.move_to_end(number)
            return self.cache[number]
        try:
            stored = self.api.trajectories(self.run_id, episode=number)
            self._merge_stored(stored)
        except (ApiError, FrameError) as error:
            self.live_note = f"could not load episode {number}: {error}"
            self._update_header()
            return None
        return self.cache.get(number)

    def show_episode(self, number: int, frame: int = 0) -> None:
        """Put episode ``number`` on screen at ``frame`` (fetched if not cached)."""
        with self.lock:
            episode = self._fetch(number)
            if episode is None:
                return
            self.episode = episode
            self.frame = min(max(frame, 0), episode.length - 1)
            with self._setting():
                set_value(self.frame_slider, 0)
                self.frame_slider.max = max(episode.length - 1, 0)
                set_value(self.episode_slider, bisect.bisect_left(self.episodes, number))
            self._render()

    def _render(self) -> None:
        if self.episode is None:
            return
        self.battlefield.show(self.episode, self.frame)
        with self._setting():
            set_value(self.frame_slider, self.frame)
        self._update_episode_text()

    # ------------------------------------------------------------------ playback
    def toggle_play(self) -> None:
        with self.lock:
            self.playing = not self.playing
            at_end = self.episode is not None and self.frame >= self.episode.length - 1
            if self.playing and at_end:
                self.frame = 0
                self._render()
            self._sync_play_button()

    def _sync_play_button(self) -> None:
        self.play_button.label = "Pause" if self.playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if self.playing else viser.Icon.PLAYER_PLAY

    def step(self) -> None:
        """Advance playback one frame; at the end, wait (following) or stop. Skips the tick
        when a GUI callback holds the lock (it may be fetching an episode)."""
        if not self.lock.acquire(blocking=False):
            return
        try:
            if not self.playing or self.episode is None:
                return
            if self.frame < self.episode.length - 1:
                self.frame += 1
                self._render()
            elif not self.follow:
                self.playing = False
                self._sync_play_button()
        finally:
            self.lock.release()

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(1.0 / (BASE_FPS * self.speed))
            self.step()

    # ------------------------------------------------------------------ live
    def _on_points(self, message: dict[str, Any]) -> bool:
        """Returns whether the curves want a refetch."""
        self.curves.extend(message.get("points", []))
        if "episodes_done" in message:
            self.run = {**self.run, "episodes_done": message["episodes_done"]}
            self._update_header()
        return self.curves.needs_refetch

    def _on_frames(self, episode: Episode) -> None:
        self._remember(episode)
        if self.follow:
            self.playing = True
            self._sync_play_button()
            self.show_episode(episode.number)

    def resync(self, run_id: int) -> None:
        """Refetch what the live stream may have missed: the curves and the episode list."""
        try:
            series = self.api.metrics(run_id, self.curves.names, MAX_POINTS)
            stored = self.api.trajectories(run_id, last=1)
            run = self.api.run(run_id)
        except (ApiError, FrameError) as error:
            with self.lock:
                self.live_note = f"refetch failed: {error}"
                self._update_header()
            return
        with self.lock:
            if run_id != self.run_id:
                return
            self.run = run
            self.curves.replace(series)
            newest = self.episodes[-1] if self.episodes else None
            self._merge_stored(stored)
            if self.episodes and self.episodes[-1] != newest and self.follow:
                self.show_episode(self.episodes[-1])
            self._update_header()

    def handle_live(self, run_id: int, message: dict[str, Any]) -> None:
        """One live message of run ``run_id`` (called off the event loop: it may fetch)."""
        kind = message.get("type")
        refetch = kind == "hello" or bool(message.get("dropped"))
        episode = None
        if kind == "frames":
            try:
                episode = Episode.of_frames(int(message["episode"]), message.get("frames", []))
            except (FrameError, KeyError, TypeError, ValueError) as error:
                with self.lock:
                    self.live_note = f"episode {message.get('episode')} unreadable: {error}"
                    self._update_header()
        with self.lock:
            if run_id != self.run_id:
                return  # a late message of the run shown before a switch
            if kind == "hello":
                self.live_note = "connected"
            if kind in ("hello", "status"):
                self.run = {**self.run, **message.get("run", {})}
                self._update_header()
            elif kind == "points":
                refetch = self._on_points(message) or refetch
            elif episode is not None:
                self._on_frames(episode)
        if refetch:
            self.resync(run_id)

    async def _stream(self, run_id: int) -> None:
        """Follow one run's live stream for ever, reconnecting with backoff."""
        delay = 0.5
        while True:
            try:
                async for message in self.api.live(run_id):
                    delay = 0.5
                    await asyncio.to_thread(self.handle_live, run_id, message)
                reason = "the server closed the stream"
            except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as error:
                reason = f"{error.__class__.__name__}: {error}"
            except Exception as error:  # a bad message must not end following the run
                traceback.print_exc()
                reason = f"{error.__class__.__name__}: {error}"
            with self.lock:
                self.live_note = f"lost ({reason}); reconnecting in {delay:.1f} s"
                self._update_header()
            await asyncio.sleep(delay)
            delay = min(2 * delay, 10.0)

    async def _follow(self) -> None:
        """Stream the shown run; start over on the new run when the selector switches."""
        assert self._switched is not None
        while True:
            tasks = (
                asyncio.create_task(self._stream(self.run_id)),
                asyncio.create_task(self._switched.wait()),
            )
            try:
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:  # a switch, or this task cancelled: end both
                for task in tasks:
                    task.cancel()
                for task in tasks:
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
            self._switched.clear()

    async def serve(self, stop: asyncio.Event) -> None:
        """Play and follow live until ``stop`` is set."""
        self._loop = asyncio.get_running_loop()
        self._switched = asyncio.Event()
        tasks = [asyncio.create_task(self._tick()), asyncio.create_task(self._follow())]
        try:
            await stop.wait()
        finally:
            for task in tasks:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(asyncio.CancelledError):
                    await task
