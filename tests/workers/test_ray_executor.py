"""The Ray worker agent end to end: a real local Ray, a real backend, ``python -m workers --ray``.

One Ray head (2 CPUs) and one backend serve the whole module; every test starts its own agent
and leaves nothing running. Runs succeed through Ray tasks; a cancel reaches a running task and
a task still waiting in Ray's queue (``ray.cancel``); a killed Ray worker process re-queues its
run with the Ray error as the reason; a run no node can hold fails at once; a stopping agent
hands its runs back. The pure parts (the resource rule, error names, the CLI's errors) are
tested without Ray at the end.
"""

import inspect
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import httpx
import pytest
import ray
from ray.exceptions import RayTaskError, WorkerCrashedError

from tests.support import free_port
from tests.workers.ray_cluster import (
    ADMIN,
    LONG,
    SHORT,
    Backend,
    RayAgent,
    RayHead,
    alive,
    runner_pids,
    tail,
    wait_until,
)
from workers.agent import AgentOptions
from workers.api import ClaimedRun, WorkerApi
from workers.cli import main
from workers.ray_executor import (
    NodeCapacity,
    RayOptions,
    RayRun,
    RunResources,
    describe_ray_error,
    resources_for,
    unschedulable_reason,
)

pytestmark = pytest.mark.timeout(300)

#: Seconds to wait for a cancelled running task and its training to end: a heartbeat (5 s),
#: ray.cancel, then SIGTERM and the training's own shutdown. 30 s ran out with four busy
#: processes on two cores (twenty-sixth session); a deadline, not a measurement.
TO_END_S = 90


@pytest.fixture(scope="module")
def head() -> Iterator[RayHead]:
    started = RayHead(num_cpus=2)
    yield started
    started.stop()


@pytest.fixture(scope="module")
def backend(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Backend]:
    started = Backend(tmp_path_factory.mktemp("ray-backend"))
    yield started
    started.stop()


@pytest.fixture
def start_agent(head: RayHead, backend: Backend, tmp_path: Path) -> Iterator[Any]:
    agents: list[RayAgent] = []

    def start(slots: int = 2) -> RayAgent:
        agents.append(RayAgent(head, backend, tmp_path / f"agent-{len(agents)}", slots))
        return agents[-1]

    yield start
    for agent in agents:
        agent.stop()
        for pid in runner_pids(agent.data_dir):  # orphaned training: none expected
            os.kill(pid, signal.SIGKILL)


def transitions(run: dict[str, Any]) -> list[tuple[str, int, str]]:
    return [(e["to_status"], e["attempt"], e["reason"]) for e in run["events"]]


def test_two_short_runs_succeed_through_ray_tasks(backend: Backend, start_agent: Any) -> None:
    agent: RayAgent = start_agent()
    runs = [backend.launch(SHORT), backend.launch({**SHORT, "n_envs": 4})]
    for run_id in runs:
        final = backend.wait_for(run_id, lambda r: r["status"] not in ("queued", "running"), "end")
        assert final["status"] == "succeeded", final["reason"]
        assert final["episodes_done"] == 20
        assert final["checkpoint_episode"] == 20
        series = httpx.get(f"{backend.url}/api/runs/{run_id}/metrics.json", headers=ADMIN).json()
        assert series["series"]["reward"]["step"] == list(range(20))  # every episode, once
        info = agent.task_info(run_id, 1)
        assert info is not None, "the task wrote no ray-task.json"
        assert info["node_ip"] == "127.0.0.1"
        assert info["pid"] != agent.agent.pid  # trained in a Ray worker, not in the agent
        assert not runner_pids(agent.attempt_dir(run_id, 1))
    log = agent.log()
    for run_id in runs:
        assert f"run {run_id} attempt 1: submitted to Ray (CPU 1, GPU 0)" in log
        assert f"run {run_id} attempt 1: Ray task ended: finished succeeded" in log


