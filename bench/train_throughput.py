"""Training throughput: our trainer's transitions/s and updates/s beside AgileRL's MADDPG.

    .venv/bin/python bench/train_throughput.py [--quick] [--no-peer] [--json PATH]

Four measurements, all on the CPU under ``torch.set_num_threads(1)`` (``--threads``):

1. Our trainer (``swarmdeck.train.train``, with a reporter that only keeps the trainer's own
   clock) on ``3a2o`` with the default MaddpgConfig (Table 1: batch 1024, lr 0.01, n_envs 128,
   one update per parallel step: an update-to-data ratio of 1/128) and the default
   CmdMaddpgConfig. Each runs in a child process for ``--warmup-episodes`` (untimed: the
   first updates wait for ``warmup_transitions``), then ``--episodes`` more are timed: env
   transitions per second (acting, stepping, storing and updating included), gradient updates
   per second, and the wall time of the Table 1 budget (``episodes`` of the config, 20,000),
   *extrapolated* from the slice's seconds per episode.
2. The peer, AgileRL's MADDPG (``peer_maddpg_agilerl.py``, run by ``.venv-peer/bin/python``),
   on the same environment with the same widths, batch, learning rates, replay capacity,
   n_envs and update-to-data ratio, timed over the same slice in the same invocation; and the
   time of one ``learn()`` beside one of our ``update()``.
3. The time of one ``update()`` (all agents' critic and actor gradient step, batch 1024,
   sampling and soft updates included) against the number of UAVs, 3, 5, 10 and 20, with
   ``n_targets = n_uavs`` set on ``3a2o``, for both algorithms, and its growth against N.
4. The trainer's peak RSS (``getrusage``) on ``3a2o`` with the default replay: after the slice,
   and after filling the replay to capacity (as the budget's 2M transitions do) and writing a
   checkpoint with it, as the trainer does every ``checkpoint_every`` episodes.

``--variant FIELD=VALUE`` (repeatable: one variant of them all) also times 1, 3 and 4 for
both trainers with those config fields, in the same run, each row beside its default one
(e.g. ``--variant update_dtype=bfloat16``).

The share of the CPUs other processes took while each figure was timed is measured from
/proc/stat and printed; the machine has 2 cores, and the figures in docs/benchmarks.md were
taken while another job kept one of them busy.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from machine import cpu_times, log, machine, others_share

from swarmdeck import train as trainer
from swarmdeck.algos import CONFIGS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.config import field_types, parse_assignment
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv

ROOT = Path(__file__).resolve().parent.parent
PEER_PYTHON = ROOT / ".venv-peer" / "bin" / "python"
PEER_SCRIPT = Path(__file__).resolve().parent / "peer_maddpg_agilerl.py"
SCENARIO = "3a2o"
ALGOS = ("maddpg", "cmd-maddpg")
THREADS = 1
WARMUP_EPISODES = 256
SLICE_EPISODES = 1024
UAV_COUNTS = (3, 5, 10, 20)
SCALING_BUFFER = 8192
"""Replay capacity of the update-time runs (the update's cost does not depend on it, and
20 UAVs at the default million transitions would not fit in memory)."""
REPEATS = 3
BUSY_WARN = 0.60
"""Share of the CPUs taken by others above which a figure is flagged: the one core the other
job holds is 50%."""
GOAL_BUDGET_S = 180.0
GOAL_PEER_RATIO = 20.0
GOAL_RSS_BYTES = 4 * 2**30
GIB = 2**30


# ------------------------------------------------------------- 1 and 4: the trainer itself
@dataclass
class Mark:
    """The trainer's counters after a step on which episodes ended."""

    wall_s: float
    transitions: int
    episodes: int
    updates: int


