"""The agent against a fake backend, with real training subprocesses.

Each test queues one run, lets an agent claim it, and checks what reached the backend: every
step exactly once, checkpoints never ahead of their points, and the right finish (or none).
"""

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

from tests.workers.conftest import ENDLESS, TINY, RunningAgent, make_agent, wait_until
from tests.workers.fake_backend import FakeBackend, FakeRun, ServerThread, make_app
from workers.supervisor import RunSupervisor

Backend = tuple[FakeBackend, str]


def supervisor_of(running: RunningAgent, run_id: int) -> RunSupervisor:
    found: list[RunSupervisor] = []

    def training() -> bool:
        found[:] = [s for s in running.agent.active() if s.run.id == run_id and s.pid]
        return bool(found)

    wait_until(training, what=f"run {run_id}'s training process")
    return found[0]


def test_a_run_succeeds_with_every_step_delivered_once(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, TINY))
    running = start_agent()
    wait_until(lambda: 1 in state.finishes, what="the finish")
    finish = state.finishes[1]
    assert (finish["status"], finish["retryable"]) == ("succeeded", False)
    assert finish["summary"]["episodes"] == 8
    assert dict(state.deliveries) == {(1, step): 1 for step in range(8)}
    assert isinstance(state.points[(1, "reward", 0)], float)
    assert state.trajectories
    assert state.trajectories[0][2] > 0
    # Both checkpoints arrived, each after the points of the episodes before it.
    assert [(episode, delivered >= episode) for _, episode, _, delivered in state.uploads] == [
        (4, True),
        (8, True),
    ]
    wait_until(lambda: not running.agent.active(), what="the slot to be free")
    run_dir = running.agent.options.data_dir / "runs" / "1" / "attempt-1"
    assert (run_dir / "stderr.log").exists()
    assert not (run_dir / "outgoing").exists()  # uploaded checkpoints are not kept


def test_a_run_with_a_checkpoint_resumes_from_it(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, TINY))
    start_agent()
    wait_until(lambda: 1 in state.finishes, what="the first run")
    stored = state.runs[1]
    assert stored.checkpoint_episode == 8
    assert stored.checkpoint is not None
    resumed = FakeRun(2, {**TINY, "episodes": 12}, checkpoint_episode=8)
    resumed.checkpoint = stored.checkpoint
    state.enqueue(resumed)
    wait_until(lambda: 2 in state.finishes, what="the resumed run")
    assert state.finishes[2]["status"] == "succeeded"
    assert state.steps(2) == list(range(8, 12))


def test_reports_answered_503_are_retried_until_every_point_arrives(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.fail_reports = 3
    state.enqueue(FakeRun(1, TINY))
    start_agent()
    wait_until(lambda: 1 in state.finishes, what="the finish")
    assert state.fail_reports == 0
    assert state.finishes[1]["status"] == "succeeded"
    assert dict(state.deliveries) == {(1, step): 1 for step in range(8)}


def test_the_agent_rides_out_a_backend_restart(tmp_path: Path) -> None:
    state = FakeBackend()
    state.enqueue(FakeRun(1, TINY))
    server = ServerThread(make_app(state))
    server.start()
    running = make_agent(server.url, tmp_path / "worker")
    running.thread.start()
    try:
        supervisor = supervisor_of(running, 1)
        server.stop()  # down before the training process has even imported torch
        process = supervisor.process
        assert process is not None
        wait_until(lambda: process.poll() is not None, what="training to end, unheard")
        assert not state.deliveries
        server = ServerThread(make_app(state), port=server.port)
        server.start()
        wait_until(lambda: 1 in state.finishes, what="the finish after the restart")
        assert state.finishes[1]["status"] == "succeeded"
        assert dict(state.deliveries) == {(1, step): 1 for step in range(8)}
        assert [episode for _, episode, _, _ in state.uploads][-1] == 8
    finally:
        running.close()
        server.stop()


def test_a_409_on_heartbeat_kills_training_and_skips_finish(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, ENDLESS, lease_s=0.3))
    running = start_agent()
    supervisor = supervisor_of(running, 1)
    wait_until(lambda: state.steps(1), what="the first points")
    process = supervisor.process
    assert process is not None
    state.heartbeat_conflict = True
    wait_until(lambda: process.poll() is not None, what="the training process to die")
    killed_at = time.monotonic()
    assert process.poll() == -signal.SIGKILL
    assert state.conflict_answered_at is not None
    assert killed_at - state.conflict_answered_at < 2.0  # at once, not at the next step
    wait_until(lambda: supervisor.ended, what="the supervisor to give up the run")
    assert supervisor.ended == "stale"
    assert 1 not in state.finishes
    # The supervisor marks its end before the agent drops it (its end callback, under the
    # agent's lock): wait for the drop rather than race it.
    wait_until(lambda: not running.agent.active(), what="the agent to drop the run")


def test_a_training_process_killed_by_sigkill_fails_retryable(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, ENDLESS))
    running = start_agent()
    supervisor = supervisor_of(running, 1)
    wait_until(lambda: state.steps(1), what="the first points")
    assert supervisor.pid is not None
    os.kill(supervisor.pid, signal.SIGKILL)
    wait_until(lambda: 1 in state.finishes, what="the finish")
    finish = state.finishes[1]
    assert (finish["status"], finish["retryable"]) == ("failed", True)
    assert finish["reason"].startswith("training process killed by SIGKILL")
    assert finish["summary"]["exit_code"] == -signal.SIGKILL


def test_a_cancel_stops_training_and_finishes_not_retryable(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, ENDLESS, lease_s=0.3))
    running = start_agent()
    supervisor_of(running, 1)
    wait_until(lambda: state.steps(1), what="the first points")
    state.cancel = True
    wait_until(lambda: 1 in state.finishes, what="the finish")
    finish = state.finishes[1]
    assert (finish["status"], finish["retryable"]) == ("failed", False)
    assert "cancel" in finish["reason"]
    assert finish["summary"]["exit_code"] == 0  # SIGTERM: training stopped at its next step
    steps = state.steps(1)
    assert steps == list(range(len(steps)))  # what it trained until then, all delivered


def test_stopping_the_agent_finishes_its_run_retryable(
    backend: Backend, start_agent: Callable[..., RunningAgent]
) -> None:
    state, _ = backend
    state.enqueue(FakeRun(1, ENDLESS))
    running = start_agent()
    supervisor = supervisor_of(running, 1)
    wait_until(lambda: state.steps(1), what="the first points")
    started = time.monotonic()
    running.stop()
    assert time.monotonic() - started < 10
    assert running.code == 0
    assert supervisor.process is not None
    assert supervisor.process.poll() is not None
    finish = state.finishes[1]
    assert (finish["status"], finish["retryable"]) == ("failed", True)
    assert "shut down" in finish["reason"]
