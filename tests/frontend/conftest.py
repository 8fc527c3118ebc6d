"""Fixtures of the dashboard tests: the built front end, a real backend with a local worker,
Debian's Chromium driven by Playwright, and the folder the screenshots go to."""

import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, sync_playwright

from tests.support import start_backend, stop_group

ROOT = Path(__file__).resolve().parents[2]
FRONTEND = ROOT / "frontend"
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
ADMIN_TOKEN = "admin-token-for-dashboard-tests-" + "a" * 16
WORKER_TOKEN = "worker-token-for-dashboard-tests-" + "w" * 16
# A run small enough to train in seconds on 2 cores (episodes are set per test).
TINY = {
    "n_envs": 2,
    "max_steps": 20,
    "warmup_transitions": 40,
    "batch_size": 16,
    "buffer_size": 5000,
    "checkpoint_every": 10,
}


def _newest(paths: list[Path]) -> float:
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


def _run(command: list[str]) -> None:
    done = subprocess.run(command, cwd=FRONTEND, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{' '.join(command)} failed:\n{done.stdout}\n{done.stderr}"


@pytest.fixture(scope="session")
def node_modules() -> Path:
    """frontend/node_modules from the lockfile (what `make frontend` does, for a bare pytest)."""
    if shutil.which("npm") is None:
        pytest.fail("npm is not installed (Node 20+ is needed for the dashboard)")
    stamp = FRONTEND / "node_modules" / ".installed"
    if _newest([stamp]) < _newest([FRONTEND / "package-lock.json", FRONTEND / "package.json"]):
        _run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"])
        stamp.touch()
    return FRONTEND / "node_modules"


@pytest.fixture(scope="session")
def built_frontend(node_modules: Path) -> Path:
    """frontend/dist, rebuilt when a source is newer than the last build."""
    stamp = FRONTEND / "dist" / ".built"
    sources = [p for p in (FRONTEND / "src").rglob("*") if p.is_file()]
    sources += [FRONTEND / n for n in ("index.html", "package-lock.json", "vite.config.ts")]
    if _newest([stamp]) < _newest(sources):
        _run(["npm", "run", "--silent", "build"])
        stamp.touch()
    return FRONTEND / "dist"


@pytest.fixture(scope="module")
def server(built_frontend: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``python -m backend`` on SQLite with one local worker, serving the built dashboard."""
    folder = tmp_path_factory.mktemp("dashboard-server")
    env = {
        **os.environ,
        "SWARMDECK_ADMIN_TOKEN": ADMIN_TOKEN,
        "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
        "SWARMDECK_LEASE_S": "10",
        "OMP_NUM_THREADS": "1",
    }
    env.pop("DATABASE_URL", None)
    process, url = start_backend(folder / "data", folder / "server.log", env, workers=1)
    try:
        yield url
    finally:
        stop_group(process)


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    """Debian's Chromium, headless (`make test` installs it; Playwright downloads nothing)."""
    if not CHROMIUM.exists():
        pytest.fail("/usr/bin/chromium is missing: `make chromium` (apt-get install chromium)")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    """tests/frontend/artifacts: the screenshots (gitignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
