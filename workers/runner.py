"""The training process of one run: ``python -m workers.runner SPEC.json``.

SPEC.json holds ``algo``, ``scenario``, ``seed``, ``overrides`` (the run's config), ``out`` (the
run folder) and optionally ``resume``, ``trajectory_every`` and ``torch_threads``. The runner
trains with ``swarmdeck.train.train`` and tells the supervisor what happens as JSON lines on
stdout (see ``workers.events``); stdout is reserved for them, so anything else the process
prints goes to stderr. SIGTERM stops training at the next step (``Reporter.should_stop``).

Exit codes: 0 trained (or stopped by SIGTERM; the summary event says which), 2 the run's config
is invalid (an error event says why: the config checks failed, or building the learner and the
envs raised ValueError before the first episode), 1 anything else (a traceback on stderr).
"""

import json
import os
import shutil
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import IO, Any

from workers.events import (
    CheckpointEvent,
    EpisodeEvent,
    ErrorEvent,
    Event,
    SummaryEvent,
    TrajectoryEvent,
    encode_event,
)

#: The checkpoint train() writes in the run folder (swarmdeck.train.CHECKPOINT; the agent
#: names it without importing torch, and a test checks that the two agree).
CHECKPOINT = "checkpoint.pt"

#: Where a checkpoint is frozen (hard-linked) until the supervisor has uploaded it.
OUTGOING = "outgoing"

EXIT_CONFIG = 2


class EventStream:
    """Writes events, one per line; a closed pipe (the supervisor is gone) means stop."""

    def __init__(self, stream: IO[str], stop: threading.Event) -> None:
        self.stream = stream
        self.stop = stop
        self.broken = False

    def emit(self, event: Event) -> None:
        if self.broken:
            return
        try:
            self.stream.write(encode_event(event) + "\n")
            self.stream.flush()
        except (BrokenPipeError, OSError):
            self.broken = True
            self.stop.set()


class PipeReporter:
    """The ``swarmdeck.train.Reporter`` of a worker's run: every call becomes an event."""

    def __init__(self, events: EventStream, out: Path, stop: threading.Event) -> None:
        self.events = events
        self.outgoing = out / OUTGOING
        self.stop = stop
        self.episodes = 0

    def episode(self, index: int, metrics: dict[str, float]) -> None:
        self.episodes += 1
        values: dict[str, float | None] = {
            k: float(v) for k, v in metrics.items() if isinstance(v, int | float)
        }
        self.events.emit(EpisodeEvent(index, values))

    def trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        self.events.emit(TrajectoryEvent(episode, frames))

    def checkpoint(self, episode: int, path: Path) -> None:
        # train() rewrites checkpoint.pt in place (write + rename), so the next checkpoint could
        # replace this one before the upload reads it; a hard link keeps this episode's bytes.
        self.outgoing.mkdir(parents=True, exist_ok=True)
        frozen = self.outgoing / f"checkpoint-{episode:09d}.pt"
        frozen.unlink(missing_ok=True)
        try:
            os.link(path, frozen)
        except OSError:
            shutil.copyfile(path, frozen)
        self.events.emit(CheckpointEvent(episode, frozen))

    def resumed(self, episode: int) -> None:
        """Nothing to do: the backend already dropped what the dead attempt sent past the
        checkpoint when this attempt claimed the run."""

    def should_stop(self) -> bool:
        return self.stop.is_set()


def take_stdout_for_events() -> IO[str]:
    """A text stream on the process's original stdout; fd 1 then points at stderr."""
    sys.stdout.flush()
    events_fd = os.dup(1)
    os.dup2(2, 1)
    return os.fdopen(events_fd, "w", encoding="utf-8", buffering=1)


def load_spec(path: Path) -> tuple[Any, bool, int | None]:
    """The TrainSpec, resume flag and torch thread count in SPEC.json (ValueError if bad)."""
    from swarmdeck.algos import learner_config
    from swarmdeck.env.config import scenario_config
    from swarmdeck.train import TrainSpec

    try:
        raw = json.loads(path.read_text())
        spec = TrainSpec(
            algo=str(raw["algo"]),
            scenario=str(raw.get("scenario", "3a2o")),
            seed=int(raw.get("seed", 0)),
            overrides=dict(raw.get("overrides") or {}),
            out=Path(raw["out"]),
            trajectory_every=int(raw.get("trajectory_every", 100)),
        )
        threads = raw.get("torch_threads")
        resume = bool(raw.get("resume", False))
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"unreadable run spec {path}: {err}") from err
    if spec.trajectory_every < 1:
        raise ValueError("trajectory_every: expected integer >= 1")
    # The same checks as `swarmdeck train` makes before it trains (torch-free, cheap).
    config, env_overrides = learner_config(spec.algo, spec.overrides)
    scenario_config(spec.scenario, **{**env_overrides, **config.env_overrides()})
    return spec, resume, None if threads is None else int(threads)


def main(argv: list[str] | None = None) -> int:
    """Train the run in SPEC.json, reporting events on stdout; returns the exit code."""
    args = sys.argv[1:] if argv is None else argv
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    events = EventStream(take_stdout_for_events(), stop)
    if len(args) != 1:
        events.emit(ErrorEvent("config", "usage: python -m workers.runner SPEC.json"))
        return EXIT_CONFIG
    try:
        spec, resume, threads = load_spec(Path(args[0]))
    except ValueError as err:
        events.emit(ErrorEvent("config", str(err)))
        print(f"workers.runner: invalid run config: {err}", file=sys.stderr)
        return EXIT_CONFIG

    import torch

    from swarmdeck.train import train

    if threads is not None:
        torch.set_num_threads(max(1, threads))
    reporter = PipeReporter(events, spec.out, stop)
    try:
        summary = train(spec, reporter, resume=resume)
    except ValueError as err:
        traceback.print_exc()
        if reporter.episodes:
            return 1
        # Raised while building the learner and the envs: the config, not the machine.
        events.emit(ErrorEvent("config", str(err)))
        return EXIT_CONFIG
    except Exception:
        traceback.print_exc()
        return 1
    events.emit(SummaryEvent(summary, stopped=stop.is_set()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
