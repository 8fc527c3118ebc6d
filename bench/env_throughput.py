"""Environment throughput: agent-steps per second of swarmdeck beside VMAS and MPE2.

Every system is stepped with random actions drawn up front into a pool of ``POOL`` action
sets per configuration (the same for every system: uniform in each action space, cycled
through in the timed loop, so no random-number drawing is timed). Episodes last
``MAX_STEPS`` steps everywhere and are restarted when they end, inside the timed loop: the
restart is part of the real cost of stepping.

    .venv/bin/python bench/env_throughput.py [--quick] [--no-compile] [--json PATH]

Systems and configurations:

* swarmdeck ``3a2o`` (3 UAVs, 3 targets, 2 threat zones) at n_envs 1, 1024 and 8192, eager and
  ``compile=True`` (its compilation, tens of seconds, happens in an untimed warm-up that also
  runs through one auto-reset); at 8192 with the threat shield on
  (``EnvConfig.threat_shield``) and with the separation layer on (``uav_separation``), to
  give what each safety layer adds to a step; and ``10a5o`` at 1024 without and with the
  separation layer, whose UAVs move one after another (its cost grows with the UAVs).
* VMAS ``simple_tag`` (3 adversaries + 1 good agent, all policy-driven, 2 obstacles) at n_envs
  1024 and 8192, with its default 10 physics substeps and with 1. The scenario hard-codes
  ``substeps=10`` in its ``World`` and takes no keyword for it (an unknown scenario keyword
  only raises a warning that it is unused), so the 1-substep run sets the world's
  ``_substeps`` and ``_sub_dt`` (= ``dt``) after ``make_env``.
* MPE2 ``simple_tag_v3`` (the same 3 + 1 agents, 2 obstacles), one PettingZoo parallel env.

Each configuration is warmed up, then timed (``time.perf_counter``) over ``REPEATS`` runs of
the same number of steps; the table gives the median. A run's length aims at
``--seconds`` (whole episodes, i.e. a multiple of ``MAX_STEPS`` steps, once that is 100
steps or more, or when one episode fits in ``SLOW_CAP_S``); slower configurations get fewer
steps (at least ``MIN_STEPS``), which can leave their restart out of the timed window.
The share of the CPUs that other processes took while a row was timed is measured from
/proc/stat: above ``BUSY_WARN`` the report warns that its figures are not representative.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from machine import cpu_times, log, machine, others_share

THREADS = 2
"""Default torch intra-op threads: the machine this was written for has 2 cores."""
BUSY_WARN = 0.10
"""Share of the machine's CPU taken by other processes above which a row is flagged."""
POOL = 16
"""Random action sets drawn per configuration before timing, cycled through."""
MAX_STEPS = 100
"""Episode length of every system (swarmdeck's default max_steps)."""
REPEATS = 3
MIN_STEPS = 10
SLOW_CAP_S = 10.0
"""Longest timed run allowed in order to cover one whole episode."""
SIZES = (1, 1024, 8192)
PEER_SIZES = (1024, 8192)
BIG = 8192
#: The environments of the 10a5o rows without and with the separation layer.
SEPARATION_N_ENVS = 1024
GOAL_AGENT_STEPS = 10e6
GOAL_PEER_RATIO = 3.0
GOAL_SINGLE_RATIO = 1.0

Step = Callable[[int], None]
"""Advances a system by one step; the argument is the running step index."""


@dataclass
class Row:
    """One configuration's figures."""

    system: str
    config: str
    n_envs: int
    n_agents: int
    us_per_step: float
    agent_steps_per_s: float
    steps_per_repeat: int
    repeats_us_per_step: list[float]
    warmup_s: float
    warmup_steps: int
    others_cpu: float | None
    """Share of all CPUs used by other processes during the timed runs (None: unknown)."""
    note: str = ""


@dataclass
class Settings:
    """How long to time and warm up."""

    seconds: float
    slow_cap_s: float
    min_steps: int
    warmup_steps: int
    threads: int
    skipped: list[str] = field(default_factory=list)