class Clock:
    """A reporter that keeps the trainer's own clock and counters and does nothing else."""

    def __init__(self, warmup: int) -> None:
        self.warmup = warmup
        self.marks: list[Mark] = []
        self.learner: MADDPG | None = None
        self.cpu_start: tuple[float, float, float] | None = None

    def episode(self, index: int, metrics: dict[str, float]) -> None:
        assert self.learner is not None
        mark = Mark(metrics["wall_s"], int(metrics["env_steps"]), index + 1, self.learner.updates)
        if self.cpu_start is None and mark.episodes >= self.warmup:
            self.cpu_start = cpu_times()
        if self.marks and self.marks[-1].transitions == mark.transitions:
            self.marks[-1] = mark  # several episodes end on one step: keep the step's last
        else:
            self.marks.append(mark)

    def trajectory(self, episode: int, frames: list[dict[str, Any]]) -> None:
        pass

    def checkpoint(self, episode: int, path: Path) -> None:
        pass

    def should_stop(self) -> bool:
        return False

    def resumed(self, episode: int) -> None:
        pass


def variant_fields(algo: str, pairs: list[str]) -> dict[str, Any]:
    """``--variant`` pairs as typed config (or environment) fields of ``algo``."""
    types = {**field_types(EnvConfig), **field_types(CONFIGS[algo])}
    return dict(parse_assignment(pair, types) for pair in pairs)


def label(algo: str, pairs: list[str]) -> str:
    """A trainer row's name: the algorithm, and the variant's fields if any."""
    return " ".join([algo, *pairs])


def trainer_slice(
    algo: str, warmup: int, episodes: int, full_checkpoint: bool, variant: list[str]
) -> dict[str, Any]:
    """Train ``warmup + episodes`` episodes with the default config (and the ``variant``
    fields); time the last ``episodes``.

    Runs in a child process of its own, so that its peak RSS is the trainer's alone."""
    clock = Clock(warmup)
    built: list[tuple[MADDPG, UAVSwarmEnv]] = []
    build = trainer.build

    def keep_build(spec: trainer.TrainSpec) -> tuple[MADDPG, UAVSwarmEnv]:
        # The reporter reads the learner's update count; the RSS check needs learner and env.
        learner, env = build(spec)
        clock.learner = learner
        built.append((learner, env))
        return learner, env

    trainer.build = keep_build
    config = CONFIGS[algo]()
    with tempfile.TemporaryDirectory() as out:
        spec = trainer.TrainSpec(
            algo=algo,
            scenario=SCENARIO,
            overrides={"episodes": warmup + episodes, **variant_fields(algo, variant)},
            out=Path(out),
        )
        trainer.train(spec, clock)
        others = others_share(clock.cpu_start)
        slice_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        learner, env = built[0]
        start = next(m for m in clock.marks if m.episodes >= warmup)
        end = clock.marks[-1]
        buffer = learner.buffer  # a tree before the successor store (train_ab.py) has no nbytes
        replay_bytes = buffer.nbytes if hasattr(buffer, "nbytes") else buffer.table.nbytes
        full_rss = None
        if full_checkpoint:
            # As late in the budget: every replay row written, and a checkpoint that holds it.
            learner.buffer.table.normal_()
            learner.buffer.size = learner.buffer.capacity
            path = Path(out) / "full.pt"
            trainer.save_checkpoint(path, learner, env, end.episodes, end.transitions, 0.0)
            path.unlink()
            full_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    wall = end.wall_s - start.wall_s
    return {
        "algo": algo,
        "slice_episodes": end.episodes - start.episodes,
        "slice_transitions": end.transitions - start.transitions,
        "slice_updates": end.updates - start.updates,
        "slice_s": wall,
        "transitions_per_s": (end.transitions - start.transitions) / wall,
        "updates_per_s_in_training": (end.updates - start.updates) / wall,
        "s_per_episode": wall / (end.episodes - start.episodes),
        "budget_episodes": config.episodes,
        "budget_s_extrapolated": config.episodes * wall / (end.episodes - start.episodes),
        "others_cpu": others,
        "replay_bytes": replay_bytes,
        "buffer_size": config.buffer_size,
        "peak_rss_slice_bytes": slice_rss,
        "peak_rss_full_replay_checkpoint_bytes": full_rss,
        "n_envs": config.n_envs,
        "batch_size": config.batch_size,
        "updates_per_iteration": config.updates_per_iteration,
        "hidden": config.hidden,
        "actor_params_per_agent": params_per_agent(learner.actor, learner.n_agents),
        "critic_params_per_agent": params_per_agent(learner.critic, learner.n_agents),
        "swarmdeck_source": trainer.__file__,  # which tree's code ran (bench/train_ab.py)
    }


