"""Where a trained policy flies into the threat zones, whether its critic saw it coming, and
how its own moves fare against the threat shield it was trained with.

``swarmdeck diagnose --checkpoint DIR`` plays fresh episodes with the deterministic policy, one
per environment, and looks at every zone entry (a UAV crossing into a threat zone it was
outside of the step before: what ``tec`` counts). For each it records how long the UAV stayed
inside and how far its nearest free target was, and it sets the learner's critic, Q(s, π(s)) of
the entering UAV, against the discounted return that UAV then actually got, G. A critic that
foresees an entry has Q - G before it near its bias elsewhere; one that does not overestimates
by about the penalties the entry cost, and its actor gets no gradient away from the zone.

A policy trained with ``threat_shield`` is played with it, as trained, and the report also
says how often the shield cut its moves, how far its speed command was above the speed the
shield let it fly, and, with ``shield_slide``, how far its turn command was from the turn
along the path the shield let it fly (what ``shield_imitation`` teaches): the gap a policy
must close before it can fly without the shield.

It also looks at every UAV-UAV conflict (two UAVs coming into contact: what ``uav_conflicts``
counts): whether the two held the same target, how far the nearest free target was, how long
the contact lasted and how near in time it came to a capture by either of them, which tells
conflicts of two UAVs converging on one target from conflicts in transit, and both UAVs'
critic Q - G before it: whether the critic foresees what the contact costs.
"""

import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import torch
from torch import Tensor

from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.algos.shield_imitation import flown_turn, shield_cut
from swarmdeck.env import make
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.evaluate import interval, load_learner

_Event = TypeVar("_Event")

#: Steps before an entry at which the critic's Q is set against the realized return.
LAGS = (1, 3, 5, 8, 12)
#: Steps into a zone (the UAV inside for that many steps already) at which it is too.
INSIDE = (1, 3, 5)


@dataclass
class Entry:
    """One UAV's crossing into one threat zone."""

    step: int
    """The episode step after which the UAV was first inside (0: after the first step)."""
    uav: int
    env: int
    target_distance: float
    """From the UAV to the nearest target still free, at the entry (nan: none left)."""
    steps_inside: int = 0
    """Steps the UAV spent inside this zone from the entry on (until it left or the episode
    ended)."""


@dataclass
class Conflict:
    """Two UAVs coming into contact (one of ``uav_conflicts``' count)."""

    step: int
    """The episode step after which the two were first in contact."""
    uavs: tuple[int, int]
    env: int
    same_target: bool
    """The two held the same target when the step began (with more UAVs than targets some
    must)."""
    target_distance: float
    """From the pair's midpoint to the nearest target still free, at the onset (nan: none
    left)."""
    steps_in_contact: int = 0
    """Steps the two stayed in contact from the onset on (until they parted or the episode
    ended)."""
    capture_gap: int | None = None
    """Steps between the onset and the nearest capture (before or after) by either of the two
    in the episode; None if neither captured."""


@dataclass
class Played:
    """What ``play`` saw, step-major: T steps, B environments, N UAVs."""

    entries: list[Entry]
    q: Tensor
    """(T, B, N) the critic's Q(s, π(s)) of every UAV (its first critic with twin critics)."""
    reward: Tensor
    """(T, B, N) the rewards the environment paid."""
    live: Tensor
    """(T, B) the environment's episode was still running at the step."""
    episode_tec: Tensor
    """(B,) the environment's own ``tec`` of each episode, to check the entries against."""
    shield: dict[str, Tensor] | None = None
    """With ``threat_shield``, (T, B, N) each step's ``cut`` (the shield cut the UAV's move),
    ``moved`` (it moved at all), ``speed`` (its speed command), ``flown`` (the command of the
    speed flown), ``turn`` (its turn command) and ``flown_turn`` (the turn along the move
    flown)."""
    conflicts: list[Conflict] = field(default_factory=list)
    episode_conflicts: Tensor | None = None
    """(B,) the environment's own ``uav_conflicts`` of each episode, to check the conflicts
    against."""


