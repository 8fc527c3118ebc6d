"""Recording episodes, the scripted pursuit policy and the battlefield pictures."""

import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from torch import Tensor

from swarmdeck.env import make, render
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.render import pursuit_policy, record_episode, render_frames, render_png

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def random_policy(seed: int) -> Callable[[UAVSwarmEnv], Tensor]:
    generator = torch.Generator().manual_seed(seed)

    def policy(env: UAVSwarmEnv) -> Tensor:
        return torch.rand(env.n_envs, env.n_uavs, 2, generator=generator) * 2 - 1

    return policy


def place(
    env: UAVSwarmEnv,
    b: int,
    i: int,
    pos: tuple[float, float],
    heading: float,
    goal: tuple[float, float],
) -> None:
    """Put UAV i of env b at ``pos`` with ``heading``, its assigned target's fuzzy position at
    ``goal`` (the state is env-minor: see swarmdeck.env.dynamics)."""
    j = int(env.assignment[b, i])
    env.state["uav_pos"][:, i, b] = torch.tensor(pos)
    env.state["uav_heading"][i, b] = heading
    env.state["fuzzy_target_pos"][:, j, b] = torch.tensor(goal)


# ------------------------------------------------------------------------- pursuit_policy
def test_pursuit_shape_and_range() -> None:
    env = make("5a5o", n_envs=4, seed=0)
    actions = pursuit_policy(env)
    assert actions.shape == (4, 5, 2)
    assert actions.dtype == torch.float32
    assert bool(((actions >= -1) & (actions <= 1)).all())
    assert bool((actions[..., 0] == 1).all())  # full speed


def test_pursuit_matches_per_uav_reference() -> None:
    env = make("5a5o", n_envs=3, seed=1)
    for _ in range(7):
        env.step(pursuit_policy(env))
    actions = pursuit_policy(env)
    rate = env.config.uav_max_turn_rate
    for b in range(env.n_envs):
        snap = env.snapshot(b)
        for i in range(env.n_uavs):
            x, y = snap["uav_pos"][i]
            gx, gy = snap["fuzzy_target_pos"][snap["assignment"][i]]
            error = math.atan2(gy - y, gx - x) - snap["uav_heading"][i]
            error = math.atan2(math.sin(error), math.cos(error))
            expected = max(-1.0, min(1.0, error / rate))
            assert float(actions[b, i, 1]) == pytest.approx(expected, abs=1e-4)


def test_pursuit_turn_directions() -> None:
    env = make("3a2o", n_envs=2, seed=0)
    rate = env.config.uav_max_turn_rate
    place(env, 0, 0, (0.0, 0.0), 0.0, (0.5, 0.0))  # straight ahead
    place(env, 0, 1, (0.0, -0.5), 0.0, (0.0, 0.0))  # 90 degrees to the left
    place(env, 0, 2, (0.5, 0.5), 0.0, (0.5 + math.cos(0.1), 0.5 + math.sin(0.1)))  # a bit left
    place(env, 1, 0, (0.0, 0.0), math.pi / 2, (0.5, 0.5))  # 45 degrees to the right
    # Heading just below +pi, target just past -pi: a small left turn, not a full circle.
    place(env, 1, 1, (0.5, 0.0), math.pi - 0.05, (0.5 - math.cos(0.05), -math.sin(0.05)))
    place(env, 1, 2, (0.0, 0.5), math.pi / 2, (0.0, 0.0))  # straight behind: turn by pi
    turn = pursuit_policy(env)[..., 1]
    assert float(turn[0, 0]) == pytest.approx(0.0, abs=1e-5)
    assert float(turn[0, 1]) == pytest.approx(1.0)
    assert float(turn[0, 2]) == pytest.approx(0.1 / rate, abs=1e-4)
    assert float(turn[1, 0]) == pytest.approx(-1.0)
    assert float(turn[1, 1]) == pytest.approx(0.1 / rate, abs=1e-4)
    assert abs(float(turn[1, 2])) == pytest.approx(1.0)


def test_pursuit_captures_more_than_random() -> None:
    def mean_capture_rate(policy: Callable[[UAVSwarmEnv], Tensor]) -> float:
        env = make("3a2o", n_envs=16, seed=0, auto_reset=False, max_steps=150)
        rate = torch.zeros(16)
        ended = torch.zeros(16, dtype=torch.bool)
        while not bool(ended.all()):
            out = env.step(policy(env))
            new = out.done & ~ended  # a finished env keeps stepping: take its first end
            if out.episode is not None:
                rate = torch.where(new, out.episode["capture_rate"], rate)
            ended |= out.done
        return float(rate.mean())

    pursuit = mean_capture_rate(pursuit_policy)
    chance = mean_capture_rate(random_policy(0))
    assert pursuit >= 0.9
    assert chance <= 0.5
    assert pursuit > chance + 0.4