def test_a_cancel_reaches_a_running_task_and_one_waiting_in_rays_queue(
    backend: Backend, start_agent: Any
) -> None:
    agent: RayAgent = start_agent(slots=3)  # 3 runs on 2 CPUs: the third waits in Ray's queue
    running = [backend.launch(LONG), backend.launch(LONG)]
    for run_id in running:
        backend.wait_for(run_id, lambda r: r["episodes_done"] >= 2, "some progress")
    waiting = backend.launch(LONG)
    backend.wait_for(waiting, lambda r: r["status"] == "running", "claimed")
    wait_until(
        lambda: f"run {waiting} attempt 1: submitted to Ray" in agent.log(), 30, "submission"
    )
    assert agent.task_info(waiting, 1) is None  # claimed and submitted, not started

    assert backend.cancel(waiting)["status"] == "cancelled"
    wait_until(
        lambda: f"run {waiting} attempt 1: Ray task cancelled" in agent.log(),
        30,
        "ray.cancel of the waiting task",
    )
    assert agent.task_info(waiting, 1) is None  # it never ran

    target = running[0]
    pid = agent.task_info(target, 1)["pid"]  # type: ignore[index]
    assert runner_pids(agent.attempt_dir(target, 1))
    assert backend.cancel(target)["status"] == "cancelled"
    ended = (
        f"run {target} attempt 1: Ray task ended",
        f"run {target} attempt 1: Ray task cancelled",
    )
    wait_until(
        lambda: any(line in agent.log() for line in ended), TO_END_S, "the running task to end"
    )
    wait_until(lambda: not runner_pids(agent.attempt_dir(target, 1)), TO_END_S, "training to stop")
    final = backend.run(target)
    assert final["status"] == "cancelled"
    assert final["reason"] == "cancelled by user"
    assert alive(pid)  # the Ray worker process lives on for the next task

    other = running[1]
    backend.cancel(other)
    wait_until(lambda: not runner_pids(agent.attempt_dir(other, 1)), TO_END_S, "training to stop")


def test_a_killed_ray_worker_requeues_its_run_with_the_ray_error(
    backend: Backend, start_agent: Any
) -> None:
    agent: RayAgent = start_agent()
    run_id = backend.launch(LONG)
    backend.wait_for(run_id, lambda r: (r["checkpoint_episode"] or 0) >= 10, "a checkpoint")
    info = agent.task_info(run_id, 1)
    assert info is not None
    os.kill(info["pid"], signal.SIGKILL)  # the Ray worker process of the task, from its file

    requeued = backend.wait_for(
        run_id, lambda r: any(e["attempt"] == 2 for e in r["events"]), "a second attempt"
    )
    reasons = [reason for to, attempt, reason in transitions(requeued) if to == "queued"]
    assert len(reasons) == 2, transitions(requeued)  # created, then re-queued once
    assert "WorkerCrashedError" in reasons[1]
    assert f"pid {info['pid']}" in reasons[1]
    # The new attempt resumes from the checkpoint, on a live Ray worker.
    resumed = backend.wait_for(
        run_id,
        lambda r: r["status"] == "running" and r["episodes_done"] > requeued["checkpoint_episode"],
        "progress of attempt 2",
    )
    assert resumed["attempt"] == 2
    # The orphaned training process of attempt 1 noticed and stopped by itself.
    wait_until(lambda: not runner_pids(agent.attempt_dir(run_id, 1)), 30, "attempt 1 to stop")
    backend.cancel(run_id)
    wait_until(lambda: not runner_pids(agent.attempt_dir(run_id, 2)), 30, "training to stop")
    assert backend.run(run_id)["status"] == "cancelled"


def test_a_run_no_node_can_hold_fails_at_once(backend: Backend, start_agent: Any) -> None:
    start_agent()
    run_id = backend.launch({**SHORT, "device": "cuda"})
    final = backend.wait_for(run_id, lambda r: r["status"] not in ("queued", "running"), "end")
    assert final["status"] == "failed"
    assert final["attempt"] == 1  # not retryable: no attempt would fare better
    assert "no alive node of the Ray cluster can hold the run (CPU 1, GPU 1)" in final["reason"]
    assert "127.0.0.1: CPU 2, GPU 0" in final["reason"]


def test_a_stopping_agent_hands_its_run_back(backend: Backend, start_agent: Any) -> None:
    agent: RayAgent = start_agent()
    run_id = backend.launch(LONG)
    backend.wait_for(run_id, lambda r: r["episodes_done"] >= 2, "some progress")
    code = agent.stop(grace_s=90)
    # A clean exit, however loaded the machine; if not, the log ends with the agent's stacks.
    assert code == 0, f"the agent exited with {code}:\n{tail(agent.agent.log, 200)}"
    final = backend.wait_for(run_id, lambda r: r["status"] != "running", "the hand-back", 30)
    assert final["status"] == "queued"
    assert "shut down before the run finished" in final["reason"]
    assert not runner_pids(agent.attempt_dir(run_id, 1))
    assert backend.cancel(run_id)["status"] == "cancelled"