def discounted_returns(reward: Tensor, live: Tensor, gamma: float) -> Tensor:
    """(T, B, N) G_t = r_t + gamma r_{t+1} + ..., within each episode (``live`` (T, B) marks its
    steps; a step past the episode's end is 0 and adds nothing)."""
    returns = torch.zeros_like(reward)
    ahead = torch.zeros_like(reward[0])
    mask = live.to(reward.dtype)[..., None]
    for t in range(reward.shape[0] - 1, -1, -1):
        ahead = mask[t] * (reward[t] + gamma * ahead)
        returns[t] = ahead
    return returns


@torch.no_grad()
def play(learner: MADDPG, env: UAVSwarmEnv) -> Played:
    """One episode in each of ``env``'s environments (built with ``auto_reset=False``) with
    the learner's deterministic policy."""
    B, N, K = env.n_envs, env.n_uavs, env.n_threats
    learner.begin(B)
    obs = env.obs
    inside_before = torch.zeros(N, K, B, dtype=torch.bool, device=env.device)
    pairs_before = torch.zeros(N, N, B, dtype=torch.bool, device=env.device)
    upper = torch.ones(N, N, dtype=torch.bool, device=env.device).triu(1)[..., None]
    running = torch.ones(B, dtype=torch.bool, device=env.device)
    episode_tec = torch.zeros(B, device=env.device)
    episode_conflicts = torch.zeros(B, device=env.device)
    entries: list[Entry] = []
    ongoing: dict[tuple[int, int, int], Entry] = {}
    conflicts: list[Conflict] = []
    touching: dict[tuple[int, int, int], Conflict] = {}
    captures: dict[tuple[int, int], list[int]] = {}  # (uav, env): the steps it captured at
    qs, rewards, lives = [], [], []
    shield: dict[str, list[Tensor]] = {}
    for step in range(env.config.max_steps):
        held = env.state["assignment"].clone()  # (N, B) the targets flown to at this step
        actions = learner.act(obs)
        out = env.step(actions)
        batch = learner.transition(obs, actions, out)  # what the replay would store
        qs.append(learner.critic_q(batch).T)
        if env.config.threat_shield:
            for name, rows in _shield_step(learner, batch).items():
                shield.setdefault(name, []).append(rows)
        rewards.append(out.reward)
        s = env.state  # each step makes a new state dict
        lives.append(running.clone())
        inside = s["in_contact"][:, :K, :] & running[None, None, :]
        for entry in _still_on(ongoing, inside):
            entry.steps_inside += 1
        for uav, zone, b in (inside & ~inside_before).nonzero().tolist():
            distance = _nearest_free_target(s, b, s["uav_pos"][:, uav, b])
            entry = Entry(step, uav, b, distance, steps_inside=1)
            entries.append(entry)
            ongoing[(uav, zone, b)] = entry
        inside_before = inside
        pairs = s["in_contact"][:, K:, :] & upper & running[None, None, :]
        for conflict in _still_on(touching, pairs):
            conflict.steps_in_contact += 1
        for i, j, b in (pairs & ~pairs_before).nonzero().tolist():
            middle = (s["uav_pos"][:, i, b] + s["uav_pos"][:, j, b]) / 2
            same = bool(held[i, b] == held[j, b])
            conflict = Conflict(step, (i, j), b, same, _nearest_free_target(s, b, middle), 1)
            conflicts.append(conflict)
            touching[(i, j, b)] = conflict
        pairs_before = pairs
        for b, uav in ((out.reward_terms["capture"] > 0) & running[:, None]).nonzero().tolist():
            captures.setdefault((uav, b), []).append(step)
        ended = out.done & running
        if out.episode is not None and bool(ended.any()):
            episode_tec[ended] = out.episode["tec"][ended]
            episode_conflicts[ended] = out.episode["uav_conflicts"][ended]
        running &= ~out.done
        obs = out.obs
        if not bool(running.any()):
            break
    for conflict in conflicts:
        steps = [t for uav in conflict.uavs for t in captures.get((uav, conflict.env), [])]
        if steps:
            conflict.capture_gap = min(abs(t - conflict.step) for t in steps)
    stacked = {name: torch.stack(rows) for name, rows in shield.items()} if shield else None
    return Played(
        entries,
        torch.stack(qs),
        torch.stack(rewards),
        torch.stack(lives),
        episode_tec,
        stacked,
        conflicts,
        episode_conflicts,
    )


