"""The runner-supervisor protocol: strict JSON lines, non-finite floats as null."""

import json
import math
from pathlib import Path

import pytest

from workers.events import (
    CheckpointEvent,
    EpisodeEvent,
    ErrorEvent,
    Event,
    SummaryEvent,
    TrajectoryEvent,
    encode_event,
    json_safe,
    parse_event,
)


def test_non_finite_floats_become_null() -> None:
    value = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": (2.0, math.nan), "d": 3}
    assert json_safe(value) == {"a": None, "b": [None, None, 1.5], "c": [2.0, None], "d": 3}


@pytest.mark.parametrize(
    "event",
    [
        EpisodeEvent(3, {"reward": -1.5, "critic_loss": None}),
        TrajectoryEvent(4, [{"t": 0, "uav_pos": [[0.1, 0.2]]}]),
        CheckpointEvent(8, Path("/tmp/run/outgoing/checkpoint-000000008.pt")),
        SummaryEvent({"episodes": 8, "wall_s": 0.1}, stopped=False),
        ErrorEvent("config", "unknown field(s) x"),
    ],
)
def test_every_event_survives_a_round_trip(event: Event) -> None:
    line = encode_event(event)
    assert "\n" not in line
    assert parse_event(line) == event


def test_an_episode_with_nan_metrics_is_strict_json() -> None:
    line = encode_event(EpisodeEvent(0, {"reward": math.nan, "tec": math.inf}))
    assert json.loads(line)["metrics"] == {"reward": None, "tec": None}
    assert "NaN" not in line
    assert "Infinity" not in line


@pytest.mark.parametrize("line", ["not json", '{"event": "party"}', '{"event": "episode"}', "[]"])
def test_a_line_that_is_not_an_event_is_a_value_error(line: str) -> None:
    with pytest.raises(ValueError, match="event"):
        parse_event(line)
