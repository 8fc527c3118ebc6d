"""The training process, run for real on a tiny budget: its events and its exit codes."""

import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from tests.workers.conftest import ENDLESS, TINY
from workers.events import (
    CheckpointEvent,
    EpisodeEvent,
    ErrorEvent,
    Event,
    SummaryEvent,
    TrajectoryEvent,
    parse_event,
)
from workers.runner import CHECKPOINT

ROOT = Path(__file__).resolve().parents[2]


def write_spec(tmp_path: Path, overrides: dict[str, Any]) -> Path:
    spec = tmp_path / "spec.json"
    spec.write_text(
        json.dumps(
            {
                "algo": "maddpg",
                "scenario": "3a2o",
                "seed": 1,
                "overrides": overrides,
                "out": str(tmp_path / "run"),
                "torch_threads": 1,
            }
        )
    )
    return spec


def runner(spec: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "workers.runner", str(spec)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_tiny_run_emits_episodes_a_trajectory_checkpoints_and_a_summary(
    tmp_path: Path,
) -> None:
    process = runner(write_spec(tmp_path, TINY))
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    events: list[Event] = [parse_event(line) for line in out.splitlines()]  # stdout: events only
    assert [e.index for e in events if isinstance(e, EpisodeEvent)] == list(range(8))
    episode = next(e for e in events if isinstance(e, EpisodeEvent))
    assert {"reward", "tec", "capture_rate", "env_steps"} <= set(episode.metrics)
    trajectories = [e for e in events if isinstance(e, TrajectoryEvent)]
    assert trajectories
    assert all(len(t.frames) > 0 for t in trajectories)
    assert {"uav_pos", "target_pos", "threat_pos"} <= set(trajectories[0].frames[0])
    checkpoints = [e for e in events if isinstance(e, CheckpointEvent)]
    assert [c.episode for c in checkpoints] == [4, 8]
    # Each checkpoint is frozen under its own name: the second did not overwrite the first.
    assert all(c.path.exists() for c in checkpoints)
    assert checkpoints[0].path.stat().st_ino != checkpoints[1].path.stat().st_ino
    summary = events[-1]
    assert isinstance(summary, SummaryEvent)
    assert summary.summary["episodes"] == 8
    assert not summary.stopped
    assert (tmp_path / "run" / CHECKPOINT).exists()


def test_the_agent_names_the_checkpoint_as_the_trainer_does() -> None:
    from swarmdeck.train import CHECKPOINT as TRAINER_CHECKPOINT

    assert TRAINER_CHECKPOINT == CHECKPOINT


def test_a_bad_config_exits_2_with_a_config_error_event(tmp_path: Path) -> None:
    process = runner(write_spec(tmp_path, {**TINY, "no_such_field": 1}))
    out, _ = process.communicate(timeout=60)
    assert process.returncode == 2
    (event,) = [parse_event(line) for line in out.splitlines()]
    assert isinstance(event, ErrorEvent)
    assert event.kind == "config"
    assert "no_such_field" in event.message


def test_sigterm_stops_training_with_a_stopped_summary(tmp_path: Path) -> None:
    process = runner(write_spec(tmp_path, ENDLESS))
    assert process.stdout is not None
    first = parse_event(process.stdout.readline())
    assert isinstance(first, EpisodeEvent)
    process.send_signal(signal.SIGTERM)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    last = parse_event(out.splitlines()[-1])
    assert isinstance(last, SummaryEvent)
    assert last.stopped
