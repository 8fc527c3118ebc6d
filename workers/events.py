"""The runner's events: one JSON object per line on the training process's stdout.

The runner (``workers.runner``) writes them; the supervisor reads them back with
``parse_event``. Every float that is not finite is written as ``null``, so each line is strict
JSON that the backend can take as it is.
"""

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class EpisodeEvent:
    """One finished episode: its index (the point's step) and its metrics (the series)."""

    index: int
    metrics: dict[str, float | None]


@dataclass(frozen=True)
class TrajectoryEvent:
    """The frames (env snapshots) of one whole episode of environment 0."""

    episode: int
    frames: list[dict[str, Any]]


@dataclass(frozen=True)
class CheckpointEvent:
    """A checkpoint after ``episode`` episodes, frozen at ``path`` until it is uploaded."""

    episode: int
    path: Path


@dataclass(frozen=True)
class SummaryEvent:
    """The end of training: train()'s summary; ``stopped`` when SIGTERM ended it early."""

    summary: dict[str, Any]
    stopped: bool


@dataclass(frozen=True)
class ErrorEvent:
    """Training could not start: ``kind`` is "config" for a bad run config."""

    kind: str
    message: str


Event = EpisodeEvent | TrajectoryEvent | CheckpointEvent | SummaryEvent | ErrorEvent


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (tuples become lists)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def dumps(value: Any) -> str:
    """Strict, compact JSON of ``value`` (non-finite floats as null)."""
    return json.dumps(json_safe(value), allow_nan=False, separators=(",", ":"))


def encode_event(event: Event) -> str:
    """One line (without its newline) for ``event``."""
    if isinstance(event, EpisodeEvent):
        body: dict[str, Any] = {"event": "episode", "index": event.index, "metrics": event.metrics}
    elif isinstance(event, TrajectoryEvent):
        body = {"event": "trajectory", "episode": event.episode, "frames": event.frames}
    elif isinstance(event, CheckpointEvent):
        body = {"event": "checkpoint", "episode": event.episode, "path": str(event.path)}
    elif isinstance(event, SummaryEvent):
        body = {"event": "summary", "summary": event.summary, "stopped": event.stopped}
    else:
        body = {"event": "error", "kind": event.kind, "message": event.message}
    return dumps(body)


def parse_event(line: str) -> Event:
    """The event on one line; ValueError when the line is not one of ours."""
    try:
        body = json.loads(line)
        kind = body["event"]
        if kind == "episode":
            return EpisodeEvent(int(body["index"]), dict(body["metrics"]))
        if kind == "trajectory":
            return TrajectoryEvent(int(body["episode"]), list(body["frames"]))
        if kind == "checkpoint":
            return CheckpointEvent(int(body["episode"]), Path(body["path"]))
        if kind == "summary":
            return SummaryEvent(dict(body["summary"]), bool(body["stopped"]))
        if kind == "error":
            return ErrorEvent(str(body["kind"]), str(body["message"]))
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"not a runner event: {line[:200]!r} ({err})") from err
    raise ValueError(f"unknown runner event {kind!r}")
