"""The battlefield's nodes, drawn in-process on a real viser server (no browser)."""

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser

from backend.viewer.frames import Episode, Geometry
from backend.viewer.scene import CHUNK, Battlefield, heading_quaternions
from tests.viewer.conftest import fake_episode


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def battlefield(server: viser.ViserServer) -> Battlefield:
    field = Battlefield(server.scene)
    field.configure(Geometry())
    return field


def positions(handle: viser.SceneNodeHandle) -> np.ndarray:
    assert isinstance(handle, viser.BatchedMeshHandle)
    return np.asarray(handle.batched_positions)


def test_a_frame_puts_every_entity_where_the_frame_says(battlefield: Battlefield) -> None:
    frames = fake_episode(n_uavs=4, n_targets=3, n_threats=2, steps=20)
    episode = Episode.of_frames(7, frames)
    battlefield.show(episode, 12)
    nodes = battlefield.nodes
    assert set(nodes) == {
        "arena",
        "grid",
        "threat_zones",
        "warning_rings",
        "sensing_ranges",
        "targets",
        "fuzzy_targets",
        "assignments",
        "uavs",
    }
    frame = frames[12]
    assert np.allclose(positions(nodes["threat_zones"])[:, :2], frame["threat_pos"])
    assert np.allclose(positions(nodes["warning_rings"])[:, :2], frame["threat_pos"])
    assert np.allclose(positions(nodes["sensing_ranges"])[:, :2], frame["uav_pos"])
    assert np.allclose(positions(nodes["targets"])[:, :2], frame["target_pos"])
    uavs = nodes["uavs"]
    assert isinstance(uavs, viser.BatchedMeshHandle)
    assert np.allclose(uavs.batched_positions[:, :2], frame["uav_pos"])
    assert np.allclose(uavs.batched_wxyzs, heading_quaternions(np.asarray(frame["uav_heading"])))
    assignments = nodes["assignments"]
    assert isinstance(assignments, viser.LineSegmentsHandle)
    goals = np.asarray(frame["fuzzy_target_pos"])[frame["assignment"]]
    assert np.allclose(assignments.points[:, 1, :2], goals)
    assert all(handle.visible for handle in nodes.values())


def test_captured_targets_fade(battlefield: Battlefield) -> None:
    frames = fake_episode(n_uavs=3, n_targets=3, n_threats=0, steps=60)
    last = frames[-1]
    assert not all(last["target_alive"]), "the fake episode should capture a target"
    battlefield.show(Episode.of_frames(0, frames), len(frames) - 1)
    targets = battlefield.nodes["targets"]
    assert isinstance(targets, viser.BatchedMeshHandle)
    assert targets.batched_opacities is not None
    assert list(targets.batched_opacities < 1.0) == [not alive for alive in last["target_alive"]]
    assert "threat_zones" not in battlefield.nodes  # no threat zone in the run: no node


def test_a_heading_turns_the_dart_about_z() -> None:
    quaternion = heading_quaternions(np.asarray([math.pi / 2]))[0]
    w, x, y, z = (float(v) for v in quaternion)
    # Rotate +x by the quaternion: it must point along +y.
    rotated_x = 1 - 2 * (y * y + z * z)
    rotated_y = 2 * (x * y + w * z)
    assert (rotated_x, rotated_y) == pytest.approx((0.0, 1.0), abs=1e-6)


def test_trajectories_fill_chunk_by_chunk(battlefield: Battlefield) -> None:
    steps = 2 * CHUNK + 10
    episode = Episode.of_frames(1, fake_episode(n_uavs=2, steps=steps))
    battlefield.show(episode, 0)
    chunks = battlefield.trajectory_chunks
    assert len(chunks) == math.ceil((steps - 1) / CHUNK)
    assert not any(chunk.visible for chunk in chunks)  # nothing flown yet

    index = CHUNK + 5
    battlefield.show(episode, index)
    assert [chunk.visible for chunk in chunks] == [True, True, False]
    second = chunks[1].points.reshape(CHUNK, 2, 2, 3)
    flown = np.linalg.norm(second[:, :, 1] - second[:, :, 0], axis=-1) > 1e-7
    assert flown[:5].all()
    assert not flown[5:].any()
    # The unflown segments sit under the UAVs, where they are now.
    assert np.allclose(second[5:, :, 0, :2], episode.uav_pos[index], atol=1e-6)
    # The first chunk holds the first CHUNK steps of each UAV's path.
    first = chunks[0].points.reshape(CHUNK, 2, 2, 3)
    assert np.allclose(first[:, :, 0, :2], episode.uav_pos[:CHUNK], atol=1e-6)
    assert np.allclose(first[:, :, 1, :2], episode.uav_pos[1 : CHUNK + 1], atol=1e-6)

    battlefield.show(episode, 3)  # scrubbing back hides what is not flown yet
    assert [chunk.visible for chunk in chunks] == [True, False, False]


def test_layers_and_clear_hide_nodes(battlefield: Battlefield) -> None:
    episode = Episode.of_frames(1, fake_episode(steps=30))
    battlefield.show(episode, 20)
    battlefield.set_layer("sensing_ranges", False)
    battlefield.set_layer("fuzzy_targets", False)
    battlefield.set_layer("trajectories", False)
    nodes = battlefield.nodes
    assert not nodes["sensing_ranges"].visible
    assert not nodes["fuzzy_targets"].visible
    assert not nodes["assignments"].visible
    assert not any(chunk.visible for chunk in battlefield.trajectory_chunks)
    battlefield.show(episode, 25)  # a new frame keeps the layers hidden
    assert not nodes["sensing_ranges"].visible
    assert nodes["uavs"].visible
    battlefield.set_layer("trajectories", True)
    assert battlefield.trajectory_chunks[0].visible
    with pytest.raises(KeyError, match="unknown layer"):
        battlefield.set_layer("clouds", True)
    battlefield.clear()
    visible = {key for key, handle in nodes.items() if handle.visible}
    assert visible == {"arena", "grid"}


def test_a_run_with_other_counts_rebuilds_its_nodes(battlefield: Battlefield) -> None:
    battlefield.show(Episode.of_frames(1, fake_episode(n_uavs=3, steps=10)), 5)
    battlefield.show(Episode.of_frames(2, fake_episode(n_uavs=6, n_targets=6, steps=10)), 5)
    assert positions(battlefield.nodes["uavs"]).shape == (6, 3)
    assert battlefield.trajectory_chunks[0].points.shape == (CHUNK * 6, 2, 3)


def test_ten_uavs_for_a_thousand_steps_play_fast(battlefield: Battlefield) -> None:
    """Batched nodes: a frame of 10 UAVs x 1,000 steps costs about a millisecond here."""
    episode = Episode.of_frames(0, fake_episode(n_uavs=10, n_targets=10, n_threats=5, steps=1000))
    started = time.perf_counter()
    for index in range(episode.length):
        battlefield.show(episode, index)
    per_frame = (time.perf_counter() - started) / episode.length
    assert per_frame < 0.02, f"{per_frame * 1e3:.1f} ms per frame"  # 50 fps, with margin
    assert len(battlefield.trajectory_chunks) == math.ceil(999 / CHUNK)
    assert len(battlefield.nodes) == 9  # one node per kind, whatever the count
