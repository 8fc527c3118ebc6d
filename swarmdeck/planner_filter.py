"""Where near the threat zones a learner's critic would take the classical planner's move.

``swarmdeck planner-filter --checkpoint DIR`` plays fresh episodes, one per environment, with
the checkpoint's policy (its deterministic moves, or with ``noise`` the Gaussian exploration of
training), while the classical planner that ``planner_imitation`` learns from (with the run's
``planner_imitation_assignment``) chooses a move beside it for every UAV, as in training. On
every UAV-step it asks what the training's Q-filter asks of a replayed transition
(``planner_imitation.q_filter``): does the UAV's critic value the planner's move above its
actor's? It bins the answers by how far the UAV is from the contact edge of the nearest threat
zone it sees (the zone's radius plus its own; below 0 it is inside), and reports for each bin
the share of UAV-steps, the share the filter would keep, the squared gap between the two moves
where it keeps and where it refuses, how that gap splits into speed (the actor's speed command
less the planner's) and turn (the two turn commands' absolute difference), and the critic's
value of the planner's move less the actor's.

Any learner can be asked, with or without ``planner_imitation`` in its training: the verdict
needs only its critic. A critic that prices an entry too cheaply would refuse the planner's
detours where they matter, near the zones.
"""

import functools
import math
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from swarmdeck.algos import planner_imitation
from swarmdeck.env import make
from swarmdeck.evaluate import load_learner

#: Lower ends of the bins of the distance to the nearest visible zone's contact edge (the
#: first bin, below 0, is inside a zone; a zone is seen out to about sensing_range -
#: uav_radius). UAV-steps that see no zone have a bin of their own.
EDGES = (0.0, 0.05, 0.1, 0.2)


def bin_names() -> list[str]:
    """The bins' names, nearest first: "inside", "[0, 0.05)", ..., ">= 0.2", "none visible"."""
    upper = [*EDGES[1:], math.inf]
    spans = [
        f"[{lo:g}, {hi:g})" if hi < math.inf else f">= {lo:g}"
        for lo, hi in zip(EDGES, upper, strict=True)
    ]
    return ["inside", *spans, "none visible"]


def edge_bin(distance: Tensor) -> Tensor:
    """The bin index (``bin_names``) of each distance to the nearest visible zone's contact
    edge (inf: none visible)."""
    lower = torch.tensor(EDGES, dtype=distance.dtype)
    index = torch.bucketize(distance.contiguous(), lower, right=True)
    return torch.where(torch.isinf(distance), len(EDGES) + 1, index)


@torch.no_grad()
def planner_filter(
    checkpoint: Path, episodes: int, seed: int = 777, noise: float = 0.0
) -> dict[str, Any]:
    """The Q-filter's verdicts on ``episodes`` fresh episodes of a checkpoint's policy, by the
    distance to the nearest visible zone (the report ``swarmdeck planner-filter`` prints)."""
    if episodes < 1:
        raise ValueError(f"episodes: expected integer >= 1, got {episodes}")
    if not 0.0 <= noise <= 1.0:
        raise ValueError(f"noise: expected a number in [0, 1], got {noise}")
    learner, saved = load_learner(checkpoint)
    env = make(
        saved["scenario"], n_envs=episodes, seed=seed, auto_reset=False, **saved["env_config"]
    )
    teacher = planner_imitation.teacher(env.config, learner.config.planner_imitation_assignment)
    c = env.config
    learner.begin(episodes)
    running = torch.ones(episodes, dtype=torch.bool, device=env.device)
    bins, kept, gaps, advantages, differences = [], [], [], [], []
    obs = env.obs
    for _ in range(c.max_steps):
        taught = teacher.act(env)  # (B, N, 2), from the state before the move
        nearest = planner_imitation.nearest_zone_edge(c, obs)  # (N, B), as observed
        actions = learner.act(obs, noise)
        out = env.step(actions)
        batch = {**learner.transition(obs, actions, out), "teacher_action": taught}
        stored_in, stored_own = learner.stored_inputs(batch)
        fresh = torch.tanh(learner.actor_logits(learner.actor, batch, nxt=False))  # (N, B, 2)
        # What each actor follows, as a function of its own action (N, B, 2).
        value = functools.partial(learner.own_action_value, batch, stored_in, stored_own=stored_own)
        actor_q = value(fresh)
        advantage = planner_imitation.planner_advantage(value, taught, actor_q)  # (N, B)
        keep = planner_imitation.q_filter(advantage)
        difference = fresh - taught.transpose(0, 1)  # (N, B, 2): speed, turn
        live = running[None].expand_as(keep)
        bins.append(edge_bin(nearest)[live])
        kept.append(keep[live])
        gaps.append(difference.square().sum(-1)[live])
        advantages.append(advantage[live])
        differences.append(difference[live])
        running &= ~out.done
        obs = out.obs
        if not bool(running.any()):
            break
    return _report(
        saved,
        episodes,
        seed,
        noise,
        torch.cat(bins),
        torch.cat(kept),
        torch.cat(gaps),
        torch.cat(advantages),
        torch.cat(differences),
    )


def _report(
    saved: dict[str, Any],
    episodes: int,
    seed: int,
    noise: float,
    bins: Tensor,
    kept: Tensor,
    gaps: Tensor,
    advantages: Tensor,
    differences: Tensor,
) -> dict[str, Any]:
    """The verdicts (one per UAV-step, each flat; ``differences`` (steps, 2): the actor's
    move less the planner's) summed up per bin."""

    def mean(values: Tensor) -> float | None:
        return float(values.mean()) if values.numel() else None

    rows = []
    for index, name in enumerate(bin_names()):
        here = bins == index
        keep = kept[here]
        rows.append(
            {
                "bin": name,
                "uav_steps": int(here.sum()),
                "share": float(here.float().mean()),
                "kept": mean(keep.float()),
                "gap_kept": mean(gaps[here][keep]),
                "gap_refused": mean(gaps[here][~keep]),
                "speed_over_planner": mean(differences[here][:, 0]),
                "turn_gap": mean(differences[here][:, 1].abs()),
                "planner_minus_actor_q": mean(advantages[here]),
            }
        )
    return {
        "algo": saved["algo"],
        "scenario": saved["scenario"],
        "episodes": episodes,
        "seed": seed,
        "noise": noise,
        "uav_steps": int(bins.numel()),
        "kept": float(kept.float().mean()),
        "bins": rows,
    }


def describe(report: dict[str, Any]) -> str:
    """The report as a Markdown table with a line above it."""

    def figure(value: float | None, digits: int = 3) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    lines = [
        f"{report['algo']} on {report['scenario']}, {report['episodes']} episodes, noise "
        f"{report['noise']:g}: the filter keeps the planner's move on {report['kept']:.3f} of "
        f"{report['uav_steps']} UAV-steps",
        "",
        "| nearest zone's contact edge | share of UAV-steps | kept | squared gap kept / refused "
        "| speed: actor - planner | turn: abs(actor - planner) | Q(planner) - Q(actor) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in report["bins"]:
        lines.append(
            f"| {row['bin']} | {row['share']:.3f} | {figure(row['kept'])} | "
            f"{figure(row['gap_kept'], 2)} / {figure(row['gap_refused'], 2)} | "
            f"{figure(row['speed_over_planner'], 2)} | {figure(row['turn_gap'], 2)} | "
            f"{figure(row['planner_minus_actor_q'])} |"
        )
    return "\n".join(lines)
