"""The training loop: batched envs, a learner, and a reporter that hears about progress.

``train(TrainSpec, reporter)`` runs one training run to its episode budget, calling the
reporter with every finished episode's metrics, a trajectory of one environment now and then,
and every checkpoint. The command line's reporter writes files; the server's worker sends the
same calls to the backend. Nothing here knows about the server.
"""

import json
import signal
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

import torch

from swarmdeck.algos import LEARNERS, learner_config, planner_imitation
from swarmdeck.algos.classical import ClassicalPlanner
from swarmdeck.algos.common import exploration_std, ramp, shield_fade_share
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.allocator import keep_freed_memory
from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.metrics import ACCUMULATORS
from swarmdeck.signals import stop_signals_handled

CHECKPOINT = "checkpoint.pt"


class Reporter(Protocol):
    """What a training run tells the outside world."""

    def episode(self, index: int, metrics: dict[str, float]) -> None:
        """One finished episode (index from 0) with its env metrics and training figures."""

    def trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        """The frames (env snapshots) of one whole episode of environment 0."""

    def checkpoint(self, episode: int, path: Path) -> None:
        """A checkpoint was written after ``episode`` episodes."""

    def should_stop(self) -> bool:
        """True when the run has been cancelled."""

    def resumed(self, episode: int) -> None:
        """The run continues from a checkpoint after ``episode`` episodes: whatever was
        reported past it (by the interrupted run) is reported again from here."""


@dataclass
class TrainSpec:
    """One run: algorithm + scenario + overrides + seed, and where its files go."""

    algo: str
    scenario: str = "3a2o"
    seed: int = 0
    overrides: dict[str, Any] = field(default_factory=dict)
    out: Path = Path("runs/latest")
    trajectory_every: int = 100
    #: Write a checkpoint when the reporter stops the run early (Ctrl-C on the command
    #: line), so that ``--resume`` loses nothing. The worker leaves it off: a cancelled run
    #: is not resumed, a stopping worker's grace is 10 s where a large run's checkpoint
    #: holds gigabytes of replay, and the backend resumes from the last periodic one.
    checkpoint_on_stop: bool = False


class FileReporter:
    """Writes metrics.jsonl, trajectories.jsonl and prints a one-line progress bar."""

    def __init__(self, out: Path, total_episodes: int, quiet: bool = False) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.metrics = (out / "metrics.jsonl").open("a")
        self.trajectories = (out / "trajectories.jsonl").open("a")
        self.total = total_episodes
        self.quiet = quiet
        self.start = time.perf_counter()
        self.recent: list[dict[str, float]] = []
        self.stop_requested = False

    def episode(self, index: int, metrics: dict[str, float]) -> None:
        self.metrics.write(json.dumps({"episode": index, **metrics}) + "\n")
        self.recent = [*self.recent[-99:], metrics]
        if (index + 1) % 100 == 0:
            self.metrics.flush()
        if not self.quiet and (index + 1) % 100 == 0:
            mean = {k: sum(m[k] for m in self.recent) / len(self.recent) for k in self.recent[0]}
            print(
                f"\repisode {index + 1}/{self.total}  reward {mean['reward']:8.2f}  "
                f"TEC {mean['tec']:.3f}  capture {mean['capture_rate']:.2f}  "
                f"{mean['transitions_per_s']:8.0f} transitions/s",
                end="",
                flush=True,
            )

    def trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        self.trajectories.write(json.dumps({"episode": episode, "frames": frames}) + "\n")

    def checkpoint(self, episode: int, path: Path) -> None:
        self.metrics.flush()
        self.trajectories.flush()

    def should_stop(self) -> bool:
        return self.stop_requested

    def resumed(self, episode: int) -> None:
        """Drop the lines past the checkpoint, which the resumed run writes again, and a
        last line cut short when the interrupted run died mid-write (a full disk, a kill)."""
        for handle in (self.metrics, self.trajectories):
            handle.flush()
            path = Path(handle.name)
            lines = path.read_text().splitlines(keepends=True)
            if lines and not lines[-1].endswith("\n"):
                lines.pop()
            kept = [line for line in lines if json.loads(line)["episode"] < episode]
            handle.seek(0)
            handle.truncate()
            handle.writelines(kept)
            handle.flush()

    def close(self) -> None:
        if not self.quiet:
            print()
        self.metrics.close()
        self.trajectories.close()


