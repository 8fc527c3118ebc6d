"""The dashboard's browser figures, measured in Debian's Chromium against a real backend.

    .venv/bin/python bench/frontend_bench.py [--runs 1000] [--chart-runs 10] [--points 20000]
                                             [--latency-points 100] [--repeats 5] [--json PATH]

One run of this script measures (shared/design.md §6, issue "Browser dashboard"):

1. Runs list: 1,000 runs in the database; the time from navigation start to the runs table
   of all 1,000 runs on screen (the app's ``swarmdeck:runs-rendered`` mark, then the next
   presented frame), median and max of ``--repeats`` fresh page loads, with the /api/runs
   fetch's share of it. The table is windowed (the rows near the view are in the DOM); the
   bench scrolls to its end and checks that the last run is there. Budget: <= 1 s.
2. Compare chart: 10 runs x 20,000 episodes (reported through the worker API, so stored and
   served as real runs are), opened at 20,000 points per run with every seed drawn (16 series
   of 20,000 points, 320,000 in all). Each of 40 wheel-zoom steps and 60 drag-pan steps is
   timed from the input event to the next presented frame; long tasks (> 50 ms) during the
   interaction are counted. Budget: "pans and zooms without stalls" (no step over 100 ms).
3. Point-to-screen latency: the bench acts as the run's worker and reports one point every
   100 ms; the run page records, for each point, when its batch arrived on the WebSocket and
   the presented frame after the chart drew it. Budget: <= 100 ms from arrival to screen; the
   worker-report-to-screen time (clocks of one machine) is printed beside it.

It starts its own server (``python -m backend``, SQLite in a temporary folder, no local worker)
and needs the built front end (``make frontend``) and /usr/bin/chromium (``make chromium``).
Progress goes to stderr, the report (markdown) to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from machine import cpu_model, free_port, log, percentile
from playwright.sync_api import Browser, Page, sync_playwright

ROOT = Path(__file__).resolve().parents[1]
DIST = ROOT / "frontend" / "dist" / "index.html"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
ADMIN = "bench-admin-token-" + "a" * 24
WORKER = "bench-worker-token-" + "w" * 24
USER_HEADERS = {"Authorization": f"Bearer {ADMIN}"}
WORKER_HEADERS = {"Authorization": f"Bearer {WORKER}"}
TINY = {"n_envs": 2, "max_steps": 20, "warmup_transitions": 40, "batch_size": 16}
REPORT_BATCH = 2500  # points per worker report (under the 1 MB body limit)
# The compare runs report only what their chart shows: ingestion through the API stores about
# 7,000 values/s on SQLite here (see docs/benchmarks.md), so 7 series of 200,000 points would
# take minutes.
CHART_SERIES = ("reward", "env_steps", "wall_s")


class Server:
    """The backend on a free port with no local worker: this script is the worker."""

    def __init__(self, folder: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "SWARMDECK_ADMIN_TOKEN": ADMIN,
            "SWARMDECK_WORKER_TOKEN": WORKER,
            "SWARMDECK_LEASE_S": "3600",
            "OMP_NUM_THREADS": "1",
        }
        env.pop("DATABASE_URL", None)
        self.log = (folder / "server.log").open("w")
        self.process = subprocess.Popen(
            [
                *(sys.executable, "-m", "backend", "--port", str(self.port)),
                *("--data-dir", str(folder / "data"), "--workers", "0"),
            ],
            cwd=ROOT,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        self.stop()
        raise SystemExit("the backend did not start: " + (folder / "server.log").read_text())

    def stop(self) -> None:
        os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
        self.log.close()


class Worker:
    """Claims runs and reports points through the worker API, as a real worker does."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.client = httpx.Client(base_url=url, headers=WORKER_HEADERS, timeout=60)

    def claim(self) -> tuple[int, int]:
        out = self.client.post("/api/worker/claim", json={"worker_id": "bench"}).json()
        assert out["run"], "nothing queued to claim"
        return int(out["run"]["id"]), int(out["run"]["attempt"])

    def report(self, run_id: int, attempt: int, points: list[dict[str, Any]]) -> None:
        body = {"attempt": attempt, "points": points, "frames": []}
        response = self.client.post(f"/api/worker/runs/{run_id}/report", json=body)
        response.raise_for_status()

    def finish(self, run_id: int, attempt: int) -> None:
        body = {"attempt": attempt, "status": "succeeded", "summary": {"bench": True}}
        self.client.post(f"/api/worker/runs/{run_id}/finish", json=body).raise_for_status()