def measure(
    step: Step, label: str, settings: Settings, warmup: int
) -> tuple[int, list[float], float, float | None, str]:
    """Warm up ``warmup`` steps (untimed), size the runs, and time ``REPEATS`` of them.

    Returns (steps per run, seconds per step of each run, warm-up seconds, share of the CPUs
    other processes used while timing, note)."""
    i = 0
    t0 = time.perf_counter()
    for _ in range(warmup):
        step(i)
        i += 1
    warm_s = time.perf_counter() - t0
    # Estimate the cost of a step from a few more, untimed in the results.
    n_cal, t0 = 0, time.perf_counter()
    while n_cal < 3 or (n_cal < 50 and time.perf_counter() - t0 < 0.2):
        step(i)
        i += 1
        n_cal += 1
    est = (time.perf_counter() - t0) / n_cal
    wanted = math.ceil(settings.seconds / est)
    note = ""
    if wanted >= MAX_STEPS:
        n = MAX_STEPS * math.ceil(wanted / MAX_STEPS)
    elif MAX_STEPS * est <= settings.slow_cap_s:
        n = MAX_STEPS
    else:
        n = max(settings.min_steps, wanted)
        note = f"{n} steps per run: less than one episode, its restart may fall outside"
    log(
        f"  {label}: warm-up {warm_s:.1f} s ({warmup} steps); timing {REPEATS} x {n} steps "
        f"(~{est * n:.1f} s each)"
    )
    per_step: list[float] = []
    cpu_start = cpu_times()
    for _ in range(REPEATS):
        gc.collect()
        t0 = time.perf_counter()
        for _ in range(n):
            step(i)
            i += 1
        per_step.append((time.perf_counter() - t0) / n)
    return n, per_step, warm_s, others_share(cpu_start), note


def run_config(
    system: str,
    config: str,
    n_envs: int,
    n_agents: int,
    step: Step,
    settings: Settings,
    warmup: int,
) -> Row:
    label = f"{system} {config} n_envs={n_envs}"
    n, per_step, warm_s, others, note = measure(step, label, settings, warmup)
    median = statistics.median(per_step)
    row = Row(
        system=system,
        config=config,
        n_envs=n_envs,
        n_agents=n_agents,
        us_per_step=median * 1e6,
        agent_steps_per_s=n_envs * n_agents / median,
        steps_per_repeat=n,
        repeats_us_per_step=[s * 1e6 for s in per_step],
        warmup_s=warm_s,
        warmup_steps=warmup,
        others_cpu=others,
        note=note,
    )
    busy = "unknown" if others is None else f"{others:.0%}"
    log(
        f"    median {row.us_per_step:,.1f} µs/step, {row.agent_steps_per_s:,.0f} agent-steps/s"
        f"; other processes used {busy} of the CPUs meanwhile"
    )
    return row


# ---------------------------------------------------------------------------- the systems
def swarmdeck_rows(settings: Settings, compiled_too: bool) -> list[Row]:
    from swarmdeck.env import make

    rows: list[Row] = []
    # The safety layers at the largest size, and the separation layer with ten UAVs: what
    # each adds to a step. (scenario, n_envs, the label's suffix, the fields it sets)
    variants: list[tuple[str, int, str, dict[str, Any]]] = [
        *(("3a2o", n, "", {}) for n in SIZES),
        ("3a2o", BIG, " + shield", {"threat_shield": True}),
        ("3a2o", BIG, " + separation", {"uav_separation": True}),
        ("10a5o", SEPARATION_N_ENVS, "", {}),
        ("10a5o", SEPARATION_N_ENVS, " + separation", {"uav_separation": True}),
    ]
    for compiled in (False, True) if compiled_too else (False,):
        for scenario, n_envs, suffix, fields in variants:
            env = make(scenario, n_envs=n_envs, seed=0, compile=compiled, **fields)
            gen = torch.Generator().manual_seed(0)
            shape = (n_envs, env.n_uavs, 2)
            pool = [torch.rand(shape, generator=gen) * 2 - 1 for _ in range(POOL)]

            def step(i: int, env: Any = env, pool: list[torch.Tensor] = pool) -> None:
                env.step(pool[i % POOL])

            # Compiled: the warm-up builds the kernels and runs through one auto-reset.
            warmup = MAX_STEPS + 5 if compiled else settings.warmup_steps
            config = f"{scenario} {'compiled' if compiled else 'eager'}{suffix}"
            rows.append(run_config("swarmdeck", config, n_envs, env.n_uavs, step, settings, warmup))
            del env, pool, step
    return rows


