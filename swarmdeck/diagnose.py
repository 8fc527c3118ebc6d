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
"""

import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env import make
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.evaluate import interval, load_learner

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
    running = torch.ones(B, dtype=torch.bool, device=env.device)
    episode_tec = torch.zeros(B, device=env.device)
    entries: list[Entry] = []
    ongoing: dict[tuple[int, int, int], Entry] = {}
    qs, rewards, lives = [], [], []
    shield: dict[str, list[Tensor]] = {}
    for step in range(env.config.max_steps):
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
        for key in list(ongoing):
            if inside[key]:
                ongoing[key].steps_inside += 1
            else:
                del ongoing[key]
        for uav, zone, b in (inside & ~inside_before).nonzero().tolist():
            entry = Entry(step, uav, b, _nearest_free_target(s, uav, b), steps_inside=1)
            entries.append(entry)
            ongoing[(uav, zone, b)] = entry
        inside_before = inside
        ended = out.done & running
        if out.episode is not None and bool(ended.any()):
            episode_tec[ended] = out.episode["tec"][ended]
        running &= ~out.done
        obs = out.obs
        if not bool(running.any()):
            break
    stacked = {name: torch.stack(rows) for name, rows in shield.items()} if shield else None
    return Played(
        entries, torch.stack(qs), torch.stack(rewards), torch.stack(lives), episode_tec, stacked
    )


def _shield_step(learner: MADDPG, batch: dict[str, Tensor]) -> dict[str, Tensor]:
    """One step's (B, N) rows of ``Played.shield``, from the transition the replay would
    store (the action in it is the policy's own: nothing explores here)."""
    flown, cut = learner.shield_cut(batch)
    turn, moved = learner.flown_turn(batch)
    action = batch["action"]
    return {
        "cut": cut,
        "moved": moved,
        "speed": action[..., 0],
        "flown": flown,
        "turn": action[..., 1],
        "flown_turn": turn,
    }


def _nearest_free_target(state: dict[str, Tensor], uav: int, b: int) -> float:
    alive = state["target_alive"][:, b]
    if not bool(alive.any()):
        return float("nan")
    offsets = state["target_pos"][:, :, b] - state["uav_pos"][:, uav, b, None]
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
    if played.shield is not None:
        report["shield"] = _shield_report(played.shield, played.live, learner.env_config)
    return report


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
