"""The trainer and the command line: smoke runs, checkpoints, resume, bad arguments."""

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import torch

from swarmdeck.algos import LEARNERS
from swarmdeck.cli import main
from swarmdeck.train import TrainSpec, train
from tests.support import wait_for

TINY = [
    "--set",
    "n_envs=8",
    "--set",
    "max_steps=20",
    "--set",
    "warmup_transitions=64",
    "--set",
    "batch_size=32",
    "--set",
    "buffer_size=2000",
    "--set",
    "hidden=16",
    "--set",
    "checkpoint_every=8",
]


class Recorder:
    def __init__(self, first_index: int = 0, stop_after: int | None = None) -> None:
        self.first_index = first_index
        self.stop_after = stop_after
        self.episodes: list[dict[str, float]] = []
        self.trajectories: list[tuple[int, list[dict[str, Any]]]] = []
        self.checkpoints: list[int] = []

    def episode(self, index: int, metrics: dict[str, float]) -> None:
        assert index == self.first_index + len(self.episodes)
        self.episodes.append(metrics)

    def trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        self.trajectories.append((episode, frames))

    def checkpoint(self, episode: int, path: Path) -> None:
        self.checkpoints.append(episode)

    def should_stop(self) -> bool:
        return self.stop_after is not None and len(self.episodes) >= self.stop_after

    def resumed(self, episode: int) -> None:
        assert episode == self.first_index


def tiny(algo: str, out: Path, episodes: int = 24, **extra: Any) -> TrainSpec:
    overrides = {
        "n_envs": 8,
        "max_steps": 20,
        "warmup_transitions": 64,
        "batch_size": 32,
        "buffer_size": 2000,
        "hidden": 16,
        "checkpoint_every": 8,
        "episodes": episodes,
        **extra,
    }
    return TrainSpec(
        algo=algo, scenario="3a2o", seed=3, overrides=overrides, out=out, trajectory_every=8
    )