def _still_on(ongoing: dict[tuple[int, int, int], _Event], now: Tensor) -> list[_Event]:
    """Forget the events of ``ongoing`` whose contact ``now`` (indexed by their keys) no
    longer holds; return those still on."""
    for key in [key for key in ongoing if not now[key]]:
        del ongoing[key]
    return list(ongoing.values())


def _shield_step(learner: MADDPG, batch: dict[str, Tensor]) -> dict[str, Tensor]:
    """One step's (B, N) rows of ``Played.shield``, from the transition the replay would
    store (the action in it is the policy's own: nothing explores here)."""
    flown, cut = shield_cut(learner.env_config, batch)
    turn, moved = flown_turn(learner.env_config, batch)
    action = batch["action"]
    return {
        "cut": cut,
        "moved": moved,
        "speed": action[..., 0],
        "flown": flown,
        "turn": action[..., 1],
        "flown_turn": turn,
    }


def _nearest_free_target(state: dict[str, Tensor], b: int, point: Tensor) -> float:
    """From ``point`` (2,) in environment ``b`` to its nearest target still free (nan: none)."""
    alive = state["target_alive"][:, b]
    if not bool(alive.any()):
        return float("nan")
    offsets = state["target_pos"][:, :, b] - point[:, None]
    return float(offsets.norm(dim=0)[alive].min())


def diagnose(checkpoint: Path, episodes: int, seed: int = 777) -> dict[str, Any]:
    """The zone entries of ``episodes`` fresh episodes of a checkpoint's policy, and its
    critic's Q - G before them and everywhere (the report ``swarmdeck diagnose`` prints)."""
    if episodes < 1:
        raise ValueError(f"episodes: expected integer >= 1, got {episodes}")
    learner, saved = load_learner(checkpoint)
    env = make(
        saved["scenario"], n_envs=episodes, seed=seed, auto_reset=False, **saved["env_config"]
    )
    played = play(learner, env)
    returns = discounted_returns(played.reward, played.live, learner.config.gamma)
    bias = played.q - returns
    live = played.live[..., None].expand_as(bias)
    entries = played.entries
    report: dict[str, Any] = {
        "algo": saved["algo"],
        "scenario": saved["scenario"],
        "episodes": episodes,
        "seed": seed,
        "entries": len(entries),
        "tec": len(entries) / episodes,
        "env_tec": float(played.episode_tec.mean()),
        "steps_inside": _median_and_mean([e.steps_inside for e in entries]),
        "entry_step": _median_and_mean([e.step for e in entries]),
        "target_distance": _median_and_mean(
            [e.target_distance for e in entries if e.target_distance == e.target_distance]
        ),
        "critic": {
            "gamma": learner.config.gamma,
            "q_minus_return": {
                "all_steps": _median_and_mean(bias[live].tolist()),
                **{
                    f"{lag}_before_entry": _median_and_mean(
                        [float(bias[e.step - lag, e.env, e.uav]) for e in entries if e.step >= lag]
                    )
                    for lag in LAGS
                },
            },
            "return": {
                f"{lag}_before_entry": _median_and_mean(
                    [float(returns[e.step - lag, e.env, e.uav]) for e in entries if e.step >= lag]
                )
                for lag in LAGS
            },
            **_inside(played, bias, returns, learner.config.gamma),
        },
    }
    report["conflicts"] = _conflict_report(played, episodes, bias)
    if played.shield is not None:
        report["shield"] = _shield_report(played.shield, played.live, learner.env_config)
    return report


