"""The README's pictures of the dashboard: docs/img/dashboard.png (a run page) and
docs/img/dashboard-compare.png (MADDPG vs CMD-MADDPG over 3 seeds).

    .venv/bin/python bench/frontend_screenshots.py [--episodes 150] [--seeds 3] [--out docs/img]

Starts a backend with one local worker on a temporary SQLite database, launches the
comparison through the API with a small budget, waits for it to finish, and photographs the
pages in Debian's Chromium. Needs `make frontend` and `make chromium`. Minutes, not seconds.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from frontend_bench import ADMIN, CHROMIUM, CHROMIUM_ARGS, DIST, ROOT, USER_HEADERS, WORKER
from machine import free_port, log
from playwright.sync_api import sync_playwright

BUDGET = {
    "n_envs": 2,
    "max_steps": 40,
    "warmup_transitions": 200,
    "batch_size": 64,
    "buffer_size": 20000,
    "checkpoint_every": 50,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=150)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    args = parser.parse_args()
    if not DIST.exists():
        raise SystemExit("frontend/dist is not built: make frontend")
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as folder:
        env = {
            **os.environ,
            "SWARMDECK_ADMIN_TOKEN": ADMIN,
            "SWARMDECK_WORKER_TOKEN": WORKER,
            "OMP_NUM_THREADS": "1",
        }
        env.pop("DATABASE_URL", None)
        server = subprocess.Popen(
            [
                *(sys.executable, "-m", "backend", "--port", str(port)),
                *("--data-dir", folder, "--workers", "1"),
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            for _ in range(300):
                try:
                    if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.2)
            body = {
                "name": "MADDPG vs CMD-MADDPG on 3a2o",
                "algos": ["maddpg", "cmd-maddpg"],
                "seeds": list(range(args.seeds)),
                "config": {**BUDGET, "episodes": args.episodes},
            }
            experiment = httpx.post(f"{url}/api/experiments", json=body, headers=USER_HEADERS)
            experiment.raise_for_status()
            ids = [r["id"] for r in experiment.json()["runs"]]
            log(f"training {len(ids)} runs")
            deadline = time.monotonic() + 1800
            while True:
                runs = [httpx.get(f"{url}/api/runs/{i}", headers=USER_HEADERS).json() for i in ids]
                if all(r["status"] in ("succeeded", "failed", "cancelled") for r in runs):
                    break
                if time.monotonic() > deadline:
                    raise SystemExit("the runs did not finish in 30 minutes")
                time.sleep(2)
            shoot(url, experiment.json()["id"], runs, args.out)
        finally:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(timeout=60)
    return 0


def shoot(url: str, experiment_id: int, runs: list[dict[str, object]], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    cmd = next(r for r in runs if r["algo"] == "cmd-maddpg")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 1400, "height": 900})
        context.add_init_script(f"localStorage.setItem('swarmdeck.token', '{ADMIN}')")
        page = context.new_page()
        page.goto(f"{url}/runs/{cmd['id']}")
        page.wait_for_function("() => document.querySelector('.player')?.dataset.episode")
        page.wait_for_function("() => Number(document.querySelector('.player').dataset.frame) > 12")
        page.locator("button.play").click()  # pause mid-episode: trails and headings show
        page.screenshot(path=out / "dashboard.png")
        page.goto(f"{url}/experiments/{experiment_id}?band=ci95&smooth=0.9")
        page.wait_for_function(
            "() => Number(document.querySelector('.compare-chart')?.dataset.points) > 10"
        )
        page.wait_for_timeout(1500)
        page.screenshot(path=out / "dashboard-compare.png", full_page=True)
        browser.close()
    log(f"wrote {out / 'dashboard.png'} and {out / 'dashboard-compare.png'}")


if __name__ == "__main__":
    raise SystemExit(main())