def params_per_agent(module: torch.nn.Module, n_agents: int) -> int:
    return sum(p.numel() for p in module.parameters()) // n_agents


def run_child(argv: list[str], python: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run a measurement in a child process; its last stdout line is its JSON result."""
    done = subprocess.run(
        [str(python), *argv], capture_output=True, text=True, env=env, cwd=ROOT, check=False
    )
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-5:]
        raise RuntimeError(f"exit {done.returncode}: " + " | ".join(tail))
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


# ------------------------------------------------------------------ 3: update time vs N
def update_time(
    algo: str, n_uavs: int, seconds: float, variant: list[str]
) -> tuple[list[float], float | None]:
    """Seconds per ``update()`` of each of ``REPEATS`` timed runs, and others' CPU share."""
    overrides = {
        "n_uavs": n_uavs,
        "n_targets": n_uavs,
        "buffer_size": SCALING_BUFFER,
        **variant_fields(algo, variant),
    }
    learner, env = trainer.build(
        trainer.TrainSpec(algo=algo, scenario=SCENARIO, overrides=overrides)
    )
    learner.begin(env.n_envs)
    obs = env.obs
    while learner.buffer.size < learner.buffer.capacity:  # real transitions to sample from
        actions = learner.act(obs, 0.3)
        out = env.step(actions)
        learner.store(obs, actions, out)
        obs = out.obs
    for _ in range(3):
        learner.update()
    n_cal, t0 = 0, time.perf_counter()
    while n_cal < 3 or time.perf_counter() - t0 < 0.2:
        learner.update()
        n_cal += 1
    n = max(3, math.ceil(seconds / ((time.perf_counter() - t0) / n_cal)))
    per_update: list[float] = []
    cpu_start = cpu_times()
    for _ in range(REPEATS):
        gc.collect()
        t0 = time.perf_counter()
        for _ in range(n):
            learner.update()
        per_update.append((time.perf_counter() - t0) / n)
    return per_update, others_share(cpu_start)


# ----------------------------------------------------------------------------- reporting
def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def busy(share: float | None) -> str:
    if share is None:
        return "unknown"
    return f"{share:.0%}" + (" (!)" if share > BUSY_WARN else "")


def report(
    info: dict[str, Any],
    ours: dict[str, dict[str, Any]],
    peer: dict[str, Any] | None,
    peer_error: str | None,
    scaling: dict[str, dict[int, tuple[list[float], float | None]]],
    args: argparse.Namespace,
) -> tuple[list[str], dict[str, Any]]:
    out = [
        "# Training throughput (CPU)",
        "",
        f"Machine: nproc {info['nproc']}, {info['cpu_model']}; torch {info['torch']} with "
        f"torch.set_num_threads({args.threads}); Python {info['python']}.",
        "Load average (1/5/15 min) at start "
        + "/".join(f"{x:.2f}" for x in info["load_average_start"])
        + ", at end "
        + "/".join(f"{x:.2f}" for x in info["load_average_end"])
        + ". Others' CPU: the share of the 2 cores other processes took while a figure was "
        "timed (one core held by another job is 50%; above "
        f"{BUSY_WARN:.0%} marked (!)).",
    ]
    if peer is not None:
        v = peer["versions"]
        out.append(
            f"Peer: AgileRL {v['agilerl']} MADDPG (torch {v['torch']}, tensordict "
            f"{v['tensordict']}) in .venv-peer, on the same env."
        )
    out += [
        "",
        f"## Trainer on {SCENARIO}: {args.episodes} episodes timed after {args.warmup_episodes}",
        "",
        "| trainer | transitions/s | updates/s | s/episode | budget (extrapolated) | others' CPU |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    rows = [(f"swarmdeck {a}", r) for a, r in ours.items()]
    if peer is not None:
        rows.append(("AgileRL MADDPG", peer))
    budget = next(iter(ours.values()))["budget_episodes"] if ours else 0
    for name, r in rows:
        out.append(
            f"| {name} | {r['transitions_per_s']:,.0f} | {r['updates_per_s_in_training']:,.1f} | "
            f"{r['s_per_episode'] * 1e3:,.2f} ms | {budget * r['s_per_episode']:,.0f} s | "
            f"{busy(r['others_cpu'])} |"
        )
    if ours:
        first = next(iter(ours.values()))
        out += [
            "",
            f"Config: n_envs {first['n_envs']}, batch {first['batch_size']}, "
            f"{first['updates_per_iteration']} update per parallel step (update-to-data ratio "
            f"1/{first['n_envs'] // first['updates_per_iteration']}), hidden {first['hidden']}. "
            f"Budget: {budget:,} episodes, extrapolated from the slice's s/episode (compilation-"
            "free eager code; the warm-up without updates is cheaper, later episodes that end "
            "early are shorter: both left out).",
        ]
        for a, r in ours.items():
            out.append(
                f"Parameters per agent, swarmdeck {a}: actor {r['actor_params_per_agent']:,}, "
                f"critic {r['critic_params_per_agent']:,}."
            )
    if peer is not None:
        out.append(
            f"Parameters per agent, AgileRL: actor {peer['actor_params_per_agent']:,} (its "
            f"actor has one more hidden layer: encoder + head), critic "
            f"{peer['critic_params_per_agent']:,}; learn_step {peer['learn_step']}, batch "
            f"{peer['batch_size']}."
        )
    if peer_error:
        out.append(f"Peer not measured: {peer_error}")

    out += ["", "## One update against the number of UAVs (n_targets = n_uavs)", ""]
    out += [
        "| algo | N | ms/update | t(N)/t(3) | N/3 | others' CPU |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    figures: dict[str, Any] = {"scaling_ms": {}}
    exponents: dict[str, float] = {}
    for algo, by_n in scaling.items():
        base = statistics.median(by_n[UAV_COUNTS[0]][0])
        figures["scaling_ms"][algo] = {}
        for n, (times, share) in by_n.items():
            t = statistics.median(times)
            figures["scaling_ms"][algo][n] = t * 1e3
            out.append(
                f"| {algo} | {n} | {t * 1e3:,.2f} | {t / base:.2f} | {n / UAV_COUNTS[0]:.2f} | "
                f"{busy(share)} |"
            )
        last = UAV_COUNTS[-1]
        exponents[algo] = math.log(statistics.median(by_n[last][0]) / base) / math.log(
            last / UAV_COUNTS[0]
        )
    out += [
        "",
        f"Replay of {SCALING_BUFFER:,} real transitions; each figure the median of {REPEATS} "
        "timed runs after 3 untimed updates.",
    ]
    if peer is not None and "maddpg" in scaling:
        figures["peer_learn_ms"] = peer["learn_s"] * 1e3
        out.append(
            f"AgileRL MADDPG learn() at N=3 (sampling included): {peer['learn_s'] * 1e3:,.2f} "
            f"ms (others' CPU {busy(peer['learn_others_cpu'])})."
        )

    lines: list[str] = []
    if "maddpg" in ours:
        r = ours["maddpg"]
        s = r["budget_s_extrapolated"]
        lines.append(
            f"- swarmdeck MADDPG, {budget:,} episodes of {SCENARIO}: {s:,.0f} s = {s / 60:.1f} "
            f"min, extrapolated (goal ≤ {GOAL_BUDGET_S / 60:.0f} min: "
            f"{verdict(s <= GOAL_BUDGET_S)})"
        )
        figures["maddpg_budget_s_extrapolated"] = s
    if "cmd-maddpg" in ours:
        s = ours["cmd-maddpg"]["budget_s_extrapolated"]
        lines.append(
            f"- swarmdeck CMD-MADDPG, same budget: {s:,.0f} s = {s / 60:.1f} min, "
            f"extrapolated (goal ≤ {GOAL_BUDGET_S / 60:.0f} min: {verdict(s <= GOAL_BUDGET_S)})"
        )
        figures["cmd_maddpg_budget_s_extrapolated"] = s
    for name, r in ours.items():  # the --variant rows, each against its default row
        algo = r["algo"]
        if name == algo or algo not in ours:
            continue
        s = r["budget_s_extrapolated"]
        speedup = ours[algo]["s_per_episode"] / r["s_per_episode"]
        lines.append(
            f"- swarmdeck {name}, same budget: {s:,.0f} s = {s / 60:.1f} min, extrapolated "
            f"(goal ≤ {GOAL_BUDGET_S / 60:.0f} min: {verdict(s <= GOAL_BUDGET_S)}); "
            f"{speedup:.2f}× the default row's episodes/s"
        )
        figures[f"{name} budget_s_extrapolated"] = s
        if name in scaling and algo in scaling:
            ratios = [
                statistics.median(scaling[algo][n][0]) / statistics.median(scaling[name][n][0])
                for n in UAV_COUNTS
            ]
            lines.append(
                f"- one update, {algo} ÷ {name}, at N = "
                + " / ".join(str(n) for n in UAV_COUNTS)
                + ": "
                + " / ".join(f"{x:.2f}×" for x in ratios)
            )
            figures[f"{name} update_speedup"] = dict(zip(UAV_COUNTS, ratios, strict=True))
    if peer is not None:
        for algo, r in ours.items():
            ratio = r["transitions_per_s"] / peer["transitions_per_s"]
            goal = (
                f" (goal ≥ {GOAL_PEER_RATIO:.0f}×: {verdict(ratio >= GOAL_PEER_RATIO)})"
                if algo == "maddpg"
                else ""
            )
            lines.append(
                f"- swarmdeck {algo} ÷ AgileRL MADDPG, transitions/s while training: "
                f"{ratio:.2f}×{goal}"
            )
            figures[f"{algo}_over_peer_transitions_per_s"] = ratio
        if "maddpg" in scaling:
            ours_update = statistics.median(scaling["maddpg"][UAV_COUNTS[0]][0])
            ratio = peer["learn_s"] / ours_update
            lines.append(
                f"- one gradient update at N=3, AgileRL learn() ÷ swarmdeck MADDPG update(): "
                f"{ratio:.2f}× (updates/s ours ÷ peer)"
            )
            figures["maddpg_over_peer_updates_per_s"] = ratio
    for algo, k in exponents.items():
        lines.append(
            f"- {algo} update time grows as N^{k:.2f} from N={UAV_COUNTS[0]} to "
            f"{UAV_COUNTS[-1]} (goal: no faster than linear, exponent ≤ 1: {verdict(k <= 1.0)})"
        )
        figures[f"{algo}_update_exponent"] = k
    for algo, r in ours.items():
        full = r["peak_rss_full_replay_checkpoint_bytes"]
        after = r["peak_rss_slice_bytes"]
        peak = after if full is None else full
        measured = f"{after / GIB:.2f} GiB after the slice" + (
            "" if full is None else f", {full / GIB:.2f} GiB with the replay full and a checkpoint"
        )
        lines.append(
            f"- swarmdeck {algo} peak RSS, default replay ({r['buffer_size']:,} transitions, "
            f"{r['replay_bytes'] / GIB:.2f} GiB): {measured} (goal ≤ {GOAL_RSS_BYTES / GIB:.0f} "
            f"GiB: {verdict(peak <= GOAL_RSS_BYTES)})"
        )
        figures[f"{algo}_peak_rss_bytes"] = peak
    if peer is not None:
        lines.append(f"- AgileRL MADDPG peak RSS: {peer['peak_rss_bytes'] / GIB:.2f} GiB")
    out += ["", "## Against the goals", "", *lines]
    if args.quick:
        out += ["", "(--quick: smoke figures, too short to quote)"]
    return out, figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short slices, for a smoke run")
    parser.add_argument("--no-peer", action="store_true", help="skip AgileRL")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--threads", type=int, default=THREADS, help="torch.set_num_threads")
    parser.add_argument("--warmup-episodes", type=int, default=None, help="default 256")
    parser.add_argument("--episodes", type=int, default=None, help="timed; default 1024")
    parser.add_argument("--seconds", type=float, default=None, help="one update-time run")
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="also time both trainers with these config fields, in the same run",
    )
    parser.add_argument("--child", metavar="ALGO", help=argparse.SUPPRESS)
    parser.add_argument("--no-full-checkpoint", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.warmup_episodes is None:
        args.warmup_episodes = 128 if args.quick else WARMUP_EPISODES
    if args.episodes is None:
        args.episodes = 128 if args.quick else SLICE_EPISODES
    seconds = args.seconds if args.seconds is not None else (0.2 if args.quick else 1.0)

    if args.child:
        result = trainer_slice(
            args.child,
            args.warmup_episodes,
            args.episodes,
            not args.no_full_checkpoint,
            args.variant,
        )
        print(json.dumps(result), flush=True)
        return 0

    info = machine()
    common = [
        f"--threads={args.threads}",
        f"--warmup-episodes={args.warmup_episodes}",
        f"--episodes={args.episodes}",
    ]
    for algo in ALGOS:
        variant_fields(algo, args.variant)  # a bad field fails here, before anything runs
    variants = [[], args.variant] if args.variant else [[]]
    trainers = [(algo, variant) for algo in ALGOS for variant in variants]
    ours: dict[str, dict[str, Any]] = {}
    for algo, variant in trainers:
        name = label(algo, variant)
        log(f"swarmdeck {name}: {args.warmup_episodes} + {args.episodes} episodes in a child")
        extra = ["--no-full-checkpoint"] if args.quick else []
        extra += [f"--variant={pair}" for pair in variant]
        ours[name] = run_child(
            [str(Path(__file__).resolve()), f"--child={algo}", *common, *extra],
            Path(sys.executable),
        )
        log(f"  {ours[name]['transitions_per_s']:,.0f} transitions/s")

    peer: dict[str, Any] | None = None
    peer_error: str | None = None
    if args.no_peer:
        peer_error = "--no-peer"
    elif not PEER_PYTHON.exists():
        peer_error = f"{PEER_PYTHON.relative_to(ROOT)} missing (make bench-train creates it)"
    else:
        log(f"AgileRL MADDPG: {args.warmup_episodes} + {args.episodes} episodes in .venv-peer")
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        try:
            peer = run_child(
                [str(PEER_SCRIPT), *common, f"--seconds={seconds}"], PEER_PYTHON, env=env
            )
            log(f"  {peer['transitions_per_s']:,.0f} transitions/s")
        except (RuntimeError, ValueError) as err:
            peer_error = str(err)

    scaling: dict[str, dict[int, tuple[list[float], float | None]]] = {}
    for algo, variant in trainers:
        name = label(algo, variant)
        scaling[name] = {}
        for n in UAV_COUNTS:
            scaling[name][n] = update_time(algo, n, seconds, variant)
            log(f"  {name} N={n}: {statistics.median(scaling[name][n][0]) * 1e3:.2f} ms/update")
    info["load_average_end"] = list(os.getloadavg())

    out, figures = report(info, ours, peer, peer_error, scaling, args)
    print("\n".join(out), flush=True)
    if args.json:
        payload = {
            "machine": info,
            "args": vars(args),
            "ours": ours,
            "peer": peer,
            "peer_error": peer_error,
            "scaling_s": {
                a: {n: {"repeats": t, "others_cpu": s} for n, (t, s) in by_n.items()}
                for a, by_n in scaling.items()
            },
            "figures": figures,
            "goals": {
                "budget_s": GOAL_BUDGET_S,
                "over_peer": GOAL_PEER_RATIO,
                "peak_rss_bytes": GOAL_RSS_BYTES,
                "update_exponent": 1.0,
            },
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