#: A conflict this many steps or fewer from a capture by one of its two UAVs is "at a capture".
NEAR_CAPTURE = 3


def _conflict_report(played: Played, episodes: int, bias: Tensor) -> dict[str, Any]:
    """The UAV-UAV conflicts: how many, what share of them were between two UAVs holding
    the same target or came within ``NEAR_CAPTURE`` steps of a capture by one of the two, and
    both UAVs' critic Q - G (``bias`` (T, B, N)) at ``LAGS`` steps before the onset."""
    conflicts = played.conflicts
    count = max(len(conflicts), 1)
    gaps = [c.capture_gap for c in conflicts if c.capture_gap is not None]
    assert played.episode_conflicts is not None
    return {
        "count": len(conflicts),
        "per_episode": len(conflicts) / episodes,
        "env_per_episode": float(played.episode_conflicts.mean()),
        "same_target_share": sum(c.same_target for c in conflicts) / count,
        "near_capture_share": sum(g <= NEAR_CAPTURE for g in gaps) / count,
        "steps_in_contact": _median_and_mean([c.steps_in_contact for c in conflicts]),
        "target_distance": _median_and_mean(
            [c.target_distance for c in conflicts if c.target_distance == c.target_distance]
        ),
        "capture_gap": _median_and_mean([float(g) for g in gaps]),
        "onset_step": _median_and_mean([c.step for c in conflicts]),
        "q_minus_return": {
            f"{lag}_before": _median_and_mean(
                [
                    float(bias[c.step - lag, c.env, u])
                    for c in conflicts
                    if c.step >= lag
                    for u in c.uavs
                ]
            )
            for lag in LAGS
        },
    }


def _shield_report(shield: dict[str, Tensor], live: Tensor, config: EnvConfig) -> dict[str, Any]:
    """The share of the UAVs' moves the shield cut, and on the cut ones the speed command
    against the speed flown and (with ``shield_slide``, on those that moved) the turn
    command's gap to the turn along the path flown, in command units (1 = the turn rate)."""
    live = live[..., None].expand_as(shield["cut"])
    cut = shield["cut"] & live
    steered = cut & shield["moved"]
    report: dict[str, Any] = {
        "slide": config.shield_slide,
        "moves": int(live.sum()),
        "cut_share": float(cut.sum() / live.sum().clamp(min=1)),
        "speed_command_cut": _median_and_mean(shield["speed"][cut].tolist()),
        "speed_flown_cut": _median_and_mean(shield["flown"][cut].tolist()),
        "turn_gap_cut": None,
    }
    if config.shield_slide:
        gap = (shield["turn"] - shield["flown_turn"])[steered].abs()
        report["turn_gap_cut"] = _median_and_mean(gap.tolist())
    return report


def _inside(
    played: Played, bias: Tensor, returns: Tensor, gamma: float
) -> dict[str, dict[str, dict[str, float] | None]]:
    """Q - G, G, and the critic's own one-step error Q_t - (r_t + gamma Q_t+1) at the
    observations k steps into a zone (``INSIDE``), for the entries that stayed that long.

    Row t of ``played`` holds the observation before step t, so the UAV of an entry at step
    ``e.step`` has been inside for k steps at row ``e.step + k`` when ``e.steps_inside >= k``;
    the one-step error needs row t + 1 in the episode too."""
    T = played.q.shape[0]
    at: dict[int, list[Entry]] = {
        k: [e for e in played.entries if e.steps_inside >= k and e.step + k < T] for k in INSIDE
    }

    def td(e: Entry, t: int) -> float | None:
        if t + 1 >= T or not bool(played.live[t + 1, e.env]):
            return None
        q, r, q_next = (
            float(x[i, e.env, e.uav])
            for x, i in ((played.q, t), (played.reward, t), (played.q, t + 1))
        )
        return q - (r + gamma * q_next)

    errors = {k: [v for e in at[k] if (v := td(e, e.step + k)) is not None] for k in INSIDE}
    return {
        "q_minus_return_inside": {
            f"{k}_inside": _median_and_mean([float(bias[e.step + k, e.env, e.uav]) for e in at[k]])
            for k in INSIDE
        },
        "return_inside": {
            f"{k}_inside": _median_and_mean(
                [float(returns[e.step + k, e.env, e.uav]) for e in at[k]]
            )
            for k in INSIDE
        },
        "td_error_inside": {f"{k}_inside": _median_and_mean(errors[k]) for k in INSIDE},
    }


