"""Frames from the API to arrays, and the geometry from a run's resolved config."""

from typing import Any

import numpy as np
import pytest

from backend.viewer.frames import Episode, FrameError, Geometry
from tests.viewer.conftest import fake_episode


def test_an_episode_stacks_its_frames_along_time() -> None:
    frames = fake_episode(n_uavs=4, n_targets=2, n_threats=3, steps=25)
    episode = Episode.of_frames(12, frames)
    assert (episode.number, episode.length) == (12, 25)
    assert (episode.n_uavs, episode.n_targets, episode.n_threats) == (4, 2, 3)
    assert episode.uav_pos.shape == (25, 4, 2)
    assert episode.uav_heading.shape == (25, 4)
    assert episode.target_alive.shape == (25, 2)
    assert episode.assignment.shape == (25, 4)
    assert episode.t.tolist() == list(range(25))
    assert np.allclose(episode.uav_pos[3], frames[3]["uav_pos"])


def test_an_episode_without_threat_zones_keeps_its_shape() -> None:
    episode = Episode.of_frames(0, fake_episode(n_threats=0, steps=5))
    assert episode.threat_pos.shape == (5, 0, 2)


def broken(change: dict[str, Any], drop: str | None = None) -> list[dict[str, Any]]:
    frames = fake_episode(steps=3)
    frames[1] = {**frames[1], **change}
    if drop:
        del frames[1][drop]
    return frames


@pytest.mark.parametrize(
    ("frames", "message"),
    [
        ([], "has no frames"),
        (broken({}, drop="uav_pos"), "no 'uav_pos'"),
        (broken({"uav_pos": [[0.0, 0.0]]}), "'uav_pos'"),  # a UAV missing in one frame
        (broken({"uav_heading": [0.0]}), "'uav_heading'"),
        (broken({"assignment": [0, 1, 7]}), "names a target that does not exist"),
        (broken({"threat_pos": "north"}), "'threat_pos'"),
    ],
)
def test_a_frame_it_cannot_draw_is_an_error(frames: list[dict[str, Any]], message: str) -> None:
    with pytest.raises(FrameError, match=message):
        Episode.of_frames(3, frames)


def test_the_geometry_comes_from_the_resolved_config() -> None:
    run = {"resolved_config": {"env": {"arena_half_size": 2.0, "sensing_range": 0.7}}}
    geometry = Geometry.of_run(run)
    assert geometry.arena_half_size == 2.0
    assert geometry.sensing_range == 0.7
    assert geometry.threat_radius == 0.09  # not in the config: the paper's default
    assert Geometry.of_run({}) == Geometry()
    with pytest.raises(FrameError, match="uav_radius"):
        Geometry.of_run({"resolved_config": {"env": {"uav_radius": "big"}}})
