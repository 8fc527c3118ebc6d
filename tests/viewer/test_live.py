"""The real ``swarmdeck view`` process against a real backend, seen by a viser client.

The test is the worker: it claims the run and reports points and episodes' frames; the viewer
draws them and follows the live stream; a client speaking viser's protocol mirrors the scene.
"""

import math
import time
from typing import Any

import httpx
import numpy as np
import pytest

from tests.viewer.conftest import ADMIN_TOKEN, Backend, fake_episode, running_viewer
from tests.viewer.viser_client import SceneMirror

pytestmark = pytest.mark.timeout(180)

ENTITY_NODES = (
    "threat_zones",
    "warning_rings",
    "sensing_ranges",
    "targets",
    "fuzzy_targets",
    "assignments",
    "uavs",
)


def listening_address(port: int) -> set[str]:
    """The local addresses a TCP socket of this port listens on (Linux /proc/net/tcp*)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as lines:
            for line in list(lines)[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.rsplit(":", 1)
                if int(hex_port, 16) == port and state == "0A":  # LISTEN
                    found.add(address)
    return found


def uav_frame(props: dict[str, Any], frames: list[dict[str, Any]]) -> int | None:
    """Which frame the UAV node shows, or None if its positions match no frame."""
    shown = props["batched_positions"].reshape(-1, 3)[:, :2]
    for index, frame in enumerate(frames):
        if np.allclose(shown, frame["uav_pos"], atol=1e-5):
            return index
    return None


def chart_points(scene: SceneMirror, title: str) -> int:
    data = scene.gui_by_label(title)["props"]["data"]
    return len(data[0])


def test_the_viewer_draws_a_run_and_follows_it_live(backend: Backend) -> None:
    run = backend.create_run()
    attempt = backend.claim(run["id"])
    first = fake_episode(n_uavs=3, n_targets=3, n_threats=2, steps=50, seed=1)
    backend.report(run["id"], attempt, range(10), {0: first})
    with running_viewer(backend, run["id"]) as url, SceneMirror(url) as scene:
        port = int(url.rsplit(":", 1)[1])
        assert listening_address(port) == {"0100007F"}  # 127.0.0.1 only

        expected = [f"/battlefield/{name}" for name in ENTITY_NODES]
        scene.wait_for(
            lambda s: all(n in s.nodes for n in expected) and "/battlefield/arena" in s.nodes,
            what="the battlefield's nodes",
        )
        # Threat zones where the episode put them; rings from the run's radii (3a2o defaults).
        threats = scene.props("/battlefield/threat_zones")["batched_positions"].reshape(-1, 3)
        assert np.allclose(threats[:, :2], first[0]["threat_pos"], atol=1e-5)
        rim = scene.props("/battlefield/warning_rings")["vertices"].reshape(-1, 3)
        radii = np.hypot(rim[:, 0], rim[:, 1])
        assert radii.min() == pytest.approx(0.09, abs=1e-4)
        assert radii.max() == pytest.approx(0.09 + 0.05, abs=1e-4)
        sensing = scene.props("/battlefield/sensing_ranges")
        assert sensing["batched_positions"].size == 3 * 3  # one ring per UAV
        rim = sensing["vertices"].reshape(-1, 3)
        assert np.hypot(rim[:, 0], rim[:, 1]).max() == pytest.approx(0.4, abs=1e-4)
        assert scene.props("/battlefield/targets")["batched_positions"].size == 3 * 3

        # UAVs: each at one frame's positions and turned to that frame's headings; playback
        # moves them on (the viewer plays the newest episode as it opens).
        def consistent(s: SceneMirror) -> bool:
            uavs = s.nodes["/battlefield/uavs"]["props"]
            index = uav_frame(uavs, first)
            if index is None or index < 5:
                return False
            wxyz = uavs["batched_wxyzs"].reshape(-1, 4)
            heading = np.asarray(first[index]["uav_heading"])
            expected = np.stack(
                [np.cos(heading / 2), 0 * heading, 0 * heading, np.sin(heading / 2)], axis=1
            )
            return bool(np.allclose(wxyz, expected, atol=1e-4))

        scene.wait_for(consistent, what="UAVs at a frame with its headings, playing on")

        # Trajectories: line segments along the UAVs' recorded paths so far.
        path = np.asarray([f["uav_pos"] for f in first]).reshape(-1, 2)

        def flown(s: SceneMirror) -> np.ndarray:
            points = s.nodes["/battlefield/trajectories/000"]["props"]["points"]
            segments: np.ndarray = points.reshape(-1, 2, 3)
            moved: np.ndarray = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1) > 1e-6
            return np.asarray(segments[moved])

        scene.wait_for(
            lambda s: "/battlefield/trajectories/000" in s.nodes and len(flown(s)) >= 3 * 5,
            what="five steps of trajectory per UAV",
        )
        starts = flown(scene)[:, 0, :2]
        assert all(np.min(np.linalg.norm(path - start, axis=1)) < 1e-5 for start in starts)

        # Curves: the stored points.
        scene.wait_for(lambda s: chart_points(s, "Global reward") == 10, what="reward curve")
        assert chart_points(scene, "TEC (threat-zone collisions)") == 10

        # Live: a new episode and new points arrive through the backend's stream.
        updates_before = scene.nodes["/battlefield/threat_zones"]["updates"]
        second = fake_episode(n_uavs=3, n_targets=3, n_threats=2, steps=30, seed=2)
        backend.report(run["id"], attempt, range(10, 25), {10: second})
        scene.wait_for(
            lambda s: np.allclose(
                s.nodes["/battlefield/threat_zones"]["props"]["batched_positions"].reshape(-1, 3)[
                    :, :2
                ],
                second[0]["threat_pos"],
                atol=1e-5,
            ),
            what="the live episode's threat zones",
        )
        assert scene.nodes["/battlefield/threat_zones"]["updates"] > updates_before
        scene.wait_for(
            lambda s: uav_frame(s.nodes["/battlefield/uavs"]["props"], second) is not None,
            what="UAVs of the live episode",
        )
        scene.wait_for(lambda s: chart_points(s, "Global reward") == 25, what="live points")
        reward = scene.gui_by_label("Global reward")["props"]["data"]
        assert reward[1][-1] == pytest.approx(-5.0 + 0.5 * 24)


def test_a_run_with_more_uavs_keeps_one_node_per_kind(backend: Backend) -> None:
    """10 UAVs: still one batched node per entity kind, and 2 trajectory chunks for 100 steps."""
    run = backend.create_run()
    attempt = backend.claim(run["id"])
    frames = fake_episode(n_uavs=10, n_targets=10, n_threats=5, steps=100, seed=3)
    backend.report(run["id"], attempt, range(3), {0: frames})
    with running_viewer(backend, run["id"]) as url, SceneMirror(url) as scene:
        scene.wait_for(
            lambda s: "/battlefield/trajectories/001" in s.nodes, what="two trajectory chunks"
        )
        battlefield = [  # leaving out the frames viser adds as the nodes' parents
            name
            for name, node in scene.nodes.items()
            if name.startswith("/battlefield/") and node["type"] != "FrameMessage"
        ]
        chunks = [n for n in battlefield if n.startswith("/battlefield/trajectories/")]
        assert len(chunks) == math.ceil(99 / 64)
        assert len(battlefield) - len(chunks) == len(ENTITY_NODES) + 2  # + arena, grid
        assert scene.props("/battlefield/uavs")["batched_positions"].size == 10 * 3
        assert scene.props("/battlefield/threat_zones")["batched_positions"].size == 5 * 3


def test_the_dashboard_links_to_a_running_viewer(backend: Backend) -> None:
    run = backend.create_run()
    admin = {"Authorization": f"Bearer {ADMIN_TOKEN}"}

    def viewer_url() -> Any:
        detail = httpx.get(f"{backend.url}/api/runs/{run['id']}", headers=admin).json()
        return detail["viewer_url"]

    assert viewer_url() is None
    with running_viewer(backend, run["id"]) as url:
        deadline = time.monotonic() + 20
        while viewer_url() != url and time.monotonic() < deadline:
            time.sleep(0.2)
        assert viewer_url() == url
    assert viewer_url() is None  # withdrawn when the viewer stopped