# -- without Ray -------------------------------------------------------------------------------


def claimed(config: dict[str, Any], algo: str = "maddpg") -> ClaimedRun:
    return ClaimedRun(1, 1, algo, "3a2o", 0, config, 30.0, None)


@pytest.mark.parametrize(
    ("config", "largest", "expected"),
    [
        ({}, 8, RunResources(1, 0)),  # n_envs 128 by default
        ({"n_envs": 1024}, 8, RunResources(1, 0)),
        ({"n_envs": 1025}, 8, RunResources(2, 0)),
        ({"n_envs": 65_536}, 8, RunResources(4, 0)),
        ({"n_envs": 65_536}, 2, RunResources(2, 0)),  # never more than the largest node has
        ({"device": "cuda", "n_envs": 65_536}, 8, RunResources(1, 1)),
        ({"n_envs": "many"}, 8, RunResources(1, 0)),  # a bad config: the runner reports it
    ],
)
def test_the_resource_rule(config: dict[str, Any], largest: float, expected: RunResources) -> None:
    assert resources_for(claimed(config), largest) == expected


def test_a_cmd_maddpg_run_follows_the_same_rule() -> None:
    run = claimed({"device": "cuda"}, algo="cmd-maddpg")
    assert resources_for(run) == RunResources(1, 1)


def test_unschedulable_names_the_resources_and_the_nodes() -> None:
    nodes = [NodeCapacity("10.0.0.5", 4.0, 0.0), NodeCapacity("10.0.0.6", 2.0, 0.0)]
    assert unschedulable_reason(RunResources(2, 0), nodes) is None
    reason = unschedulable_reason(RunResources(1, 1), nodes)
    assert reason is not None
    assert "(CPU 1, GPU 1)" in reason
    assert "10.0.0.5: CPU 4, GPU 0; 10.0.0.6: CPU 2, GPU 0" in reason
    assert "nodes: none" in (unschedulable_reason(RunResources(1, 0), []) or "")


def test_ray_errors_are_named() -> None:
    crashed = WorkerCrashedError()
    assert describe_ray_error(crashed).startswith("WorkerCrashedError: The worker died")
    wrapped = RayTaskError("train_claimed_run", "Traceback ...", ImportError("no swarmdeck"))
    assert describe_ray_error(wrapped) == "RayTaskError(ImportError): no swarmdeck"


class StreamNotThere:
    """A task's stream whose next item does not come within a read's bound: what a cancelled
    task's stream can look like once it has ended before the task's return object exists."""

    def __init__(self) -> None:
        self.timeouts: list[float | None] = []

    def _next_sync(self, timeout_s: float | None = None) -> "ray.ObjectRef[Any]":
        self.timeouts.append(timeout_s)
        return ray.ObjectRef.nil()


def test_reading_the_task_stream_never_blocks_past_the_poll_interval() -> None:
    # Ray's generator has the bounded read that RayRun uses (a private API: pinned Ray).
    assert "timeout_s" in inspect.signature(ray.ObjectRefGenerator._next_sync).parameters
    run = RayRun(
        cast(WorkerApi, None), "t" * 40, claimed({}), AgentOptions(), RayOptions("x", poll_s=0.25)
    )
    run.task = StreamNotThere()
    assert run._take_item() is False  # nothing yet: back to heartbeats and escalation
    assert run.task.timeouts == [0.25]
    assert (run.result, run.ended, run.error) == (None, "", "")


def test_the_cli_names_a_missing_ray_address(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    code = main(["--api", "http://127.0.0.1:9", "--token", "t" * 40, "--ray"])
    assert code == 2
    assert "no Ray address: pass --ray ADDRESS or set $RAY_ADDRESS" in capsys.readouterr().err


def test_the_cli_names_an_unreachable_ray_cluster(capsys: pytest.CaptureFixture[str]) -> None:
    address = f"127.0.0.1:{free_port()}"
    args = ["--api", "http://127.0.0.1:9", "--token", "t" * 40, "--ray", address]
    code = main([*args, "--connect-timeout", "0.5"])
    assert code == 1
    assert f"cannot connect to the Ray cluster at {address}" in capsys.readouterr().err
    assert not ray.is_initialized()