def vmas_rows(settings: Settings) -> list[Row]:
    try:
        import vmas
    except ImportError as err:
        settings.skipped.append(f"VMAS: {err}")
        return []
    rows: list[Row] = []
    for n_envs in PEER_SIZES:
        for substeps in (None, 1):
            env: Any = vmas.make_env(
                scenario="simple_tag",
                num_envs=n_envs,
                device="cpu",
                continuous_actions=True,
                seed=0,
                max_steps=MAX_STEPS,
            )
            default = int(env.world._substeps)
            if substeps is not None:
                # simple_tag takes no substeps keyword: World(substeps=10) is hard-coded.
                env.world._substeps = substeps
                env.world._sub_dt = env.world._dt / substeps
            env.reset()
            gen = torch.Generator().manual_seed(0)
            pool = [
                [
                    (torch.rand(n_envs, env.get_agent_action_size(a), generator=gen) * 2 - 1)
                    * float(a.u_range)
                    for a in env.agents
                ]
                for _ in range(POOL)
            ]

            def step(i: int, env: Any = env, pool: list[list[torch.Tensor]] = pool) -> None:
                _, _, dones, _ = env.step(pool[i % POOL])
                if bool(dones.any()):
                    if bool(dones.all()):
                        env.reset()
                    else:
                        for j in dones.nonzero().flatten().tolist():
                            env.reset_at(j)

            n_sub = default if substeps is None else substeps
            config = f"simple_tag {n_sub} substep{'s' if n_sub != 1 else ''}" + (
                " (default)" if substeps is None else ""
            )
            rows.append(
                run_config(
                    "VMAS", config, n_envs, int(env.n_agents), step, settings, settings.warmup_steps
                )
            )
            del env, pool, step
    return rows


def mpe2_rows(settings: Settings) -> list[Row]:
    try:
        from mpe2 import simple_tag_v3
    except ImportError as err:
        settings.skipped.append(f"MPE2: {err}")
        return []
    env: Any = simple_tag_v3.parallel_env(continuous_actions=True, max_cycles=MAX_STEPS)
    env.reset(seed=0)
    agents = list(env.possible_agents)
    for k, a in enumerate(agents):
        env.action_space(a).seed(k)
    pool = [{a: env.action_space(a).sample() for a in agents} for _ in range(POOL)]

    def step(i: int) -> None:
        env.step(pool[i % POOL])
        if not env.agents:
            env.reset()

    return [
        run_config(
            "MPE2", "simple_tag_v3 parallel", 1, len(agents), step, settings, settings.warmup_steps
        )
    ]


