"""``shield_fade``: the threat shield fades out over the end of training (a curriculum)."""

from pathlib import Path

import pytest
import torch

from swarmdeck.algos.common import shield_fade_share
from swarmdeck.cli import main
from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.train import train
from tests.algos.test_train import Recorder, tiny


def test_the_fade_holds_then_falls_linearly_to_zero_over_the_last_fraction() -> None:
    fade = shield_fade_share  # the training loop's schedule
    assert [fade(p, 0.5) for p in (0.0, 0.25, 0.5, 0.75, 1.0)] == [1.0, 1.0, 1.0, 0.5, 0.0]
    assert fade(0.9, 0.0) == 1.0  # no fade
    assert fade(0.0, 1.0) == 1.0
    assert fade(0.5, 1.0) == 0.5


def full_speed_flight(env: UAVSwarmEnv, steps: int) -> list[tuple[bool, float, float]]:
    """(shielded, tec, shield_steps) of each episode that ends in ``steps`` steps of random
    full-speed flight (the draw is read while the episode runs)."""
    gen = torch.Generator().manual_seed(0)
    ended: list[tuple[bool, float, float]] = []
    for _ in range(steps):
        on = env.state["shield_on"].clone()
        actions = torch.rand(env.n_envs, 3, 2, generator=gen) * 2 - 1
        actions[..., 0] = 1.0
        out = env.step(actions)
        if out.episode is not None:
            for i in out.done.nonzero().squeeze(1).tolist():
                tec, cuts = out.episode["tec"][i].item(), out.episode["shield_steps"][i].item()
                assert out.episode["shielded"][i].item() == float(on[i])
                ended.append((bool(on[i]), tec, cuts))
    return ended


def test_a_lowered_share_unshields_the_new_episodes_and_a_raised_one_shields_them_again() -> None:
    env = make("3a2o", n_envs=200, seed=5, threat_shield=True, max_steps=50)
    assert env.shield_share == 1.0
    full = full_speed_flight(env, 50)  # the first episodes, all shielded
    assert all(on for on, _, _ in full)
    assert sum(t for _, t, _ in full) == 0.0
    env.set_shield_share(0.0)
    assert bool(env.state["shield_on"].all())  # the episodes under way keep their draw
    free = full_speed_flight(env, 100)[200:]  # the episodes begun after the change
    assert free
    assert not any(on for on, _, _ in free)
    assert sum(t for _, t, _ in free) > 0
    assert sum(c for _, _, c in free) == 0.0
    env.set_shield_share(1.0)
    again = full_speed_flight(env, 100)[200:]
    assert again
    assert all(on for on, _, _ in again)
    assert sum(t for _, t, _ in again) == 0.0
    assert sum(c for _, _, c in again) > 0


@pytest.mark.parametrize("share", [-0.1, 1.5, True, "half"])
def test_a_bad_share_is_refused_naming_it(share: object) -> None:
    env = make("3a2o", n_envs=2, seed=0, threat_shield=True)
    with pytest.raises(ValueError, match="shield_share"):
        env.set_shield_share(share)  # type: ignore[arg-type]
    assert env.shield_share == 1.0


def test_a_faded_run_unshields_some_of_its_last_episodes_and_none_before(tmp_path: Path) -> None:
    recorder = Recorder()
    train(tiny("maddpg", tmp_path, episodes=64, threat_shield=True, shield_fade=0.5), recorder)
    shielded = [e["shielded"] for e in recorder.episodes]
    # The 8 envs end their 20-step episodes together, and each batch of new episodes draws
    # the shield at the share set from the episodes finished before: 1 up to episode 32 of
    # 64, so episodes 0-47 all fly shielded; episodes 48-55 draw at 0.75, 56-63 at 0.5.
    assert shielded[:48] == [1.0] * 48
    assert 0.0 in shielded[48:]


def test_an_unfaded_run_flies_every_episode_shielded(tmp_path: Path) -> None:
    recorder = Recorder()
    train(tiny("maddpg", tmp_path, episodes=16, threat_shield=True), recorder)
    assert [e["shielded"] for e in recorder.episodes] == [1.0] * 16
    plain = Recorder()
    train(tiny("maddpg", tmp_path / "plain", episodes=8), plain)
    assert [e["shielded"] for e in plain.episodes] == [0.0] * 8


def test_a_fade_without_the_shield_is_refused_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["train", "--algo", "cmd-maddpg", "--out", str(out), "--set", "shield_fade=0.5"]
    assert main(argv) != 0
    assert "shield_fade" in capsys.readouterr().err
    assert not out.exists()