def _median_and_mean(values: list[float]) -> dict[str, float] | None:
    """Median, mean and its 95 % interval of ``values``; None when there are none."""
    if not values:
        return None
    return {"median": statistics.median(values), **interval(values)}


def describe(report: dict[str, Any]) -> str:
    """The report as lines of text."""

    def figure(value: dict[str, float] | None, digits: int = 2) -> str:
        if value is None:
            return "-"
        return f"median {value['median']:.{digits}f}, mean {value['mean']:.{digits}f}"

    critic = report["critic"]
    lines = [
        f"{report['algo']} on {report['scenario']}: {report['entries']} zone entries in "
        f"{report['episodes']} episodes (tec {report['tec']:.3f})",
        f"  steps inside per entry: {figure(report['steps_inside'], 1)}",
        f"  episode step of the entry: {figure(report['entry_step'], 0)}",
        f"  nearest free target at the entry: {figure(report['target_distance'])}",
        f"  critic Q - realized return G (gamma {critic['gamma']}):",
        f"    all steps: {figure(critic['q_minus_return']['all_steps'])}",
    ]
    for lag in LAGS:
        bias = critic["q_minus_return"][f"{lag}_before_entry"]
        ret = critic["return"][f"{lag}_before_entry"]
        lines.append(f"    {lag:2d} steps before an entry: {figure(bias)} (G {figure(ret)})")
    for k in INSIDE:
        key = f"{k}_inside"
        lines.append(
            f"    {k:2d} steps inside a zone: {figure(critic['q_minus_return_inside'][key])} "
            f"(G {figure(critic['return_inside'][key])}; one-step error Q - (r + gamma Q') "
            f"{figure(critic['td_error_inside'][key])})"
        )
    conflicts = report["conflicts"]
    lines += [
        f"  UAV-UAV conflicts: {conflicts['count']} ({conflicts['per_episode']:.3f} an episode); "
        f"{conflicts['same_target_share']:.0%} between two UAVs holding the same target, "
        f"{conflicts['near_capture_share']:.0%} within {NEAR_CAPTURE} steps of a capture by "
        "one of the two",
        f"    steps in contact: {figure(conflicts['steps_in_contact'], 1)}; episode step of the "
        f"onset: {figure(conflicts['onset_step'], 0)}",
        f"    nearest free target from the pair: {figure(conflicts['target_distance'])}; steps "
        f"to the nearest capture by one of the two: {figure(conflicts['capture_gap'], 1)}",
    ]
    for lag in LAGS:
        bias = conflicts["q_minus_return"][f"{lag}_before"]
        lines.append(f"    {lag:2d} steps before a conflict, either UAV's Q - G: {figure(bias)}")
    shield = report.get("shield")
    if shield is not None:
        lines += [
            f"  threat shield (as trained{', sliding' if shield['slide'] else ''}): "
            f"{shield['cut_share']:.2%} of {shield['moves']} moves cut",
            f"    speed command on a cut move: {figure(shield['speed_command_cut'])} "
            f"(the speed flown: {figure(shield['speed_flown_cut'])}; -1 stop, 1 full speed)",
        ]
        if shield["turn_gap_cut"] is not None:
            lines.append(
                "    |turn command - turn along the path flown| on a cut move: "
                f"{figure(shield['turn_gap_cut'])} (1 = the turn rate)"
            )
    return "\n".join(lines)