@pytest.mark.parametrize("algo", sorted(LEARNERS))
def test_smoke_run_through_the_command_line(
    algo: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    torch.set_num_threads(2)  # the run's --threads sets it (to the suite's own 1)
    code = main(
        [
            "train",
            "--algo",
            algo,
            "--episodes",
            "16",
            "--seed",
            "1",
            "--out",
            str(tmp_path),
            "--quiet",
            "--threads",
            "1",
            *TINY,
        ]
    )
    assert code == 0
    assert torch.get_num_threads() == 1
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 16
    assert summary["updates"] > 0
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 16
    first = json.loads(lines[0])
    assert {"reward", "tec", "capture_rate", "efficiency", "env_steps"} <= set(first)
    assert "critic_loss" in json.loads(lines[-1])  # updates had started by the end
    assert all(math.isfinite(json.loads(line)["reward"]) for line in lines)
    assert (tmp_path / "checkpoint.pt").exists()
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["algo_config"]["n_envs"] == 8
    assert config["env_config"]["max_steps"] == 20


@pytest.mark.parametrize(
    ("algo", "extra"),
    [
        *((algo, {}) for algo in sorted(LEARNERS)),
        ("maddpg", {"zone_penalty_ramp": 0.5}),
        ("maddpg", {"threat_shield": True, "shield_fade": 0.75}),
        ("cmd-maddpg", {"zone_replay_share": 0.25}),
        ("cmd-maddpg", {"shared_actor": True}),
        ("cmd-maddpg", {"planner_imitation": 1.0}),  # the planner's memory is checkpointed
        ("cmd-maddpg", {"shared_critic": True, "zone_critic": True, "priority_replay": 0.6}),
        # TD3's options with n-step targets (whose window the checkpoint must keep)
        # (and prioritized replay, whose priorities the checkpoint must keep).
        (
            "maddpg",
            {
                "twin_critics": True,
                "target_noise": 0.2,
                "policy_delay": 2,
                "n_step": 3,
                "priority_replay": 0.6,
            },
        ),
        (
            "cmd-maddpg",
            {
                "twin_critics": True,
                "policy_delay": 3,
                "n_step": 4,
                "zone_replay_share": 0.25,
                "zone_penalty_ramp": 0.5,
                "zone_critic": True,
            },
        ),
    ],
)
def test_resumed_run_equals_an_uninterrupted_one(
    algo: str, extra: dict[str, Any], tmp_path: Path
) -> None:
    whole = Recorder()
    train(tiny(algo, tmp_path / "whole", episodes=32, **extra), whole)
    first = Recorder(stop_after=16)  # interrupted after 16 episodes (a checkpoint is at 16)
    train(tiny(algo, tmp_path / "split", episodes=32, **extra), first)
    assert len(first.episodes) == 16
    rest = Recorder(first_index=16)
    train(tiny(algo, tmp_path / "split", episodes=32, **extra), rest, resume=True)
    split = first.episodes + rest.episodes
    keys = ["reward", "tec", "capture_rate", "efficiency", "path_length", "critic_loss"]
    assert len(split) == len(whole.episodes) == 32
    for a, b in zip(whole.episodes, split, strict=True):
        assert [a.get(k) for k in keys] == pytest.approx([b.get(k) for k in keys], rel=1e-5)


class StopsAfterSteps(Recorder):
    """Asks to stop after a number of steps (the loop asks once per step), mid-episode."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def should_stop(self) -> bool:
        self.steps -= 1
        return self.steps < 0


@pytest.mark.parametrize("algo", sorted(LEARNERS))
def test_a_run_stopped_mid_episode_resumes_exactly_from_its_stop_checkpoint(
    algo: str, tmp_path: Path
) -> None:
    whole = Recorder()
    train(tiny(algo, tmp_path / "whole", episodes=32), whole)
    # 30 steps: the first 8 episodes (20 steps each, 8 envs) are done and checkpointed, the
    # next 8 are 10 steps in.
    first = StopsAfterSteps(30)
    spec = tiny(algo, tmp_path / "split", episodes=32)
    spec.checkpoint_on_stop = True
    summary = train(spec, first)
    assert summary["episodes"] == len(first.episodes) == 8
    assert first.checkpoints == [8, 8]  # the periodic one, then the one on stop
    state = torch.load(tmp_path / "split/checkpoint.pt", weights_only=True)
    assert state["transitions"] == 30 * 8  # mid-episode, not the checkpoint at episode 8
    rest = Recorder(first_index=8)
    train(spec, rest, resume=True)
    split = first.episodes + rest.episodes
    keys = ["reward", "tec", "capture_rate", "efficiency", "path_length", "critic_loss"]
    assert len(split) == len(whole.episodes) == 32
    for a, b in zip(whole.episodes, split, strict=True):
        assert [a.get(k) for k in keys] == pytest.approx([b.get(k) for k in keys], rel=1e-5)


def test_a_stopped_run_writes_no_checkpoint_unless_asked(tmp_path: Path) -> None:
    stopped = StopsAfterSteps(30)
    train(tiny("maddpg", tmp_path, episodes=32), stopped)
    assert stopped.checkpoints == [8]  # the periodic one only (the worker's choice)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["episodes"] == 8
    assert state["transitions"] == 20 * 8


def test_ctrl_c_stops_the_command_line_run_with_a_checkpoint_to_resume(tmp_path: Path) -> None:
    metrics = tmp_path / "metrics.jsonl"
    command = [sys.executable, "-m", "swarmdeck.cli", "train", "--algo", "cmd-maddpg"]
    command += ["--episodes", "100000", "--out", str(tmp_path), "--quiet", *TINY]
    command += ["--set", "checkpoint_every=100000"]  # no periodic one: only the stop's
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    try:
        wait_for(
            lambda: metrics.exists() and len(metrics.read_text().splitlines()) >= 100,
            timeout=120,
            what="100 episodes trained (the reporter writes them 100 at a time)",
        )
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C at a terminal sends
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130
    assert "stopping after this step and writing a checkpoint" in err
    assert "--resume" in err
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    episodes = [json.loads(line)["episode"] for line in metrics.open()]
    assert state["episodes"] == len(episodes) >= 100  # every episode reported is in it
    assert episodes == list(range(len(episodes)))
    assert "replay" in state["learner"]  # enough to resume


def test_the_zone_curriculum_changes_what_the_critics_learn(tmp_path: Path) -> None:
    # The same seed and so the same first experience (the first 8 episodes, one per env, end
    # before the first update); with the ramp the updates see smaller zone penalties, so the
    # losses part. The reported reward is the environment's either way.
    runs = {}
    for ramp in (0.0, 1.0):
        recorder = Recorder()
        spec = tiny("maddpg", tmp_path / str(ramp), zone_penalty_ramp=ramp, warmup_transitions=200)
        train(spec, recorder)
        runs[ramp] = recorder.episodes
    assert [e["reward"] for e in runs[0.0][:8]] == [e["reward"] for e in runs[1.0][:8]]
    losses = [[e.get("critic_loss") for e in runs[r]] for r in (0.0, 1.0)]
    assert losses[0][-1] is not None
    assert losses[0] != losses[1]


def test_a_resumed_command_line_run_writes_each_episode_once(tmp_path: Path) -> None:
    from swarmdeck.train import FileReporter

    spec = tiny("maddpg", tmp_path, episodes=16)  # checkpoints every 8 episodes
    first = FileReporter(tmp_path, 16, quiet=True)
    train(spec, first)
    first.close()
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    # As if the run had died after episode 12: its lines past the checkpoint at 16 remain.
    with (tmp_path / "metrics.jsonl").open("a") as out:
        out.writelines(line + "\n" for line in lines[8:12])
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    state["episodes"] = 8  # pretend the last checkpoint was the one at 8
    torch.save(state, tmp_path / "checkpoint.pt")
    again = FileReporter(tmp_path, 16, quiet=True)
    train(spec, again, resume=True)
    again.close()
    episodes = [json.loads(line)["episode"] for line in (tmp_path / "metrics.jsonl").open()]
    assert episodes == list(range(16))


def test_checkpoint_round_trip_restores_the_policy(tmp_path: Path) -> None:
    from swarmdeck.train import build, load_checkpoint

    train(tiny("maddpg", tmp_path, episodes=8), Recorder())
    learner, env = build(tiny("maddpg", tmp_path, episodes=8))
    obs = env.obs.clone()
    before = learner.act(obs)
    load_checkpoint(tmp_path / "checkpoint.pt", learner, env)
    after = learner.act(obs)
    assert not torch.equal(before, after)  # the trained weights were loaded
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["episodes"] == 8


def test_a_checkpoint_from_before_a_new_episode_counter_resumes_with_it_at_zero(
    tmp_path: Path,
) -> None:
    # A run checkpointed by a version without separation_steps resumes and reports it as 0.
    train(tiny("maddpg", tmp_path, episodes=8), Recorder())
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    del state["env_state"]["ep_separation_steps"]
    torch.save(state, path)
    rest = Recorder(first_index=8)
    train(tiny("maddpg", tmp_path, episodes=16), rest, resume=True)
    assert len(rest.episodes) == 8
    assert [e["separation_steps"] for e in rest.episodes] == [0.0] * 8


def test_a_checkpoint_saves_the_replay_without_copying_it(tmp_path: Path) -> None:
    """The replay is gigabytes on the larger scenarios: a copy made to save it once doubled a
    10a5o run's memory and had it killed."""
    from swarmdeck.train import build, load_checkpoint

    train(tiny("cmd-maddpg", tmp_path, episodes=8), Recorder())
    learner, env = build(tiny("cmd-maddpg", tmp_path, episodes=8))
    load_checkpoint(tmp_path / "checkpoint.pt", learner, env)
    saved = learner.state_dict(with_replay=True)["replay"]["data"]
    for name, ring in learner.buffer.data.items():
        assert saved[name].data_ptr() == ring.data_ptr()  # the ring itself, not a copy
    # What was stored comes back, and only that: the loaded ring equals the saved one.
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    size = state["learner"]["replay"]["size"]
    assert 0 < size == learner.buffer.size < learner.buffer.capacity
    for name, ring in learner.buffer.data.items():
        assert torch.equal(ring[:size], state["learner"]["replay"]["data"][name][:size])


def test_a_resume_drops_the_line_an_interrupted_run_cut_short(tmp_path: Path) -> None:
    from swarmdeck.train import FileReporter

    whole = "".join(json.dumps({"episode": i, "reward": 1.0}) + "\n" for i in range(4))
    (tmp_path / "metrics.jsonl").write_text(whole + '{"episode": 4, "rew')  # disk was full
    (tmp_path / "trajectories.jsonl").write_text('{"episode": 0, "frames": []}\n')
    reporter = FileReporter(tmp_path, 10, quiet=True)
    reporter.resumed(2)
    reporter.close()
    kept = [json.loads(line)["episode"] for line in (tmp_path / "metrics.jsonl").open()]
    assert kept == [0, 1]


def test_trajectories_are_reported(tmp_path: Path) -> None:
    recorder = Recorder()
    train(tiny("maddpg", tmp_path, episodes=24), recorder)
    assert recorder.trajectories
    _, frames = recorder.trajectories[0]
    assert frames[0]["t"] == 0
    assert [f["t"] for f in frames] == list(range(len(frames)))
    assert len(frames[0]["uav_pos"]) == 3


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--algo", "ddpg", "--out", "x"], "invalid choice: 'ddpg'"),
        (["train", "--algo", "maddpg", "--out", "x", "--set", "n_drones=3"], "n_drones"),
        (["train", "--algo", "maddpg", "--out", "x", "--set", "gamma=2"], "gamma"),
        (["train", "--algo", "maddpg", "--out", "x", "--set", "n_uavs=0"], "n_uavs"),
        (["train", "--algo", "maddpg", "--out", "x", "--set", "lr"], "field=value"),
        (["train", "--algo", "maddpg", "--out", "x", "--episodes", "0"], "episodes"),
        (["train", "--algo", "maddpg", "--out", "x", "--scenario", "9a9o"], "9a9o"),
        (["train", "--algo", "maddpg", "--out", "x", "--threads", "0"], "threads"),
    ],
)
def test_bad_arguments_exit_non_zero_naming_the_problem(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    argv = [str(out) if arg == "x" else arg for arg in argv]
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = int(exit_.code or 0)
    assert code != 0
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing was started