def synthetic_point(
    episode: int, algo: str, seed: int, rng: random.Random, only: tuple[str, ...] = ()
) -> dict[str, Any]:
    """A learning curve that looks like one: rising reward, falling collisions, noise."""
    rate = 1 - math.exp(-episode / (4000 if algo == "cmd-maddpg" else 6000))
    point: dict[str, Any] = {
        "step": episode,
        "values": {
            "reward": -10 + 9 * rate + rng.gauss(0, 1.5) + 0.2 * seed,
            "tec": max(0.0, rng.gauss(2 * (1 - rate), 0.5)),
            "capture_rate": min(1.0, max(0.0, rate + rng.gauss(0, 0.1))),
            "uav_conflicts": max(0.0, rng.gauss(1 - rate, 0.3)),
            "efficiency": min(1.0, max(0.0, 0.8 * rate + rng.gauss(0, 0.05))),
            "env_steps": float((episode + 1) * 20),
            "wall_s": episode * 0.01,
        },
    }
    if only:
        point["values"] = {k: v for k, v in point["values"].items() if k in only}
    return point


def chromium(playwright: Any) -> Browser:
    browser: Browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    return browser


def signed_in_page(browser: Browser) -> Page:
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    context.add_init_script(f"localStorage.setItem('swarmdeck.token', {json.dumps(ADMIN)})")
    return context.new_page()


# ----------------------------------------------------------------------------- runs list
RUNS_RENDERED_JS = """
window.__rendered = new Promise((resolve) => {
  window.addEventListener("swarmdeck:runs-rendered", (event) => {
    const marked = performance.now();
    requestAnimationFrame(() => requestAnimationFrame(() =>
      resolve({rows: event.detail.rows, marked, painted: performance.now()})));
  }, {once: true});
});
"""


def bench_runs_list(browser: Browser, url: str, n_runs: int, repeats: int) -> dict[str, Any]:
    loads = []
    for _ in range(repeats):
        page = signed_in_page(browser)
        page.context.add_init_script(RUNS_RENDERED_JS)
        page.goto(f"{url}/?per=1000")
        result = page.evaluate("window.__rendered")
        fetch_ms, fetched_at = page.evaluate(
            """() => performance.getEntriesByType("resource")
                .filter(e => e.name.includes("/api/runs?"))
                .map(e => [e.responseEnd - e.startTime, e.responseEnd])[0] ?? [null, null]"""
        )
        rows = int(page.locator("table.runs").get_attribute("data-rows") or 0)
        assert rows == min(n_runs, 1000) == result["rows"], (rows, result)
        # The list is windowed: check that scrolling to its end shows its last run.
        page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        page.wait_for_timeout(200)
        last = page.evaluate(
            """() => [...document.querySelectorAll("table.runs tbody tr[data-id]")].pop()
                ?.getBoundingClientRect().bottom <= innerHeight"""
        )
        assert last, "the last row is not on screen after scrolling to the end"
        heights = page.evaluate(
            """() => [...new Set([...document.querySelectorAll("table.runs tbody tr[data-id]")]
                .map(r => r.getBoundingClientRect().height))]"""
        )
        assert heights == [37], heights
        loads.append(
            {
                "painted_ms": result["painted"],
                "fetch_ms": fetch_ms,
                # from the response's last byte to the rows on screen: the page's own work
                "render_ms": result["painted"] - fetched_at if fetched_at else None,
            }
        )
        page.context.close()
    painted = [x["painted_ms"] for x in loads]
    fetched = [x["fetch_ms"] for x in loads if x["fetch_ms"] is not None]
    rendered = [x["render_ms"] for x in loads if x["render_ms"] is not None]
    return {
        "rows": min(n_runs, 1000),
        "median_ms": statistics.median(painted),
        "max_ms": max(painted),
        "fetch_median_ms": statistics.median(fetched) if fetched else None,
        "render_median_ms": statistics.median(rendered) if rendered else None,
        "loads": loads,
    }


