"""Runs per hour through a worker's local slots vs through Ray, and Ray's dispatch overhead.

    .venv/bin/python bench/ray_dispatch.py [--runs 6] [--rounds 2] [--slots 2] [--json PATH]

On this machine, in one run: a local Ray head (``ray start --head``, one CPU per slot, on
127.0.0.1), a backend (``python -m backend --workers 0``, SQLite), and the same batch of short
runs (the issue's: 20 episodes of 2 envs x 20 steps, a checkpoint every 10) trained in turn by
``python -m workers --slots S`` (local subprocesses) and by ``python -m workers --ray ADDRESS
--slots S`` (Ray tasks), alternating for ``--rounds`` rounds. For each batch it takes, from the
backend's own records: the wall time from queueing the batch to its last finish (runs per hour
= runs / that), and each run's claim-to-finish time. For the Ray batches, the dispatch overhead
of a run is the time from its claim at the backend to the first line of its Ray task on the
node (``ray-task.json``'s ``started_at``; one clock, one machine): it holds the agent's
submission and Ray's scheduling and worker start-up. The first wave of a Ray batch starts the
agent's Ray worker processes unless its warm-up at start did ("cold"); later runs reuse them
("warm"). The agent's warm-up time is read from its log.

Goal (issue "Scale-out"): dispatch overhead per run <= 2 s. Progress goes to stderr, the report
to stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import secrets
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

import httpx
from machine import cpu_times, free_port, log, machine, version

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ADMIN_TOKEN = "bench-admin-" + secrets.token_hex(16)
WORKER_TOKEN = "bench-worker-" + secrets.token_hex(16)
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
SHORT: dict[str, Any] = {
    "episodes": 20,
    "n_envs": 2,
    "max_steps": 20,
    "warmup_transitions": 40,
    "batch_size": 16,
    "buffer_size": 5000,
    "checkpoint_every": 10,
}
GOAL_DISPATCH_S = 2.0


class Started:
    """A process in its own session, its output in a log file."""

    def __init__(self, args: list[str], env: dict[str, str], log_path: Path) -> None:
        self.log_path = log_path
        self.stream: IO[bytes] = log_path.open("wb")
        self.process = subprocess.Popen(
            args,
            env=env,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=self.stream,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self, grace_s: float = 30.0) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(grace_s)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(10)
        self.stream.close()


def wait_until(condition: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit(f"ray_dispatch: timed out after {timeout}s waiting for {what}")
        time.sleep(0.2)


def base_env() -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("RAY_", "SWARMDECK_")) and k != "DATABASE_URL"
    }
    env.update({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    return env


def ray_env() -> dict[str, str]:
    return {
        **base_env(),
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # node IP 127.0.0.1, servers on loopback
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": secrets.token_hex(32),
    }


def start_ray(folder: Path, cpus: int, env: dict[str, str]) -> tuple[Started, str]:
    port = free_port()
    folder.mkdir(parents=True, exist_ok=True)
    head = Started(
        [
            str(BIN / "ray"),
            "start",
            "--head",
            "--block",
            f"--port={port}",
            f"--num-cpus={cpus}",
            "--num-gpus=0",
            "--include-dashboard=false",
            "--disable-usage-stats",
            "--object-store-memory=100000000",
            f"--temp-dir={folder}",
        ],
        env,
        folder / "head.log",
    )
    wait_until(lambda: "Ray runtime started" in head.text(), 120, "the Ray head")
    return head, f"127.0.0.1:{port}"


def start_backend(folder: Path) -> tuple[Started, str]:
    port = free_port()
    env = {
        **base_env(),
        "SWARMDECK_ADMIN_TOKEN": ADMIN_TOKEN,
        "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
    }
    server = Started(
        [
            sys.executable,
            "-m",
            "backend",
            "--port",
            str(port),
            "--data-dir",
            str(folder),
            "--workers",
            "0",
        ],
        env,
        folder.parent / "backend.log",
    )
    url = f"http://127.0.0.1:{port}"

    def healthy() -> bool:
        try:
            return httpx.get(f"{url}/api/health", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    wait_until(healthy, 60, "the backend")
    return server, url


def start_agent(
    url: str, data: Path, slots: int, ray_address: str | None, env: dict[str, str]
) -> Started:
    args = [sys.executable, "-m", "workers", "--api", url, "--token", WORKER_TOKEN]
    args += ["--slots", str(slots), "--data", str(data)]
    if ray_address is None:
        args += ["--threads", "1"]
    else:
        args += ["--ray", ray_address]
    agent = Started(args, env, data.parent / f"{data.name}.log")
    wait_until(lambda: " slot(s)" in agent.text(), 60, "the agent")
    return agent


def event_time(run: dict[str, Any], to_status: str) -> float:
    return float(next(e["at"] for e in run["events"] if e["to_status"] == to_status))


def batch(url: str, runs: int) -> tuple[float, list[dict[str, Any]]]:
    """Queues ``runs`` short runs; returns (seconds to the last finish, the finished runs)."""
    queued_at = time.time()
    ids = []
    for seed in range(runs):
        answer = httpx.post(
            f"{url}/api/runs",
            headers=ADMIN,
            json={"algo": "maddpg", "seed": seed, "config": SHORT},
        )
        answer.raise_for_status()
        ids.append(answer.json()["id"])
    done: dict[int, dict[str, Any]] = {}

    def all_done() -> bool:
        for run_id in ids:
            if run_id not in done:
                run = httpx.get(f"{url}/api/runs/{run_id}", headers=ADMIN).json()
                if run["status"] not in ("queued", "running"):
                    done[run_id] = run
        return len(done) == len(ids)

    wait_until(all_done, 60 + 60 * runs, "the batch")
    failed = [r for r in done.values() if r["status"] != "succeeded"]
    if failed:
        raise SystemExit(f"ray_dispatch: runs failed: {[r['reason'][:200] for r in failed]}")
    last = max(event_time(r, "succeeded") for r in done.values())
    return last - queued_at, [done[i] for i in ids]


def dispatch_times(data: Path, runs: list[dict[str, Any]]) -> list[float]:
    """Claim at the backend -> first line of the Ray task on the node, per run."""
    times = []
    for run in runs:
        info = json.loads(
            (data / "runs" / str(run["id"]) / "attempt-1" / "ray-task.json").read_text()
        )
        times.append(float(info["started_at"]) - event_time(run, "running"))
    return times


def busy_share(start: tuple[float, float, float] | None) -> float | None:
    """Share of all CPUs busy (every process, ours included) since ``start``."""
    end = cpu_times()
    if start is None or end is None or end[1] <= start[1]:
        return None
    return (end[0] - start[0]) / (end[1] - start[1])


def summary(values: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(values),
        "mean": statistics.fmean(values),
        "min": min(values),
        "max": max(values),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=6, help="short runs per batch (default 6)")
    parser.add_argument("--rounds", type=int, default=2, help="batches per mode (default 2)")
    parser.add_argument("--slots", type=int, default=2, help="runs at once (default 2)")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = parser.parse_args()

    folder = Path(tempfile.mkdtemp(prefix="sdbench-", dir="/tmp"))  # short: Ray's socket paths
    env = ray_env()
    info = {**machine(), "ray": version("ray"), "command": " ".join(sys.argv)}
    idle_start = cpu_times()
    time.sleep(5.0)
    info["others_busy_before"] = busy_share(idle_start)  # before we start anything
    log(f"machine: {json.dumps(info)}")
    head, address = start_ray(folder / "ray", args.slots, env)
    (folder / "backend").mkdir()
    server, url = start_backend(folder / "backend" / "data")
    results: dict[str, list[dict[str, Any]]] = {"local": [], "ray": []}
    try:
        for round_index in range(args.rounds):
            for mode in ("local", "ray"):
                data = folder / f"{mode}-{round_index}"
                agent = start_agent(url, data, args.slots, address if mode == "ray" else None, env)
                try:
                    cpu_start = cpu_times()
                    wall, runs = batch(url, args.runs)
                    busy = busy_share(cpu_start)
                finally:
                    agent.stop()
                text = agent.text()
                durations = [event_time(r, "succeeded") - event_time(r, "running") for r in runs]
                row: dict[str, Any] = {
                    "round": round_index,
                    "wall_s": wall,
                    "runs_per_hour": args.runs / wall * 3600,
                    "run_s": summary(durations),
                    "machine_busy": busy,
                }
                if mode == "ray":
                    warmed = re.search(
                        r"warmed up (\d+) Ray worker process\(es\) in ([\d.]+)s", text
                    )
                    row["warm_up_s"] = float(warmed.group(2)) if warmed else None
                    dispatch = dispatch_times(data, runs)
                    row["dispatch_s"] = summary(dispatch)
                    row["dispatch_cold_s"] = dispatch[: args.slots]
                    row["dispatch_warm_s"] = dispatch[args.slots :]
                results[mode].append(row)
                log(f"{mode} round {round_index}: {json.dumps(row)}")
    except BaseException:
        log(f"ray_dispatch: failed; the logs are kept in {folder}")
        raise
    finally:
        server.stop()
        head.stop(15.0)
    shutil.rmtree(folder, ignore_errors=True)

    def mean_of(mode: str, key: str, stat: str | None = None) -> float:
        rows = results[mode]
        return statistics.fmean(r[key][stat] if stat else r[key] for r in rows)

    local_rate, ray_rate = mean_of("local", "runs_per_hour"), mean_of("ray", "runs_per_hour")
    all_dispatch = [d for r in results["ray"] for d in r["dispatch_cold_s"] + r["dispatch_warm_s"]]
    warm = [d for r in results["ray"] for d in r["dispatch_warm_s"]]
    cold = [d for r in results["ray"] for d in r["dispatch_cold_s"]]
    print(f"# Ray dispatch — {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(
        f"machine: {info['nproc']} cores ({info['cpu_model']}), ray {info['ray']}, "
        f"torch {info['torch']}, load average at start "
        f"{', '.join(f'{x:.2f}' for x in info['load_average_start'])}; CPUs busy with other "
        f"work before the benchmark started: {info['others_busy_before'] or 0:.0%}"
    )
    print(f"{args.runs} runs per batch, {args.rounds} batches per mode, {args.slots} slots\n")
    print("| mode | runs/hour | batch wall (s) | run claim→finish median (s) | CPUs busy |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for mode in ("local", "ray"):
        for r in results[mode]:
            share = r["machine_busy"]
            print(
                f"| {mode} (round {r['round']}) | {r['runs_per_hour']:,.0f} | {r['wall_s']:.1f} "
                f"| {r['run_s']['median']:.2f} | {'?' if share is None else f'{share:.0%}'} |"
            )
    print()
    print(
        f"- runs/hour, mean of the batches: local {local_rate:,.0f}, Ray {ray_rate:,.0f} "
        f"(Ray ÷ local = {ray_rate / local_rate:.2f})"
    )
    run_gap = mean_of("ray", "run_s", "median") - mean_of("local", "run_s", "median")
    print(f"- claim→finish per run, Ray − local (medians): {run_gap:+.2f} s")
    print(
        f"- dispatch overhead per run (claim → Ray task running): median "
        f"{statistics.median(all_dispatch):.2f} s, max {max(all_dispatch):.2f} s; cold "
        f"{statistics.median(cold):.2f} s median, warm "
        f"{statistics.median(warm) if warm else float('nan'):.2f} s median"
    )
    warm_ups = [r["warm_up_s"] for r in results["ray"] if r.get("warm_up_s") is not None]
    if warm_ups:
        print(
            f"- the Ray agent's warm-up at start (its Ray worker processes, before the first "
            f"claim): {', '.join(f'{w:.1f}' for w in warm_ups)} s"
        )
    above = sum(d > GOAL_DISPATCH_S for d in all_dispatch)
    verdict = "met for every run" if not above else f"not met: {above} of {len(all_dispatch)} above"
    print(f"- goal ≤ {GOAL_DISPATCH_S:g} s dispatch overhead per run: {verdict}")
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
