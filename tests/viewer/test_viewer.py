"""The viewer's playback and live logic, in-process, on a stand-in for the API."""

from collections.abc import Iterator, Sequence
from typing import Any

import pytest
import viser

from backend.viewer.api import Api, NotFoundError
from backend.viewer.viewer import Viewer
from tests.viewer.conftest import fake_episode


def run_out(run_id: int, **fields: Any) -> dict[str, Any]:
    return {
        "id": run_id,
        "algo": "cmd-maddpg",
        "scenario": "3a2o",
        "seed": 0,
        "status": "running",
        "episodes_done": 0,
        "total_episodes": 30,
        "resolved_config": {"env": {"arena_half_size": 1.0}},
        **fields,
    }


class StoredApi(Api):
    """Answers from dicts, as the backend would, and counts what is asked."""

    def __init__(self) -> None:
        self.base_url = "http://stand-in"
        self.runs_by_id = {1: run_out(1), 2: run_out(2, algo="maddpg")}
        self.frames: dict[int, dict[int, list[dict[str, Any]]]] = {
            1: {0: fake_episode(steps=10, seed=0), 5: fake_episode(steps=12, seed=5)},
            2: {},
        }
        self.series = {"reward": {"step": [0, 1], "value": [1.0, None], "points": 2}}
        self.calls: list[str] = []

    def close(self) -> None:
        pass

    def run(self, run_id: int) -> dict[str, Any]:
        self.calls.append(f"run {run_id}")
        if run_id not in self.runs_by_id:
            raise NotFoundError(f"run {run_id} does not exist")
        return self.runs_by_id[run_id]

    def runs(self, limit: int = 100) -> list[dict[str, Any]]:
        return list(self.runs_by_id.values())[:limit]

    def metrics(self, run_id: int, series: Sequence[str], max_points: int = 2000) -> dict[str, Any]:
        self.calls.append(f"metrics {run_id}")
        return dict(self.series)

    def trajectories(
        self, run_id: int, *, episode: int | None = None, last: int | None = None
    ) -> dict[str, Any]:
        self.calls.append(f"trajectories {run_id} {episode} {last}")
        stored = self.frames[run_id]
        numbers = sorted(stored)
        chosen = [episode] if episode is not None else numbers[-(last or 1) :]
        return {
            "run_id": run_id,
            "episodes": numbers,
            "trajectories": [{"episode": e, "attempt": 1, "frames": stored[e]} for e in chosen],
        }


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def api() -> StoredApi:
    return StoredApi()


@pytest.fixture
def viewer(api: StoredApi, server: viser.ViserServer) -> Viewer:
    return Viewer(api, server, api.run(1))


def test_it_opens_on_the_newest_episode_and_plays_it(viewer: Viewer) -> None:
    assert viewer.episodes == [0, 5]
    assert viewer.episode is not None
    assert viewer.episode.number == 5
    assert viewer.playing
    assert viewer.frame == 0
    assert viewer.curves.points["reward"].values == [1.0]  # the null left out
    for _ in range(3):
        viewer.step()
    assert viewer.frame == 3
    assert viewer.frame_slider.value == 3
    assert "episode **5**" in viewer.episode_text.content


def test_playback_stops_at_the_end_unless_following(viewer: Viewer) -> None:
    assert viewer.episode is not None
    viewer.follow = False
    for _ in range(viewer.episode.length + 2):
        viewer.step()
    assert viewer.frame == viewer.episode.length - 1
    assert not viewer.playing
    assert viewer.play_button.label == "Play"
    viewer.toggle_play()  # play again from the start
    assert viewer.playing
    assert viewer.frame == 0


def test_choosing_an_older_episode_stops_following(viewer: Viewer, api: StoredApi) -> None:
    viewer._on_episode_slider(0)  # what moving the slider does
    assert viewer.episode is not None
    assert viewer.episode.number == 0
    assert not viewer.follow
    assert viewer.follow_box.value is False
    new = {"type": "frames", "run_id": 1, "episode": 9, "frames": fake_episode(steps=8, seed=9)}
    viewer.handle_live(1, new)
    assert viewer.episodes == [0, 5, 9]
    assert viewer.episode.number == 0  # not following: stays put
    viewer._on_follow(True)  # following again jumps to the newest
    assert viewer.episode is not None
    assert viewer.episode.number == 9


def test_live_frames_are_shown_at_once_when_following(viewer: Viewer) -> None:
    frames = fake_episode(n_uavs=5, n_targets=5, steps=8, seed=11)
    viewer.handle_live(1, {"type": "frames", "run_id": 1, "episode": 20, "frames": frames})
    assert viewer.episode is not None
    assert viewer.episode.number == 20
    assert viewer.frame == 0
    assert viewer.playing
    assert viewer.battlefield.nodes["uavs"] is not None
    assert viewer.episode_slider.max == 2
    assert viewer.episode_slider.value == 2


def test_live_points_grow_the_curves_and_a_gap_refetches(viewer: Viewer, api: StoredApi) -> None:
    points = [{"step": 2, "values": {"reward": 3.0, "tec": 1.0}}]
    viewer.handle_live(1, {"type": "points", "run_id": 1, "points": points, "episodes_done": 3})
    assert viewer.curves.points["reward"].values == [1.0, 3.0]
    assert viewer.curves.points["tec"].values == [1.0]
    assert viewer.run["episodes_done"] == 3
    assert "3/30 episodes" in viewer.header.content
    api.calls.clear()
    viewer.handle_live(1, {"type": "points", "run_id": 1, "points": [], "dropped": 12})
    assert "metrics 1" in api.calls
    assert "trajectories 1 None 1" in api.calls


def test_a_message_of_the_previous_run_is_ignored(viewer: Viewer) -> None:
    viewer.switch(2)
    assert viewer.run_id == 2
    assert viewer.episode is None
    assert viewer.episodes == []
    late = {"type": "frames", "run_id": 1, "episode": 30, "frames": fake_episode(steps=4)}
    viewer.handle_live(1, late)
    assert viewer.episodes == []
    assert "No episode recorded yet" in viewer.episode_text.content


def test_a_run_that_vanished_keeps_the_current_one(viewer: Viewer) -> None:
    viewer.switch(404)
    assert viewer.run_id == 1
    assert "could not open run 404" in viewer.header.content
    assert viewer.run_select.value.startswith("#1 ")


def test_an_unreadable_live_episode_is_reported_not_fatal(viewer: Viewer) -> None:
    viewer.handle_live(1, {"type": "frames", "run_id": 1, "episode": 3, "frames": [{"t": 0}]})
    assert "episode 3 unreadable" in viewer.header.content
    assert viewer.episodes == [0, 5]


def test_status_messages_update_the_header(viewer: Viewer) -> None:
    viewer.handle_live(1, {"type": "status", "run": {**run_out(1), "status": "succeeded"}})
    assert viewer.run["status"] == "succeeded"
    assert "succeeded" in viewer.header.content