# ----------------------------------------------------------------------------- compare chart
STEP_JS = """
async ([kind, count, dx]) => {
  const over = document.querySelector(".compare-chart .u-over");
  const rect = over.getBoundingClientRect();
  const x = rect.left + rect.width / 2, y = rect.top + rect.height / 2;
  const frame = () => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  const times = [];
  if (kind === "pan") over.dispatchEvent(new MouseEvent("mousedown",
      {clientX: x, clientY: y, button: 0, bubbles: true}));
  for (let i = 0; i < count; i++) {
    const t0 = performance.now();
    if (kind === "zoom") {
      over.dispatchEvent(new WheelEvent("wheel", {clientX: x + (i % 5) * 20, clientY: y,
        deltaY: i < count / 2 ? -100 : 100, bubbles: true, cancelable: true}));
    } else {
      window.dispatchEvent(new MouseEvent("mousemove",
        {clientX: x + dx * Math.sin(i / 6), clientY: y, bubbles: true}));
    }
    await frame();
    times.push(performance.now() - t0);
  }
  if (kind === "pan") window.dispatchEvent(new MouseEvent("mouseup", {bubbles: true}));
  return times;
}
"""

LONG_TASKS_JS = """
window.__long = [];
new PerformanceObserver((list) => {
  for (const e of list.getEntries()) window.__long.push(e.duration);
}).observe({type: "longtask", buffered: false});
"""