# ----------------------------------------------------------------------------- reporting
def best(rows: list[Row], system: str | None, n_envs: int, peers: bool = False) -> Row | None:
    """The fastest row of ``system`` (or of the peers) at ``n_envs``; of swarmdeck's, only
    the plain 3a2o ones: the safety layers are not the environment's default."""
    pick = [
        r
        for r in rows
        if r.n_envs == n_envs
        and (r.system != "swarmdeck" if peers else r.system == system)
        and (r.system != "swarmdeck" or r.config in ("3a2o eager", "3a2o compiled"))
    ]
    return max(pick, key=lambda r: r.agent_steps_per_s) if pick else None


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def ratios(rows: list[Row]) -> tuple[list[str], dict[str, Any]]:
    lines: list[str] = []
    figures: dict[str, Any] = {}
    sd_big = best(rows, "swarmdeck", BIG)
    peer_big = best(rows, None, BIG, peers=True)
    if sd_big is not None:
        ok = sd_big.agent_steps_per_s >= GOAL_AGENT_STEPS
        lines.append(
            f"- swarmdeck @ {BIG} ({sd_big.config}): {sd_big.agent_steps_per_s / 1e6:.2f}M "
            f"agent-steps/s (goal ≥ {GOAL_AGENT_STEPS / 1e6:.0f}M: {verdict(ok)})"
        )
        figures["swarmdeck_8192_agent_steps_per_s"] = sd_big.agent_steps_per_s
        figures["swarmdeck_8192_config"] = sd_big.config
    if sd_big is not None and peer_big is not None:
        r = sd_big.agent_steps_per_s / peer_big.agent_steps_per_s
        lines.append(
            f"- swarmdeck @ {BIG} ({sd_big.config}) ÷ best peer @ {BIG} "
            f"({peer_big.system} {peer_big.config}): {r:.2f}× agent-steps/s "
            f"(goal ≥ {GOAL_PEER_RATIO:.0f}×: {verdict(r >= GOAL_PEER_RATIO)})"
        )
        figures["swarmdeck_over_best_peer_8192"] = r
        figures["best_peer_8192"] = f"{peer_big.system} {peer_big.config}"
    sd_one = min(
        (r for r in rows if r.system == "swarmdeck" and r.n_envs == 1),
        key=lambda r: r.us_per_step,
        default=None,
    )
    mpe = next((r for r in rows if r.system == "MPE2"), None)
    if sd_one is not None and mpe is not None:
        r = sd_one.us_per_step / mpe.us_per_step
        lines.append(
            f"- swarmdeck single env ({sd_one.config}) µs/step ÷ MPE2 µs/step: "
            f"{sd_one.us_per_step:,.1f} / {mpe.us_per_step:,.1f} = {r:.2f} "
            f"(goal ≤ {GOAL_SINGLE_RATIO:.0f}, no slower than MPE2: "
            f"{verdict(r <= GOAL_SINGLE_RATIO)})"
        )
        figures["swarmdeck_single_over_mpe2_us_per_step"] = r
        figures["swarmdeck_single_config"] = sd_one.config
    layers = [
        ("3a2o", BIG, "shield", "threat shield"),
        ("3a2o", BIG, "separation", "separation layer"),
        ("10a5o", SEPARATION_N_ENVS, "separation", "separation layer"),
    ]
    for mode in ("eager", "compiled"):
        for scenario, n_envs, layer, words in layers:
            plain, layered = (
                next(
                    (r for r in rows if r.config == config and r.n_envs == n_envs),
                    None,
                )
                for config in (f"{scenario} {mode}", f"{scenario} {mode} + {layer}")
            )
            if plain is not None and layered is not None:
                r = layered.us_per_step / plain.us_per_step
                lines.append(
                    f"- {words}, {scenario} @ {n_envs}, {mode}: {r:.2f}× the step time without it"
                )
                prefix = "" if scenario == "3a2o" else f"{scenario}_"
                figures[f"{prefix}{layer}_over_plain_{mode}_{n_envs}"] = r
    return lines, figures


