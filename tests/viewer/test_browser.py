"""The viewer's page in real (headless) Chromium: the panel and a drawn battlefield."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.viewer.browser import chromium_available, screenshot
from tests.viewer.conftest import Backend, fake_episode, running_viewer

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(not chromium_available(), reason="no /usr/bin/chromium on this machine"),
]


def test_the_page_draws_the_battlefield_live(backend: Backend, tmp_path: Path) -> None:
    run = backend.create_run(algo="cmd-maddpg")
    attempt = backend.claim(run["id"])
    backend.report(run["id"], attempt, range(8))
    frames = fake_episode(n_uavs=3, n_targets=3, n_threats=2, steps=200, seed=4)
    with running_viewer(backend, run["id"]) as url:
        text = screenshot(
            url,
            tmp_path / "viewer.png",
            settle_s=0.5,
            # Sent once the page is open: the viewer must show it through the live stream.
            when_ready=lambda: backend.report(run["id"], attempt, frames={7: frames}),
            then_text="episode 7",
            pause=True,
        )
    assert f"swarmdeck run {run['id']}" in text
    assert "cmd-maddpg" in text
    assert "Global reward" in text
    pixels = np.asarray(Image.open(tmp_path / "viewer.png").convert("RGB")).astype(int)
    pixels = pixels[:, : pixels.shape[1] - 420]  # the scene, left of the GUI panel's charts
    red, green, blue = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    threat_red = (red > 180) & (green < 120) & (blue < 120)
    target_cyan = (red < 160) & (green > 170) & (blue > 170) & (abs(green - blue) < 40)
    assert threat_red.sum() > 200, "no threat zone drawn"
    assert target_cyan.sum() > 100, "no target drawn"