@contextmanager
def stop_on_interrupt(reporter: FileReporter, name: str) -> Iterator[None]:
    """While inside, the first Ctrl-C (SIGINT) or SIGTERM asks the run to stop after its
    current step, and a second Ctrl-C interrupts at once (KeyboardInterrupt). With
    ``TrainSpec.checkpoint_on_stop`` the stopped run resumes exactly where it stopped."""

    def on_signal(signum: int, frame: FrameType | None) -> None:
        reporter.stop_requested = True
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print(
            f"\n{name}: stopping after this step and writing a checkpoint (--resume continues "
            "from it); Ctrl-C again to quit at once",
            file=sys.stderr,
            flush=True,
        )

    with stop_signals_handled(on_signal):
        yield


def build(spec: TrainSpec) -> tuple[MADDPG, UAVSwarmEnv]:
    """The learner and the batched env of a run, from its spec (bad fields raise ValueError)."""
    keep_freed_memory()  # the updates' churn of tensors reuses the heap (swarmdeck.allocator)
    config, env_overrides = learner_config(spec.algo, spec.overrides)
    env = make(
        spec.scenario,
        n_envs=config.n_envs,
        device=config.device,
        seed=spec.seed,
        **{**env_overrides, **config.env_overrides()},
    )
    learner = LEARNERS[spec.algo](config, env.config, seed=spec.seed)
    return learner, env