def table(rows: list[Row]) -> list[str]:
    out = [
        "| system | config | n_envs | µs/step | agent-steps/s |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for r in rows:
        mark = " *" if r.note else ""
        out.append(
            f"| {r.system} | {r.config}{mark} | {r.n_envs} | {r.us_per_step:,.1f} | "
            f"{r.agent_steps_per_s:,.0f} |"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few steps, for a smoke run")
    parser.add_argument("--no-compile", action="store_true", help="skip compiled swarmdeck")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument(
        "--threads",
        type=int,
        default=THREADS,
        help=f"torch.set_num_threads (default {THREADS}, the cores of the reference machine)",
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="target length of one timed run (default 1.5, quick 0.1)",
    )
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    settings = Settings(
        seconds=args.seconds if args.seconds is not None else (0.1 if args.quick else 1.5),
        slow_cap_s=1.0 if args.quick else SLOW_CAP_S,
        min_steps=3 if args.quick else MIN_STEPS,
        warmup_steps=2 if args.quick else 5,
        threads=args.threads,
    )
    info = machine()
    log(f"timing: {REPEATS} runs of ~{settings.seconds} s per configuration, median reported")

    rows = swarmdeck_rows(settings, compiled_too=not args.no_compile)
    rows += vmas_rows(settings)
    rows += mpe2_rows(settings)
    info["load_average_end"] = list(os.getloadavg())

    out: list[str] = [
        "# Environment throughput (random actions, CPU)",
        "",
        f"Machine: nproc {info['nproc']}, {info['cpu_model']}; torch {info['torch']} with "
        f"torch.set_num_threads({args.threads}) (the machine has {info['nproc']} cores); "
        f"Python {info['python']}, numpy {info['numpy']}.",
        f"Peers: vmas {info['vmas']}, mpe2 {info['mpe2']} (pettingzoo {info['pettingzoo']}).",
        "Load average (1/5/15 min) at start "
        + "/".join(f"{x:.2f}" for x in info["load_average_start"])
        + ", at end "
        + "/".join(f"{x:.2f}" for x in info["load_average_end"])
        + ".",
        f"Each row: median of {REPEATS} timed runs after an untimed warm-up; actions from a "
        f"pool of {POOL} pre-drawn uniform random sets; {MAX_STEPS}-step episodes restarted "
        "inside the timed loop. agent-steps/s = n_envs × agents stepped ÷ s/step "
        "(swarmdeck 3a2o: 3 UAVs; simple_tag: 3 adversaries + 1 good agent = 4).",
        "",
        *table(rows),
        "",
    ]
    notes = [f"{r.system} {r.config} n_envs={r.n_envs}: {r.note}" for r in rows if r.note]
    if notes:
        out += [f"\\* {n}" for n in notes] + [""]
    if args.no_compile:
        settings.skipped.append("swarmdeck compiled: --no-compile")
    if settings.skipped:
        out += ["Skipped: " + "; ".join(settings.skipped), ""]
    shares = [r.others_cpu for r in rows if r.others_cpu is not None]
    if shares:
        worst = max(rows, key=lambda r: -1.0 if r.others_cpu is None else r.others_cpu)
        out.append(
            f"Other processes' CPU use while timing: {min(shares):.0%} to {max(shares):.0%} of "
            f"the machine by row (most during {worst.system} {worst.config} "
            f"n_envs={worst.n_envs})."
        )
        if max(shares) > BUSY_WARN:
            out.append(
                f"WARNING: the machine was busy (over {BUSY_WARN:.0%} taken by other processes "
                "in some rows): multi-threaded torch is slowed far more than in proportion "
                "when its threads must share cores, so these figures are not representative; "
                "rerun on an idle machine."
            )
        out.append("")
    lines, figures = ratios(rows)
    out += ["Ratios:", *lines]
    if args.quick:
        out += ["", "(--quick: smoke figures, too short to quote)"]
    print("\n".join(out), flush=True)

    if args.json:
        payload = {
            "machine": info,
            "settings": {
                **asdict(settings),
                "repeats": REPEATS,
                "pool": POOL,
                "max_steps": MAX_STEPS,
                "quick": args.quick,
            },
            "rows": [asdict(r) for r in rows],
            "ratios": figures,
            "goals": {
                "agent_steps_per_s_8192": GOAL_AGENT_STEPS,
                "over_best_peer_8192": GOAL_PEER_RATIO,
                "single_over_mpe2_us_per_step": GOAL_SINGLE_RATIO,
            },
        }
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