def ingest_compare_runs(url: str, n_runs: int, points: int) -> int:
    seeds = list(range(n_runs // 2))
    body = {
        "name": "bench compare",
        "algos": ["maddpg", "cmd-maddpg"],
        "seeds": seeds,
        "config": {**TINY, "episodes": points},
    }
    experiment = httpx.post(f"{url}/api/experiments", json=body, headers=USER_HEADERS).json()
    worker = Worker(url)
    runs = {r["id"]: r for r in experiment["runs"]}
    started = time.perf_counter()
    for _ in runs:
        run_id, attempt = worker.claim()
        run = runs[run_id]
        rng = random.Random(run_id)
        for first in range(0, points, REPORT_BATCH):
            batch = [
                synthetic_point(e, run["algo"], run["seed"], rng, CHART_SERIES)
                for e in range(first, min(first + REPORT_BATCH, points))
            ]
            worker.report(run_id, attempt, batch)
        worker.finish(run_id, attempt)
    elapsed = time.perf_counter() - started
    values = n_runs * points * len(CHART_SERIES)
    log(
        f"ingested {n_runs} runs x {points} points x {len(CHART_SERIES)} series in "
        f"{elapsed:.1f} s ({values / elapsed:,.0f} values/s)"
    )
    return int(experiment["id"])


def bench_compare(browser: Browser, url: str, experiment_id: int, points: int) -> dict[str, Any]:
    page = signed_in_page(browser)
    page.context.add_init_script(LONG_TASKS_JS)
    started = time.perf_counter()
    page.goto(f"{url}/experiments/{experiment_id}?points={points}&seeds=1&band=minmax")
    page.wait_for_function(
        f"() => Number(document.querySelector('.compare-chart')?.dataset.points) === {points}",
        timeout=120_000,
    )
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    load_s = time.perf_counter() - started
    series = page.evaluate("Number(document.querySelector('.compare-chart').dataset.series)")
    page.evaluate("window.__long = []")
    zoom = page.evaluate(STEP_JS, ["zoom", 40, 0])
    pan = page.evaluate(STEP_JS, ["pan", 60, 300])
    long_tasks = page.evaluate("window.__long")
    page.context.close()
    steps = zoom + pan
    return {
        "points_per_run": points,
        "series": int(series),
        "load_s": load_s,
        "zoom_p50_ms": percentile(zoom, 0.5),
        "zoom_p95_ms": percentile(zoom, 0.95),
        "zoom_max_ms": max(zoom),
        "pan_p50_ms": percentile(pan, 0.5),
        "pan_p95_ms": percentile(pan, 0.95),
        "pan_max_ms": max(pan),
        "steps_over_100ms": sum(1 for t in steps if t > 100),
        "long_tasks": len(long_tasks),
        "long_task_max_ms": max(long_tasks, default=0.0),
    }


# ----------------------------------------------------------------------------- latency
DRAWN_JS = """
window.__drawn = [];
window.addEventListener("swarmdeck:point-drawn", (e) => window.__drawn.push({
  ...e.detail, drawnEpochMs: performance.timeOrigin + e.detail.drawnAt}));
"""


def bench_latency(browser: Browser, url: str, n_points: int) -> dict[str, Any]:
    run = httpx.post(
        f"{url}/api/runs",
        json={"algo": "cmd-maddpg", "config": {**TINY, "episodes": n_points + 10}},
        headers=USER_HEADERS,
    ).json()
    worker = Worker(url)
    run_id, attempt = worker.claim()
    assert run_id == run["id"], "another run was queued before the latency run"
    rng = random.Random(0)
    worker.report(run_id, attempt, [synthetic_point(0, "cmd-maddpg", 0, rng)])
    page = signed_in_page(browser)
    page.context.add_init_script(DRAWN_JS)
    page.goto(f"{url}/runs/{run_id}")
    page.wait_for_function("document.querySelector('.conn')?.dataset.state === 'live'")
    page.wait_for_function("Number(document.querySelector('#points-info')?.dataset.points) >= 1")
    page.wait_for_timeout(500)
    sent: dict[int, float] = {}
    for episode in range(1, n_points + 1):
        sent[episode] = time.time() * 1000
        worker.report(run_id, attempt, [synthetic_point(episode, "cmd-maddpg", 0, rng)])
        time.sleep(0.1)
    page.wait_for_timeout(1000)
    drawn = page.evaluate("window.__drawn")
    page.context.close()
    worker.finish(run_id, attempt)
    browser_ms = [d["drawnAt"] - d["receivedAt"] for d in drawn if d["step"] in sent]
    end_to_end = [d["drawnEpochMs"] - sent[d["step"]] for d in drawn if d["step"] in sent]
    return {
        "points": n_points,
        "drawn": len(browser_ms),
        "browser_p50_ms": percentile(browser_ms, 0.5),
        "browser_p95_ms": percentile(browser_ms, 0.95),
        "browser_max_ms": max(browser_ms, default=math.nan),
        "report_to_screen_p50_ms": percentile(end_to_end, 0.5),
        "report_to_screen_p95_ms": percentile(end_to_end, 0.95),
    }


# ----------------------------------------------------------------------------- main
def create_runs(url: str, n_runs: int) -> None:
    """``n_runs`` queued runs, as experiments of both algorithms x 100 seeds."""
    made = 0
    while made < n_runs:
        left = n_runs - made
        algos = ["maddpg", "cmd-maddpg"] if left >= 2 else ["maddpg"]
        seeds = list(range(min(100, left // len(algos))))
        body = {
            "name": f"list {made}",
            "algos": algos,
            "seeds": seeds,
            "config": {**TINY, "episodes": 200},
        }
        out = httpx.post(f"{url}/api/experiments", json=body, headers=USER_HEADERS, timeout=120)
        out.raise_for_status()
        made += len(out.json()["runs"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--chart-runs", type=int, default=10)
    parser.add_argument("--points", type=int, default=20000)
    parser.add_argument("--latency-points", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if not DIST.exists():
        raise SystemExit("frontend/dist is not built: make frontend")
    if not Path(CHROMIUM).exists():
        raise SystemExit("/usr/bin/chromium is missing: make chromium")
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder, sync_playwright() as playwright:
        server = Server(Path(folder))
        browser = chromium(playwright)
        try:
            # Claims take the oldest queued run: the chart's and the latency run come first.
            log("compare chart: ingesting runs")
            experiment_id = ingest_compare_runs(server.url, args.chart_runs, args.points)
            log("latency: one point every 100 ms")
            latency = bench_latency(browser, server.url, args.latency_points)
            log("compare chart: zoom and pan")
            compare = bench_compare(browser, server.url, experiment_id, args.points)
            log(f"runs list: creating {args.runs} runs")
            create_runs(server.url, args.runs - args.chart_runs - 1)
            runs_list = bench_runs_list(browser, server.url, args.runs, args.repeats)
            chromium_version = browser.version
        finally:
            browser.close()
            server.stop()
    figures = {
        "machine": {
            "cpu_model": cpu_model(),
            "nproc": len(os.sched_getaffinity(0)),
            "chromium": chromium_version,
            "load_average_start": list(load),
        },
        "runs_list": runs_list,
        "compare_chart": compare,
        "latency": latency,
    }
    print(render(figures))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


def ok(good: bool) -> str:
    return "yes" if good else "**no**"


def render(f: dict[str, Any]) -> str:
    m, r, c, lat = f["machine"], f["runs_list"], f["compare_chart"], f["latency"]
    fetch = f"{r['fetch_median_ms']:.0f} ms" if r["fetch_median_ms"] is not None else "n/a"
    render_ms = f"{r['render_median_ms']:.0f} ms" if r["render_median_ms"] is not None else "n/a"
    lines = [
        f"Machine: {m['nproc']} cores, {m['cpu_model']}; Chromium {m['chromium']} headless "
        f"(software rendering); load average at start {m['load_average_start'][0]:.2f}.",
        "",
        "| what | figure | budget | met |",
        "|---|---|---|---|",
        f"| runs list, {r['rows']:,} rows: navigation start to painted (median of "
        f"{len(r['loads'])} loads; max) | {r['median_ms']:.0f} ms ({r['max_ms']:.0f} ms) | "
        f"≤ 1 s | {ok(r['max_ms'] <= 1000)} |",
        f"| … of which GET /api/runs?limit=1000 (server and transfer) / the page's rendering "
        f"after the response (median) | {fetch} / {render_ms} | — | — |",
        f"| compare chart, {c['series']} series × {c['points_per_run']:,} points: open to drawn "
        f"| {c['load_s']:.2f} s | — | — |",
        f"| wheel zoom, input to next frame (p50 / p95 / max of 40) | {c['zoom_p50_ms']:.0f} / "
        f"{c['zoom_p95_ms']:.0f} / {c['zoom_max_ms']:.0f} ms | no stall (≤ 100 ms) | "
        f"{ok(c['zoom_max_ms'] <= 100)} |",
        f"| drag pan, input to next frame (p50 / p95 / max of 60) | {c['pan_p50_ms']:.0f} / "
        f"{c['pan_p95_ms']:.0f} / {c['pan_max_ms']:.0f} ms | no stall (≤ 100 ms) | "
        f"{ok(c['pan_max_ms'] <= 100)} |",
        f"| long tasks (> 50 ms) while zooming and panning | {c['long_tasks']} "
        f"(longest {c['long_task_max_ms']:.0f} ms) | 0 | {ok(c['long_tasks'] == 0)} |",
        f"| new point: WebSocket arrival to presented frame (p50 / p95 / max of "
        f"{lat['drawn']}) | {lat['browser_p50_ms']:.0f} / {lat['browser_p95_ms']:.0f} / "
        f"{lat['browser_max_ms']:.0f} ms | ≤ 100 ms | {ok(lat['browser_p95_ms'] <= 100)} |",
        f"| worker report sent to presented frame (p50 / p95) | "
        f"{lat['report_to_screen_p50_ms']:.0f} / {lat['report_to_screen_p95_ms']:.0f} ms | "
        f"— | — |",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