def train(spec: TrainSpec, reporter: Reporter, resume: bool = False) -> dict[str, Any]:
    """Train to the episode budget (or until the reporter says stop: the summary's episodes
    are then fewer than the budget); returns a summary."""
    learner, env = build(spec)
    c = learner.config
    spec.out.mkdir(parents=True, exist_ok=True)
    (spec.out / "config.json").write_text(
        json.dumps(
            {
                "algo": spec.algo,
                "scenario": spec.scenario,
                "seed": spec.seed,
                "algo_config": asdict(c),
                "env_config": asdict(env.config),
            },
            indent=2,
        )
    )
    episodes, transitions, elapsed = 0, 0, 0.0
    learner.begin(env.n_envs)
    # planner_imitation: the classical planner chooses a move beside the policy each step.
    teacher = (
        planner_imitation.teacher(env.config, c.planner_imitation_assignment)
        if c.planner_imitation > 0
        else None
    )
    if resume and (spec.out / CHECKPOINT).exists():
        episodes, transitions, elapsed = load_checkpoint(
            spec.out / CHECKPOINT, learner, env, teacher
        )
        reporter.resumed(episodes)
    next_checkpoint = (episodes // c.checkpoint_every + 1) * c.checkpoint_every
    last_checkpoint = (episodes, transitions)  # what the checkpoint on disk holds, if any
    recording: list[dict[str, Any]] | None = None
    started = time.perf_counter() - elapsed
    obs = env.obs
    losses: dict[str, float] = {}
    # ALGO LOGIC (loop): act, step, store, update; report every finished episode.
    while episodes < c.episodes and not reporter.should_stop():
        std = exploration_std(c.noise_start, c.noise_end, c.noise_decay, episodes / c.episodes)
        learner.zone_penalty_scale = ramp(episodes / c.episodes, c.zone_penalty_ramp)
        learner.priority_beta = c.priority_beta + (1.0 - c.priority_beta) * episodes / c.episodes
        if c.shield_fade > 0:
            fade = shield_fade_share(episodes / c.episodes, c.shield_fade)
            env.set_shield_share(env.config.shield_share * fade)
        actions = learner.act(obs, std)
        taught = teacher.act(env) if teacher is not None else None
        out = env.step(actions)
        learner.store(obs, actions, out, taught)
        transitions += env.n_envs
        if transitions >= c.warmup_transitions and learner.buffer.size >= c.batch_size:
            for _ in range(c.updates_per_iteration):
                losses = learner.update()
        if recording is not None and not bool(out.done[0]):
            recording.append(env.snapshot(0))
        if out.episode is not None:
            wall = time.perf_counter() - started
            done = out.done.nonzero().squeeze(1).tolist()
            values = {name: value.tolist() for name, value in out.episode.items()}
            for i in done:
                if episodes >= c.episodes:
                    break
                metrics = {name: values[name][i] for name in values}
                metrics.update(losses)
                metrics.update(
                    {
                        "env_steps": transitions,
                        "wall_s": wall,
                        "noise_std": std,
                        "transitions_per_s": transitions / max(wall, 1e-9),
                    }
                )
                reporter.episode(episodes, metrics)
                if i == 0 and recording is not None:
                    reporter.trajectory(episodes, recording)
                    recording = None
                elif i == 0 and episodes % spec.trajectory_every < env.n_envs:
                    recording = [env.snapshot(0)]
                episodes += 1
            if episodes >= next_checkpoint or episodes >= c.episodes:
                path = save_checkpoint(
                    spec.out / CHECKPOINT,
                    learner,
                    env,
                    episodes,
                    transitions,
                    time.perf_counter() - started,
                    teacher,
                )
                reporter.checkpoint(episodes, path)
                last_checkpoint = (episodes, transitions)
                next_checkpoint += c.checkpoint_every
        obs = out.obs
    wall = time.perf_counter() - started
    if (
        episodes < c.episodes
        and spec.checkpoint_on_stop
        and last_checkpoint != (episodes, transitions)
    ):
        # Mid-episode is fine: the envs' and the learner's whole state is in it.
        path = save_checkpoint(
            spec.out / CHECKPOINT, learner, env, episodes, transitions, wall, teacher
        )
        reporter.checkpoint(episodes, path)
    return {
        "episodes": episodes,
        "transitions": transitions,
        "wall_s": wall,
        "updates": learner.updates,
        "transitions_per_s": transitions / max(wall, 1e-9),
    }


def save_checkpoint(
    path: Path,
    learner: MADDPG,
    env: UAVSwarmEnv,
    episodes: int,
    transitions: int,
    elapsed: float,
    teacher: ClassicalPlanner | None = None,
) -> Path:
    """Learner, replay, env state, the demonstrating planner's memory (``planner_imitation``)
    and counters: enough to resume exactly."""
    tmp = path.with_suffix(".tmp")
    torch.save(
        {
            "learner": learner.state_dict(with_replay=True),
            "acting": learner.acting_state(),
            **({"teacher": teacher.state_dict()} if teacher is not None else {}),
            "env_state": {k: v.clone() for k, v in env.state.items()},
            "env_generator": env.generator.get_state(),
            "env_obs": env.obs.clone(),
            "episodes": episodes,
            "transitions": transitions,
            "elapsed": elapsed,
        },
        tmp,
    )
    tmp.replace(path)
    return path


def drop_replay(path: Path) -> None:
    """Rewrite a finished run's checkpoint without its replay: the policy stays (``swarmdeck
    eval`` reads it), the gigabytes that only a resume needs go. A disk filled by the
    checkpoints of finished runs once killed three runs at once."""
    state = torch.load(path, weights_only=True, mmap=True)
    state["learner"].pop("replay", None)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def load_checkpoint(
    path: Path, learner: MADDPG, env: UAVSwarmEnv, teacher: ClassicalPlanner | None = None
) -> tuple[int, int, float]:
    """Restore a checkpoint written by ``save_checkpoint`` (tensors only: weights_only).
    Memory-mapped, so that the replay is read into its ring without a second copy."""
    state = torch.load(path, map_location=learner.device, weights_only=True, mmap=True)
    learner.load_state_dict(state["learner"])
    # What is kept as it was loaded (not copied into tensors of our own) is cloned off the
    # mapped file, which the next checkpoint replaces.
    learner.load_acting_state({k: v.clone() for k, v in state["acting"].items()})
    if teacher is not None and "teacher" in state:  # (it clones off the mapped file)
        teacher.load_state_dict(state["teacher"])
    env.state = {k: v.clone() for k, v in state["env_state"].items()}
    for name in ACCUMULATORS:  # a counter newer than the checkpoint starts its episodes at 0
        if name not in env.state:
            env.state[name] = torch.zeros_like(env.state["ep_reward"])
    env.generator.set_state(state["env_generator"].clone())
    env._obs = state["env_obs"].clone()
    return int(state["episodes"]), int(state["transitions"]), float(state["elapsed"])