# ------------------------------------------------------------------------- record_episode
@pytest.mark.parametrize("env_index", [0, 1])
def test_record_truncated_episode(env_index: int) -> None:
    env = make("3a2o", n_envs=2, seed=0, auto_reset=False, max_steps=20)
    frames = record_episode(env, random_policy(1), env_index=env_index)
    assert frames[0]["t"] == 0
    assert [f["t"] for f in frames] == list(range(21))  # 20 steps + the initial frame
    assert int(env.t[env_index]) == 20  # stopped at the episode's end
    assert any(frames[-1]["target_alive"])  # random flight: truncated, not terminated
    assert len(frames[0]["uav_pos"]) == 3
    assert len(frames[0]["threat_pos"]) == 2


def test_record_matches_episode_length() -> None:
    def make_env() -> UAVSwarmEnv:
        return make("3a2o", n_envs=2, seed=0, auto_reset=False, max_steps=150)

    env = make_env()
    frames = record_episode(env, pursuit_policy, env_index=1)
    # The same seeded run stepped by hand gives the episode's length.
    twin = make_env()
    while True:
        out = twin.step(pursuit_policy(twin))
        if bool(out.done[1]):
            assert out.episode is not None
            length = int(out.episode["episode_length"][1])
            break
    assert length < 150  # pursuit captures everything before the step limit
    assert len(frames) == length + 1
    assert [f["t"] for f in frames] == list(range(length + 1))
    assert not any(frames[-1]["target_alive"])
    assert any(frames[-2]["target_alive"])
    assert frames[-1] == twin.snapshot(1)


def test_record_max_frames() -> None:
    env = make("3a2o", n_envs=1, seed=0, auto_reset=False, max_steps=20)
    frames = record_episode(env, pursuit_policy, max_frames=5)
    assert [f["t"] for f in frames] == [0, 1, 2, 3, 4]
    assert (
        len(record_episode(make("3a2o", seed=0, auto_reset=False), pursuit_policy, max_frames=1))
        == 1
    )


def test_record_rejects_bad_use() -> None:
    with pytest.raises(ValueError, match="auto_reset=False"):
        record_episode(make("3a2o", n_envs=1, seed=0), pursuit_policy)
    env = make("3a2o", n_envs=2, seed=0, auto_reset=False, max_steps=5)
    with pytest.raises(ValueError, match="env_index"):
        record_episode(env, pursuit_policy, env_index=2)
    with pytest.raises(ValueError, match="max_frames"):
        record_episode(env, pursuit_policy, max_frames=0)
    record_episode(env, pursuit_policy)
    with pytest.raises(ValueError, match="already ended"):
        record_episode(env, pursuit_policy)
    env.reset()
    assert len(record_episode(env, pursuit_policy)) == 6


# -------------------------------------------------------------------------------- pictures
def read_png(path: Path) -> Tensor:
    """Assert ``path`` is a readable PNG of a sensible size; its (H, W, 3) RGB in 0..255."""
    image = pytest.importorskip("matplotlib.image")
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    pixels = torch.from_numpy(image.imread(path))
    height, width, channels = pixels.shape
    assert height >= 500
    assert width >= 500
    assert channels in (3, 4)
    return (pixels[..., :3] * 255).round().to(torch.int64)


def n_colours(rgb: Tensor) -> int:
    return int(torch.unique(rgb.reshape(-1, 3), dim=0).shape[0])


def n_pixels_of(rgb: Tensor, colour: str) -> int:
    """Pixels within a small tolerance of ``colour`` ("#RRGGBB")."""
    want = torch.tensor([int(colour[k : k + 2], 16) for k in (1, 3, 5)])
    return int(((rgb - want).abs().max(-1).values <= 3).sum())


def test_render_frames_writes_png(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    env = make("5a5o", n_envs=1, seed=3, auto_reset=False, max_steps=40)
    frames = record_episode(env, pursuit_policy)
    path = render_frames(frames, env.config, tmp_path / "sub" / "battle.png", title="test")
    assert path == tmp_path / "sub" / "battle.png"
    rgb = read_png(path)
    assert n_colours(rgb) > 50
    assert any(frames[-1]["target_alive"])
    assert not all(frames[-1]["target_alive"])
    # The UAVs' orange and the live targets' cyan discs are drawn (a disc covers some 500 to
    # 1000 pixels; the legend's markers about 150).
    assert n_pixels_of(rgb, render.UAV_FILL) > 300 * 5
    assert n_pixels_of(rgb, render.TARGET_FILL) > 500 * sum(frames[-1]["target_alive"])


def test_render_png_one_frame(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    env = make("3a2o", n_envs=2, seed=0)
    path = render_png(env, str(tmp_path / "now.png"), env_index=1)
    assert isinstance(path, Path)
    rgb = read_png(path)
    assert n_colours(rgb) > 50
    assert n_pixels_of(rgb, render.UAV_FILL) > 300 * 3
    assert n_pixels_of(rgb, render.TARGET_FILL) > 500 * 3


def test_render_frames_needs_frames(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="frames"):
        render_frames([], make("3a2o").config, tmp_path / "x.png")


def test_missing_matplotlib_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    env = make("3a2o", n_envs=1, seed=0)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError, match=r"pip install swarmdeck\[viz\]"):
        render_png(env, tmp_path / "x.png")


def test_import_does_not_load_matplotlib() -> None:
    code = "import sys, swarmdeck.env.render; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
