"""A run's battlefield geometry and its recorded episodes, as numpy arrays.

A frame is what ``UAVSwarmEnv.snapshot`` records and the API returns from
``/api/runs/{id}/trajectories``: one environment's battlefield at one step, as plain lists
(``t``, ``uav_pos``, ``uav_heading``, ``target_pos``, ``fuzzy_target_pos``, ``target_alive``,
``threat_pos``, ``assignment``). An :class:`Episode` stacks an episode's frames along a first
time axis, so drawing a frame is an index, not a parse.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

Floats = npt.NDArray[np.float32]


class FrameError(ValueError):
    """A trajectory the viewer cannot draw (a frame without a field, ragged shapes)."""


@dataclass(frozen=True)
class Geometry:
    """The sizes the battlefield is drawn with: the run's resolved environment config."""

    arena_half_size: float = 1.0
    uav_radius: float = 0.05
    target_radius: float = 0.07
    threat_radius: float = 0.09
    warning_margin: float = 0.05
    sensing_range: float = 0.4

    @classmethod
    def of_run(cls, run: Mapping[str, Any]) -> "Geometry":
        """From a RunDetail's ``resolved_config.env``; a field it lacks keeps the paper's
        default above (a run recorded before the field existed)."""
        resolved = run.get("resolved_config") or {}
        env = resolved.get("env") or {}
        values: dict[str, float] = {}
        for name, default in cls.__dataclass_fields__.items():
            raw = env.get(name, default.default)
            try:
                values[name] = float(raw)
            except (TypeError, ValueError):
                raise FrameError(
                    f"resolved_config.env.{name}: expected a number, got {raw!r}"
                ) from None
        return cls(**values)


def _stack(frames: Sequence[Mapping[str, Any]], key: str, dtype: type, tail: int) -> np.ndarray:
    """``frames[*][key]`` as one array of shape (T, n) + (tail,) * (tail > 0)."""
    try:
        array: np.ndarray = np.asarray([frame[key] for frame in frames], dtype=dtype)
    except KeyError:
        raise FrameError(f"a frame has no {key!r}") from None
    except (TypeError, ValueError):
        raise FrameError(f"{key!r}: frames disagree on its shape or hold non-numbers") from None
    if array.size == 0:  # no entity of this kind: keep the (T, 0, ...) shape
        array = array.reshape((len(frames), 0) + ((tail,) if tail else ()))
    expected = 3 if tail else 2
    if array.ndim != expected or (tail and array.shape[-1] != tail):
        raise FrameError(
            f"{key!r}: expected shape (T, n{', ' + str(tail) if tail else ''}), got {array.shape}"
        )
    return array


@dataclass(frozen=True)
class Episode:
    """One recorded episode of environment 0; T frames, N UAVs, M targets, K threat zones."""

    number: int
    t: npt.NDArray[np.int64]  # (T,) step of each frame
    uav_pos: Floats  # (T, N, 2)
    uav_heading: Floats  # (T, N) radians, counter-clockwise from +x
    target_pos: Floats  # (T, M, 2)
    fuzzy_target_pos: Floats  # (T, M, 2) the noisy positions the UAVs observe
    target_alive: npt.NDArray[np.bool_]  # (T, M)
    threat_pos: Floats  # (T, K, 2)
    assignment: npt.NDArray[np.int64]  # (T, N) index of the target each UAV pursues

    @classmethod
    def of_frames(cls, number: int, frames: Sequence[Mapping[str, Any]]) -> "Episode":
        if not frames:
            raise FrameError(f"episode {number} has no frames")
        episode = cls(
            number=number,
            t=np.asarray([frame.get("t", i) for i, frame in enumerate(frames)], dtype=np.int64),
            uav_pos=_stack(frames, "uav_pos", np.float32, 2),
            uav_heading=_stack(frames, "uav_heading", np.float32, 0),
            target_pos=_stack(frames, "target_pos", np.float32, 2),
            fuzzy_target_pos=_stack(frames, "fuzzy_target_pos", np.float32, 2),
            target_alive=_stack(frames, "target_alive", np.bool_, 0),
            threat_pos=_stack(frames, "threat_pos", np.float32, 2),
            assignment=_stack(frames, "assignment", np.int64, 0),
        )
        n_uavs, n_targets = episode.n_uavs, episode.n_targets
        if episode.uav_heading.shape[1] != n_uavs or episode.assignment.shape[1] != n_uavs:
            raise FrameError("uav_pos, uav_heading and assignment disagree on the number of UAVs")
        if (
            episode.fuzzy_target_pos.shape[1] != n_targets
            or episode.target_alive.shape[1] != n_targets
        ):
            raise FrameError("target_pos, fuzzy_target_pos and target_alive disagree on targets")
        if n_targets and (episode.assignment.min() < 0 or episode.assignment.max() >= n_targets):
            raise FrameError("assignment names a target that does not exist")
        return episode

    @property
    def length(self) -> int:
        return int(self.uav_pos.shape[0])

    @property
    def n_uavs(self) -> int:
        return int(self.uav_pos.shape[1])

    @property
    def n_targets(self) -> int:
        return int(self.target_pos.shape[1])

    @property
    def n_threats(self) -> int:
        return int(self.threat_pos.shape[1])
