"""The experiment server under load: ingestion, series queries, live latency, many viewers.

    .venv/bin/python bench/server.py [--quick] [--no-postgres] [--json PATH]

A benchmark, not a test: it starts the real backend (``python -m backend --workers 0``) in
its own process on a fresh SQLite file, then on a fresh schema of the PostgreSQL server at
127.0.0.1:5432 (database ``test``), drives it over HTTP and WebSocket from this process, and
prints the figures beside the goals of shared/design.md §6:

- ingestion: points/s through ``POST /api/worker/runs/{id}/report``, batches of 500 steps x 5
  series from several concurrent clients (bodies encoded before the clock starts), into SQLite
  (goal >= 100k points/s) and into PostgreSQL. The points written are the next figure's data.
- series query: ``GET /api/runs/{id}/metrics?max_points=2000`` on 4 runs x 20,000 episodes x 5
  series; p95 of one run's request, and of the 4 runs fetched at once as the comparison chart
  does (goal p95 <= 50 ms).
- live latency: from just before a worker's report is sent to a WebSocket viewer of the run
  receiving its points (goal p95 <= 100 ms), with 1 viewer and with 100.
- viewers: 100 WebSockets held while points flow, reading or never reading, and the backend's
  RSS (goal <= 500 MB).

Client and server share this machine's cores, so every figure includes the client's own
work; each phase also prints the share of the CPUs that other processes took meanwhile.
Progress goes to stderr, the report to stdout. It takes about 4 minutes.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import secrets
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import psycopg
from machine import cpu_times, free_port, log, machine, others_share, percentile, rss_mb
from websockets.asyncio.client import ClientConnection, connect
from websockets.protocol import State

ROOT = Path(__file__).resolve().parents[1]
POSTGRES = "postgresql://postgres@127.0.0.1:5432/test"
ADMIN_TOKEN = "bench-admin-" + secrets.token_urlsafe(24)
WORKER_TOKEN = "bench-worker-" + secrets.token_urlsafe(24)
SERIES = ("reward", "tec", "conflicts", "captures", "efficiency")

GOAL_INGEST = 100_000  # points/s into SQLite
GOAL_QUERY_MS = 50.0
GOAL_LIVE_MS = 100.0
GOAL_RSS_MB = 500.0


# ------------------------------------------------------------------------------ processes
class CpuWatch:
    """The share of all CPUs used by processes other than this one and the backend."""

    def __init__(self, backend_pid: int) -> None:
        self.mine = (backend_pid,)
        self.start = cpu_times(self.mine)

    def others(self) -> float:
        return others_share(self.start, self.mine) or 0.0


class Backend:
    """``python -m backend --workers 0`` on a free port, on the given database."""

    def __init__(self, folder: Path, database_url: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.database_url = database_url
        env = {
            **os.environ,
            "SWARMDECK_ADMIN_TOKEN": ADMIN_TOKEN,
            "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
            "SWARMDECK_LEASE_S": "600",
            "DATABASE_URL": database_url,
            "OMP_NUM_THREADS": "1",
        }
        self.log = (folder / "backend.log").open("wb")
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "backend",
                "--port",
                str(self.port),
                "--data-dir",
                str(folder / "data"),
                "--workers",
                "0",
            ],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise SystemExit(f"the backend exited: see {folder / 'backend.log'}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    return
            time.sleep(0.1)
        raise SystemExit("the backend did not answer /api/health within 60 s")

    @property
    def pid(self) -> int:
        return self.process.pid

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.close()


@contextlib.contextmanager
def postgres_schema() -> Iterator[str]:
    schema = "bench_" + secrets.token_hex(4)
    with psycopg.connect(POSTGRES, autocommit=True) as connection:
        connection.execute(f"CREATE SCHEMA {schema}")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(POSTGRES, autocommit=True) as connection:
            connection.execute(f"DROP SCHEMA {schema} CASCADE")


# ------------------------------------------------------------------------------ helpers
def admin() -> dict[str, str]:
    return {"Authorization": f"Bearer {ADMIN_TOKEN}"}


def worker() -> dict[str, str]:
    return {"Authorization": f"Bearer {WORKER_TOKEN}", "Content-Type": "application/json"}


def claimed_runs(backend: Backend, count: int, episodes: int) -> list[tuple[int, int]]:
    """``count`` new runs, each claimed by its own bench worker: (run id, attempt)."""
    out = []
    with httpx.Client(base_url=backend.url, timeout=30) as http:
        for i in range(count):
            body = {"algo": "maddpg", "seed": i, "config": {"episodes": episodes}}
            created = http.post("/api/runs", json=body, headers=admin())
            created.raise_for_status()
            claim = http.post(
                "/api/worker/claim", json={"worker_id": f"bench-{i}"}, headers=worker()
            ).json()["run"]
            assert claim["id"] == created.json()["id"], claim
            out.append((claim["id"], claim["attempt"]))
    return out


def report_body(attempt: int, steps: range, rng: random.Random) -> bytes:
    points = [{"step": s, "values": {n: rng.gauss(0.0, 1.0) for n in SERIES}} for s in steps]
    return json.dumps({"attempt": attempt, "points": points}).encode()


# ------------------------------------------------------------------------------ ingestion
def ingest(
    backend: Backend, runs: list[tuple[int, int]], episodes: int, batch: int, seconds: float
) -> dict[str, Any]:
    """Every run's ``episodes`` steps x 5 series, one client thread per run, each batch sent
    as soon as the one before is acknowledged, for at most ``seconds``; the steps not sent by
    then are written straight into the database (untimed) for the query phase."""
    rng = random.Random(0)
    bodies = {
        run_id: [
            report_body(attempt, range(start, min(start + batch, episodes)), rng)
            for start in range(0, episodes, batch)
        ]
        for run_id, attempt in runs
    }
    latencies: list[float] = []
    stored: list[int] = []
    sent = dict.fromkeys(bodies, 0)
    lock = threading.Lock()
    barrier = threading.Barrier(len(runs) + 1)
    deadline = [0.0]

    def client(run_id: int) -> None:
        with httpx.Client(base_url=backend.url, headers=worker(), timeout=60) as http:
            http.get("/api/health")  # open the connection before the clock starts
            barrier.wait()
            for body in bodies[run_id]:
                if time.perf_counter() > deadline[0]:
                    return
                t0 = time.perf_counter()
                answer = http.post(f"/api/worker/runs/{run_id}/report", content=body)
                elapsed = time.perf_counter() - t0
                answer.raise_for_status()
                with lock:
                    latencies.append(elapsed)
                    stored.append(answer.json()["stored"])
                    sent[run_id] += 1

    threads = [threading.Thread(target=client, args=(run_id,)) for run_id, _ in runs]
    for thread in threads:
        thread.start()
    watch = CpuWatch(backend.pid)
    deadline[0] = time.perf_counter() + seconds
    barrier.wait()
    t0 = time.perf_counter()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - t0
    others = watch.others()
    points = sum(stored)
    expected = sum(sent.values()) * batch * len(SERIES)
    if points != expected:
        raise SystemExit(f"ingestion stored {points} points, expected {expected}")
    filled = fill(backend.database_url, {r: sent[r] * batch for r in sent}, episodes, rng)
    return {
        "clients": len(runs),
        "batch_points": batch * len(SERIES),
        "points": points,
        "seconds": wall,
        "points_per_s": points / wall,
        "request_ms_p50": percentile(latencies, 0.5) * 1e3,
        "request_ms_p95": percentile(latencies, 0.95) * 1e3,
        "others_cpu": others,
        "filled_directly": filled,
    }


def fill(database_url: str, first: dict[int, int], episodes: int, rng: random.Random) -> int:
    """Writes steps ``first[run] .. episodes - 1`` of every series into the database itself
    (the query phase needs whole runs; this part is not a figure). Returns the points written."""
    from sqlalchemy import insert

    from db import Database
    from db.models import MetricPoint

    rows = [
        {"run_id": run_id, "series": name, "step": step, "value": rng.gauss(0.0, 1.0)}
        for run_id, start in first.items()
        for step in range(start, episodes)
        for name in SERIES
    ]
    if rows:
        database = Database(database_url)
        try:
            with database.write() as session:
                session.connection().execute(insert(MetricPoint), rows)
        finally:
            database.dispose()
    return len(rows)


# ------------------------------------------------------------------------------ queries
def query(backend: Backend, run_ids: list[int], rounds: int) -> dict[str, Any]:
    """p50/p95 of one run's downsampled series, and of all runs fetched at once."""
    path = "/api/runs/{}/metrics?max_points=2000"
    single: list[float] = []
    together: list[float] = []
    returned = 0
    watch = CpuWatch(backend.pid)
    with httpx.Client(base_url=backend.url, headers=admin(), timeout=60) as http:
        for run_id in run_ids:  # warm-up, and check the answer's shape
            body = http.get(path.format(run_id)).json()
            assert set(body["series"]) == set(SERIES), body["series"].keys()
            returned = max(returned, *(len(s["step"]) for s in body["series"].values()))
        for i in range(rounds):
            t0 = time.perf_counter()
            http.get(path.format(run_ids[i % len(run_ids)])).raise_for_status()
            single.append(time.perf_counter() - t0)

    async def fetch_all(http: httpx.AsyncClient) -> float:
        t0 = time.perf_counter()
        answers = await asyncio.gather(*(http.get(path.format(r)) for r in run_ids))
        for answer in answers:
            answer.raise_for_status()
        return time.perf_counter() - t0

    async def rounds_together() -> None:
        limits = httpx.Limits(max_connections=len(run_ids))
        async with httpx.AsyncClient(
            base_url=backend.url, headers=admin(), timeout=60, limits=limits
        ) as http:
            await fetch_all(http)
            for _ in range(max(1, rounds // len(run_ids))):
                together.append(await fetch_all(http))

    asyncio.run(rounds_together())
    return {
        "runs": len(run_ids),
        "points_per_series_returned": returned,
        "one_run_ms_p50": percentile(single, 0.5) * 1e3,
        "one_run_ms_p95": percentile(single, 0.95) * 1e3,
        "all_runs_ms_p50": percentile(together, 0.5) * 1e3,
        "all_runs_ms_p95": percentile(together, 0.95) * 1e3,
        "others_cpu": watch.others(),
    }


# ------------------------------------------------------------------------------ live
def live_run(backend: Backend, viewers: int) -> tuple[int, int, list[str]]:
    """A claimed run in an experiment, and a share link of it for each viewer (the backend
    holds at most ``max_sockets_per_token`` live sockets per token)."""
    with httpx.Client(base_url=backend.url, headers=admin(), timeout=30) as http:
        body = {"name": "bench live", "algos": ["maddpg"], "seeds": [0]}
        experiment = http.post("/api/experiments", json=body)
        experiment.raise_for_status()
        run_id = experiment.json()["runs"][0]["id"]
        claim = http.post(
            "/api/worker/claim", json={"worker_id": "bench-live"}, headers=worker()
        ).json()["run"]
        assert claim["id"] == run_id, claim
        share = f"/api/experiments/{experiment.json()['id']}/share"
        tokens = [http.post(share).json()["token"] for _ in range(viewers)]
    return run_id, claim["attempt"], tokens


async def open_viewers(backend: Backend, run_id: int, tokens: list[str]) -> list[ClientConnection]:
    address = backend.url.replace("http", "ws") + f"/api/runs/{run_id}/live?token="
    viewers = []
    for token in tokens:  # one after another, as browsers arrive
        viewer = await connect(address + token, open_timeout=30, max_size=2**24)
        hello = json.loads(await viewer.recv())
        assert hello["type"] == "hello", hello
        viewers.append(viewer)
    return viewers


async def live(
    backend: Backend, run_id: int, attempt: int, tokens: list[str], reports: int, read: bool
) -> dict[str, Any]:
    """Reports of one step each, 20 ms apart; latency from the send to each viewer's receipt.

    With ``read=False`` the viewers never read: the server's bounded queues must hold."""
    viewers = len(tokens)
    sockets = await open_viewers(backend, run_id, tokens)
    sent: dict[int, float] = {}
    received: list[float] = []
    dropped = 0

    async def watch(viewer: ClientConnection) -> None:
        nonlocal dropped
        seen = 0
        with contextlib.suppress(Exception):
            async for raw in viewer:
                now = time.perf_counter()
                for message in json.loads(raw)["messages"]:
                    dropped += message.get("dropped", 0)
                    if message["type"] != "points":
                        continue
                    for point in message["points"]:
                        received.append(now - sent[point["step"]])
                        seen += 1
                if seen >= reports:
                    return

    readers = [asyncio.create_task(watch(v)) for v in sockets] if read else []
    rss_before = rss_mb(backend.pid)[0]
    rng = random.Random(1)
    base = 10_000_000 * (viewers + (0 if read else 1))  # fresh steps for every phase
    watch_cpu = CpuWatch(backend.pid)
    async with httpx.AsyncClient(base_url=backend.url, headers=worker(), timeout=30) as http:
        await http.get("/api/health")
        for i in range(reports):
            step = base + i
            body = report_body(attempt, range(step, step + 1), rng)
            sent[step] = time.perf_counter()
            answer = await http.post(f"/api/worker/runs/{run_id}/report", content=body)
            answer.raise_for_status()
            await asyncio.sleep(0.02)
    if readers:
        await asyncio.wait(readers, timeout=30)
    rss_held, peak = rss_mb(backend.pid)
    still_open = sum(v.state is State.OPEN for v in sockets)
    for viewer in sockets:
        await viewer.close()
    for task in readers:
        task.cancel()
    return {
        "viewers": viewers,
        "reading": read,
        "reports": reports,
        "deliveries": len(received),
        "expected_deliveries": viewers * reports if read else 0,
        "dropped": dropped,
        "still_open": still_open,
        "latency_ms_p50": percentile(received, 0.5) * 1e3 if received else None,
        "latency_ms_p95": percentile(received, 0.95) * 1e3 if received else None,
        "latency_ms_max": max(received) * 1e3 if received else None,
        "rss_mb_before": rss_before,
        "rss_mb_held": rss_held,
        "rss_mb_peak": peak,
        "others_cpu": watch_cpu.others(),
    }


# ------------------------------------------------------------------------------ phases
def sqlite_settings(path: Path) -> dict[str, Any]:
    """What the file says, and the per-connection pragmas the backend applies (db/engine.py)."""
    from db.engine import SQLITE_PRAGMAS

    connection = sqlite3.connect(path)
    try:
        journal = connection.execute("PRAGMA journal_mode").fetchone()[0]
        page_size = connection.execute("PRAGMA page_size").fetchone()[0]
    finally:
        connection.close()
    return {
        "sqlite_version": sqlite3.sqlite_version,
        "journal_mode (file)": journal,
        "page_size": page_size,
        "backend_pragmas": list(SQLITE_PRAGMAS),
        "file_mb": path.stat().st_size / 1e6,
        "wal_mb": (path.with_name(path.name + "-wal").stat().st_size / 1e6)
        if path.with_name(path.name + "-wal").exists()
        else 0.0,
    }


def sync_cost(folder: Path, transactions: int) -> dict[str, dict[str, float]]:
    """What ``synchronous`` costs on this disk, with sqlite3 alone (no server): the median ms
    of a transaction holding one report's 2,500-row insert, and of a one-row update (a
    heartbeat), under NORMAL and under FULL, in WAL mode. The two settings take turns, one
    transaction each, so that a change in the machine's load hits both alike."""
    connections = {}
    for setting in ("NORMAL", "FULL"):
        connection = sqlite3.connect(folder / f"sync-{setting.lower()}.db", isolation_level=None)
        connection.execute("PRAGMA journal_mode=WAL")
        connection.execute(f"PRAGMA synchronous={setting}")
        connection.execute(
            "CREATE TABLE points (run_id INTEGER, series TEXT, step INTEGER, value REAL, "
            "PRIMARY KEY (run_id, series, step))"
        )
        connection.execute("CREATE TABLE runs (id INTEGER PRIMARY KEY, lease REAL)")
        connection.execute("INSERT INTO runs VALUES (1, 0)")
        connections[setting] = connection
    rng = random.Random(2)
    times: dict[str, dict[str, list[float]]] = {k: {"report": [], "tiny": []} for k in connections}
    for i in range(transactions):
        rows = [(1, n, s, rng.random()) for s in range(i * 500, (i + 1) * 500) for n in SERIES]
        for setting, connection in connections.items():
            t0 = time.perf_counter()
            connection.execute("BEGIN IMMEDIATE")
            connection.executemany("INSERT OR IGNORE INTO points VALUES (?, ?, ?, ?)", rows)
            connection.execute("COMMIT")
            t1 = time.perf_counter()
            connection.execute("BEGIN IMMEDIATE")
            connection.execute("UPDATE runs SET lease = ? WHERE id = 1", (float(i),))
            connection.execute("COMMIT")
            times[setting]["report"].append(t1 - t0)
            times[setting]["tiny"].append(time.perf_counter() - t1)
    for connection in connections.values():
        connection.close()
    return {
        setting: {
            "report_txn_ms": percentile(t["report"], 0.5) * 1e3,
            "tiny_txn_ms": percentile(t["tiny"], 0.5) * 1e3,
        }
        for setting, t in times.items()
    }


def bench_database(name: str, database_url: str, folder: Path, args: argparse.Namespace) -> Any:
    log(f"{name}: starting the backend")
    backend = Backend(folder, database_url)
    out: dict[str, Any] = {"database": name}
    try:
        runs = claimed_runs(backend, args.runs, args.episodes)
        log(f"{name}: ingesting {args.runs} x {args.episodes} x {len(SERIES)} points")
        out["ingest"] = ingest(backend, runs, args.episodes, args.batch, args.ingest_seconds)
        log(f"{name}: {out['ingest']['points_per_s']:,.0f} points/s; querying")
        out["query"] = query(backend, [r for r, _ in runs], args.query_rounds)
        if args.live:
            run_id, attempt, tokens = live_run(backend, args.viewers)
            for viewers, read in ((1, True), (args.viewers, True), (args.viewers, False)):
                log(f"{name}: live, {viewers} viewer(s), {'reading' if read else 'not reading'}")
                phase = live(backend, run_id, attempt, tokens[:viewers], args.reports, read)
                out.setdefault("live", []).append(asyncio.run(phase))
        if name == "sqlite":
            out["sqlite"] = sqlite_settings(Path(database_url.removeprefix("sqlite:///")))
            log("sqlite: the cost of synchronous=NORMAL and FULL on this disk")
            out["sync_cost"] = sync_cost(folder, args.sync_transactions)
    finally:
        backend.stop()
    return out


def show(results: list[dict[str, Any]], info: dict[str, Any], command: str) -> None:
    print(f"# bench/server.py, {info['date']}")
    print(f"command: {command}")
    print(
        f"machine: {info['machine']['nproc']} cores ({info['machine']['cpu_model']}), "
        f"python {info['machine']['python']}, load average at start "
        f"{', '.join(f'{x:.2f}' for x in info['machine']['load_average_start'])}"
    )
    for result in results:
        if "sqlite" in result:
            s = result["sqlite"]
            print(
                f"SQLite {s['sqlite_version']}: {', '.join(s['backend_pragmas'])}; page size "
                f"{s['page_size']}; file {s['file_mb']:.1f} MB + WAL {s['wal_mb']:.1f} MB"
            )
    for result in results:
        if "sync_cost" in result:
            cost = result["sync_cost"]
            print(
                "synchronous on this disk (sqlite3 alone, WAL, medians): one report's 2,500-row "
                "transaction "
                + ", ".join(f"{k} {v['report_txn_ms']:.2f} ms" for k, v in cost.items())
                + "; a one-row transaction "
                + ", ".join(f"{k} {v['tiny_txn_ms']:.3f} ms" for k, v in cost.items())
            )
    print()
    print(
        "| database | clients | points/request | points | s | points/s | req p50 ms | "
        "req p95 ms | others' CPU | then written directly |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in results:
        i = r["ingest"]
        print(
            f"| {r['database']} | {i['clients']} | {i['batch_points']:,} | {i['points']:,} | "
            f"{i['seconds']:.2f} | {i['points_per_s']:,.0f} | {i['request_ms_p50']:.1f} | "
            f"{i['request_ms_p95']:.1f} | {i['others_cpu']:.0%} | {i['filled_directly']:,} |"
        )
    print()
    print(
        "| database | runs | points/series returned | one run p50 / p95 ms | "
        f"{results[0]['query']['runs']} runs at once p50 / p95 ms | others' CPU |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in results:
        q = r["query"]
        print(
            f"| {r['database']} | {q['runs']} | {q['points_per_series_returned']:,} | "
            f"{q['one_run_ms_p50']:.1f} / {q['one_run_ms_p95']:.1f} | "
            f"{q['all_runs_ms_p50']:.1f} / {q['all_runs_ms_p95']:.1f} | {q['others_cpu']:.0%} |"
        )
    if any("live" in r for r in results):
        print()
        print(
            "| database | viewers | reading | open at the end | deliveries | dropped | "
            "p50 / p95 / max ms | RSS before / held / peak MB | others' CPU |"
        )
        print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for r in results:
            for v in r.get("live", []):
                lat = (
                    f"{v['latency_ms_p50']:.1f} / {v['latency_ms_p95']:.1f} / "
                    f"{v['latency_ms_max']:.1f}"
                    if v["latency_ms_p50"] is not None
                    else "—"
                )
                print(
                    f"| {r['database']} | {v['viewers']} | {'yes' if v['reading'] else 'no'} | "
                    f"{v['still_open']} | {v['deliveries']:,} of {v['expected_deliveries']:,} | "
                    f"{v['dropped']} | "
                    f"{lat} | {v['rss_mb_before']:.0f} / {v['rss_mb_held']:.0f} / "
                    f"{v['rss_mb_peak']:.0f} | {v['others_cpu']:.0%} |"
                )
    print()
    print("Goals (shared/design.md §6):")
    for r in results:
        i, q = r["ingest"], r["query"]
        if r["database"] == "sqlite":
            met = "met" if i["points_per_s"] >= GOAL_INGEST else "NOT met"
            print(
                f"- ingestion into SQLite: {i['points_per_s']:,.0f} points/s, goal >= 100k: {met}"
            )
        else:
            print(f"- ingestion into {r['database']}: {i['points_per_s']:,.0f} points/s (no goal)")
        met = "met" if q["all_runs_ms_p95"] <= GOAL_QUERY_MS else "NOT met"
        print(
            f"- series query on {r['database']}: p95 {q['all_runs_ms_p95']:.1f} ms for "
            f"{q['runs']} runs at once ({q['one_run_ms_p95']:.1f} ms for one), goal <= 50: {met}"
        )
        for v in r.get("live", []):
            if v["reading"]:
                met = "met" if (v["latency_ms_p95"] or 1e9) <= GOAL_LIVE_MS else "NOT met"
                print(
                    f"- report -> viewer on {r['database']}, {v['viewers']} viewer(s): p95 "
                    f"{v['latency_ms_p95']:.1f} ms, goal <= 100: {met}"
                )
            rss = v["rss_mb_peak"]
            if v["viewers"] > 1:
                met = "met" if rss <= GOAL_RSS_MB else "NOT met"
                print(
                    f"- backend with {v['viewers']} viewers "
                    f"({'reading' if v['reading'] else 'not reading'}) on {r['database']}: "
                    f"peak RSS {rss:.0f} MB, goal <= 500: {met}"
                )
    busy = [
        phase["others_cpu"]
        for r in results
        for phase in (r["ingest"], r["query"], *r.get("live", []))
        if phase["others_cpu"] > 0.10
    ]
    if busy:
        print(
            f"WARNING: other processes took up to {max(busy):.0%} of the CPUs during some "
            "phases; those figures are pessimistic."
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: small sizes")
    parser.add_argument("--no-postgres", action="store_true", help="SQLite only")
    parser.add_argument("--no-live", dest="live", action="store_false", help="skip WebSockets")
    parser.add_argument("--runs", type=int, default=4, help="runs = ingestion clients (4)")
    parser.add_argument("--episodes", type=int, default=20_000, help="steps per run (20,000)")
    parser.add_argument("--batch", type=int, default=500, help="steps per report (500)")
    parser.add_argument(
        "--ingest-seconds", type=float, default=20.0, help="longest ingestion phase (20 s)"
    )
    parser.add_argument("--query-rounds", type=int, default=40, help="timed queries (40)")
    parser.add_argument("--viewers", type=int, default=100, help="WebSocket viewers (100)")
    parser.add_argument("--reports", type=int, default=200, help="live reports per phase")
    parser.add_argument(
        "--sync-transactions", type=int, default=200, help="per synchronous setting (200)"
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes, args.query_rounds, args.viewers, args.reports = 2_000, 10, 10, 20
        args.sync_transactions = 20
    info = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "args": vars(args) | {"json": str(args.json) if args.json else None},
    }
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-server-") as tmp:
        folder = Path(tmp)
        (folder / "sqlite").mkdir()
        url = f"sqlite:///{folder / 'sqlite' / 'bench.db'}"
        results.append(bench_database("sqlite", url, folder / "sqlite", args))
        if not args.no_postgres:
            try:
                with postgres_schema() as pg_url:
                    (folder / "postgresql").mkdir()
                    results.append(
                        bench_database("postgresql", pg_url, folder / "postgresql", args)
                    )
            except psycopg.OperationalError as err:
                log(f"PostgreSQL at {POSTGRES} unreachable, skipped: {err}")
    show(results, info, " ".join([Path(sys.executable).name, *sys.argv]))
    if args.json:
        args.json.write_text(json.dumps({**info, "results": results}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
