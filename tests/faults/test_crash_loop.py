"""A run that crashes on every attempt ends failed after the maximum attempts, with each
attempt in its events, instead of going round and round."""

import time

import pytest
import torch

from tests.faults.cluster import TINY, claims
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
@pytest.mark.skipif(torch.cuda.is_available(), reason="the crash needs a machine without CUDA")
def test_run_that_always_crashes_fails_after_the_maximum_attempts(
    make_cluster: MakeCluster,
) -> None:
    cluster = make_cluster(lease_s=5, max_attempts=3)
    worker = cluster.start_worker("w1")
    # Valid for the API ("cuda" is one of the device's choices); training raises RuntimeError
    # on this CPU-only build of torch, with exit code 1: a retryable crash.
    run_id = cluster.backend.create_run({**TINY, "episodes": 20, "device": "cuda"})
    run = cluster.wait_run(
        run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished", timeout=90
    )
    assert run["status"] == "failed"
    assert run["attempt"] == 3
    assert [e["attempt"] for e in claims(run)] == [1, 2, 3]
    requeued = [e for e in run["events"] if e["to_status"] == "queued" and e["attempt"] > 0]
    assert [e["attempt"] for e in requeued] == [1, 2]
    for event in requeued:
        assert event["reason"].startswith(
            f"attempt {event['attempt']} failed (training process exited with code 1; "
        ), event["reason"]
        assert "RuntimeError" in event["reason"]
        assert "CUDA" in event["reason"]
    assert run["reason"].startswith("training process exited with code 1")
    assert "CUDA" in run["reason"]
    assert run["reason"].endswith("after 3 attempts")
    assert run["events"][-1]["to_status"] == "failed"

    time.sleep(3)  # several sweeps and claim rounds later, it is still failed
    again = cluster.backend.run(run_id)
    assert (again["status"], again["attempt"]) == ("failed", 3)
    assert len(again["events"]) == len(run["events"])
    assert worker.process.poll() is None
