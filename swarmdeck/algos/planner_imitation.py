"""``planner_imitation``: an actor loss that teaches the actors the classical planner's moves
(learning from a demonstrator, as DDPGfD does, with the Q-filter of Nair et al. 2018; not the
paper's method).

In training the classical planner, with the learners' own incomplete information, chooses a
move for every UAV at every step beside the policy (``teacher``); the replay stores it with
the move the policy flew. The loss pulls each actor's fresh action toward the planner's on
the sampled transitions, where the filter keeps them: where the UAV's critic values the
planner's move above the actor's, and, with ``planner_imitation_zone_trust``, wherever the UAV
is near a threat zone it sees; there, with ``planner_imitation_zone_pure``, the lesson alone
makes the actor's loss, and ``planner_imitation_zone_weight`` weighs the lesson more (or
less) than elsewhere. Shapes: N UAVs, b batch.
"""

import math
from collections.abc import Callable

import torch
from torch import Tensor

from swarmdeck.algos.classical import ClassicalPlanner
from swarmdeck.algos.configs import ClassicalConfig, MaddpgConfig
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.dynamics import obs_layout


def teacher(env_config: EnvConfig, assignment: str = "hungarian") -> ClassicalPlanner:
    """The planner that demonstrates: its defaults, so the information it has is the UAVs'
    observations (fuzzy targets, the threat zones in each UAV's sensing range), with the
    target ``assignment`` of ``planner_imitation_assignment``."""
    return ClassicalPlanner(ClassicalConfig(assignment=assignment), env_config)


def planner_advantage(value: Callable[[Tensor], Tensor], taught: Tensor, actor_q: Tensor) -> Tensor:
    """(N, b) how much more each UAV's critic values the planner's stored move (``taught``
    (b, N, 2)) than the actor's, whose value is ``actor_q`` (N, b). ``value`` maps every
    UAV's own action (N, b, 2), the others' staying as stored, to what each actor follows
    (``MADDPG.own_action_value``)."""
    return value(taught.transpose(0, 1)) - actor_q


def q_filter(advantage: Tensor) -> Tensor:
    """(N, b) the Q-filter of ``planner_imitation_filter``: where the critic values the
    planner's move strictly above the actor's (``advantage`` from ``planner_advantage``)."""
    return advantage > 0


def nearest_zone_edge(env_config: EnvConfig, obs: Tensor) -> Tensor:
    """(N, b) how far each UAV is from the contact edge (the zone's radius plus the UAV's) of
    the nearest threat zone its observation (``obs`` (b, N, D)) shows it, below 0 inside
    one, inf where it sees none."""
    c, layout = env_config, obs_layout(env_config)
    b, N, K = obs.shape[0], obs.shape[1], c.n_threats
    if K == 0:
        return torch.full((N, b), math.inf, device=obs.device)
    # The observed offsets to the zones' centres, all x then all y -> (b, N, K, 2).
    offsets = obs[..., layout["threat_offsets"]].reshape(b, N, 2, K).transpose(-1, -2)
    edge = torch.linalg.vector_norm(offsets * c.arena_half_size, dim=-1) - (
        c.threat_radius + c.uav_radius
    )
    seen = obs[..., layout["threat_visible"]] > 0.5
    return torch.where(seen, edge, math.inf).amin(-1).transpose(0, 1)


def near_zones(env_config: EnvConfig, obs: Tensor, margin: float) -> Tensor:
    """(N, b) where a UAV's observation (``obs`` (b, N, D)) shows it a threat zone whose
    contact edge lies less than ``margin`` away, or the UAV inside one."""
    return nearest_zone_edge(env_config, obs) < margin


def near_where(config: MaddpgConfig, env_config: EnvConfig, obs: Tensor) -> Tensor | None:
    """(N, b) the pairs of the stored observations ``obs`` (b, N, D) that are near a zone at
    ``planner_imitation_zone_trust``'s margin (``near_zones``), None without the trust: where
    the filter stands aside, the critic's term leaves with ``planner_imitation_zone_pure``,
    and the lesson weighs ``planner_imitation_zone_weight``."""
    if config.planner_imitation_zone_trust == 0:
        return None
    return near_zones(env_config, obs, config.planner_imitation_zone_trust)


def taught_where(
    config: MaddpgConfig,
    batch: dict[str, Tensor],
    value: Callable[[Tensor], Tensor],
    actor_q: Tensor,
    near: Tensor | None,
) -> Tensor | None:
    """(N, b) the (agent, transition) pairs the lesson teaches on, None for all of them
    (without ``planner_imitation_filter``): where the Q-filter keeps the planner's move
    (``value`` and ``actor_q`` as in ``planner_advantage``), and wherever ``near`` (from
    ``near_where``) holds."""
    if not config.planner_imitation_filter:
        return None
    keep = q_filter(planner_advantage(value, batch["teacher_action"], actor_q))
    return keep if near is None else keep | near


def critic_share(config: MaddpgConfig, near: Tensor | None) -> Tensor | None:
    """(N, b) where the critic's value of the actor's move counts in the actor's loss: 0 with
    ``planner_imitation_zone_pure`` on the pairs ``near`` (from ``near_where``) holds, 1
    elsewhere; None for everywhere."""
    if not config.planner_imitation_zone_pure or near is None:
        return None
    return (~near).float()


def lesson_weight(config: MaddpgConfig, keep: Tensor | None, near: Tensor | None) -> Tensor | None:
    """(N, b) each pair's weight in the lesson, as a multiple of ``planner_imitation``: 0
    where the filter refuses the planner (``keep`` from ``taught_where``),
    ``planner_imitation_zone_weight`` on the pairs ``near`` holds, 1 elsewhere; None for 1
    everywhere."""
    weight = None if keep is None else keep.float()
    if near is not None and config.planner_imitation_zone_weight != 1:
        zone = torch.where(near, config.planner_imitation_zone_weight, 1.0)
        weight = zone if weight is None else weight * zone
    return weight


def planner_gap(fresh: Tensor, taught: Tensor, weight: Tensor | None) -> Tensor:
    """(N,) the loss per agent: the mean over the batch of the squared distance of each fresh
    action (``fresh`` (N, b, 2)) to the planner's stored one (``taught`` (b, N, 2)), each pair
    weighed by ``weight`` (N, b) (``lesson_weight``; 1 when None)."""
    gap = (fresh - taught.transpose(0, 1)).square().sum(-1)  # (N, b)
    if weight is not None:
        gap = gap * weight.to(gap.dtype)
    return gap.mean(1)


def kept_share(keep: Tensor | None) -> float:
    """The share of (agent, transition) pairs the filter kept (1 without a filter)."""
    return 1.0 if keep is None else float(torch.count_nonzero(keep)) / keep.numel()
