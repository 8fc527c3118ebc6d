"""The classical, non-learning reference planner: task assignment plus a potential field.

``ClassicalPlanner(config, env_config).act(env)`` returns the (B, N, 2) actions of every UAV in
every environment, fully batched (loops run over agents, targets or algorithm iterations, never
over environments). Each step it

1. perceives the battlefield: with ``full_information`` the true target and threat positions
   (every threat zone); otherwise only what the UAVs' observation vectors hold (the fuzzy
   target positions, and for each UAV the threat zones inside its own sensing range);
2. assigns UAVs to living targets by an exact batched Hungarian algorithm (or a batched greedy,
   or keeps the environment's assignment), and keeps that assignment until a target is
   captured, an episode restarts, or a new one is cheaper by ``reassign_margin``;
3. steers by a potential field: a unit attraction toward the assigned target (its perceived
   position, optionally led by ``lookahead`` steps of estimated motion), Khatib-style
   repulsion from the known threat zones (rising to ``max_repulsion`` at their early-warning
   ring), with a tangential part so a UAV slides around a zone instead of stalling in front
   of it (on a remembered side, the shorter way unless a wall closes it), and repulsion from
   teammates and from the arena's walls;
4. turns toward the field's heading at up to the maximum turn rate, at full speed unless even
   this step's full turn leaves the heading off the desired one: then slower, by the cosine of
   what is left, down to hovering (turning in place) when that is 90 degrees or more.

``pure_pursuit(env)`` is the naive baseline: fly at full speed straight at the assigned fuzzy
target, with no avoidance at all.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from swarmdeck.algos.assignment import (
    assignment_cost_matrix,
    greedy,
    hungarian_duals,
    matching_cost,
    matching_lower_bound,
    targets_of,
)
from swarmdeck.algos.configs import ClassicalConfig
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.dynamics import obs_layout

#: The assignment rules of ``ClassicalConfig.assignment``.

#: EMA weight of the newest displacement in the target velocity estimate (used by lookahead):
#: true positions move smoothly, fuzzy ones carry fresh noise every step and need more smoothing.
VELOCITY_SMOOTHING = {True: 0.5, False: 0.1}


#: Radians by which the other side around a threat zone must be shorter before a UAV that is
#: already going around it on one side turns to the other.
DETOUR_HYSTERESIS = 0.5


# ------------------------------------------------------------------------------ perception
@dataclass
class Perception:
    """What the planner knows this step, (B, ...), lengths in arena units."""

    pos: Tensor
    """(B, N, 2) UAV positions."""
    heading: Tensor
    """(B, N) UAV headings, radians."""
    target_offset: Tensor
    """(B, N, M, 2) each target's perceived position minus each UAV's."""
    target_pos: Tensor
    """(B, M, 2) perceived target positions (from UAV 0's view)."""
    alive: Tensor
    """(B, M) targets not yet captured."""
    threat_offset: Tensor
    """(B, N, K, 2) each threat zone's centre minus each UAV's position (0 where unknown)."""
    threat_known: Tensor
    """(B, N, K) the UAV knows the zone."""
    env_assignment: Tensor
    """(B, N) the environment's assignment."""


def perceive(env: UAVSwarmEnv, full_information: bool) -> Perception:
    """The planner's view of ``env``: the true state, or only the UAVs' observation vectors."""
    if full_information:
        pos = env.uav_pos
        B, N, K = pos.shape[0], pos.shape[1], env.n_threats
        return Perception(
            pos=pos,
            heading=env.uav_heading,
            target_offset=env.target_pos[:, None] - pos[:, :, None],
            target_pos=env.target_pos,
            alive=env.target_alive,
            threat_offset=env.threat_pos[:, None] - pos[:, :, None],
            threat_known=torch.ones(B, N, K, dtype=torch.bool, device=pos.device),
            env_assignment=env.assignment,
        )
    c, obs = env.config, env.obs
    B, N, M, K = obs.shape[0], c.n_uavs, c.n_targets, c.n_threats
    layout, h = obs_layout(c), c.arena_half_size

    def pairs(name: str, count: int) -> Tensor:  # all x then all y -> (B, N, count, 2)
        return obs[..., layout[name]].reshape(B, N, 2, count).transpose(-1, -2) * h

    pos = obs[..., layout["own_pos"]] * h
    cos_sin = obs[..., layout["own_heading"]]
    target_offset = pairs("target_offsets", M)
    return Perception(
        pos=pos,
        heading=torch.atan2(cos_sin[..., 1], cos_sin[..., 0]),
        target_offset=target_offset,
        target_pos=pos[:, 0, None] + target_offset[:, 0],
        alive=obs[:, 0, layout["target_alive"]] > 0.5,
        threat_offset=pairs("threat_offsets", K),
        threat_known=obs[..., layout["threat_visible"]] > 0.5,
        env_assignment=obs[..., layout["target_mine"]].argmax(-1),
    )


# -------------------------------------------------------------------------------- steering
def _norm(x: Tensor) -> Tensor:
    """Euclidean length over the last dimension (faster here than ``Tensor.norm``)."""
    return x.square().sum(-1).sqrt()


def _khatib(gap: Tensor, reach: float, gain: float, cap: float) -> Tensor:
    """Repulsion magnitude gain * (reach / gap - 1) for 0 < gap < reach, 0 beyond, at most
    ``cap`` (which it is at and inside the ring, gap <= 0)."""
    floor = 1e-6 * reach
    return (gain * (reach / gap.clamp(min=floor) - 1.0)).clamp(0.0, cap)


def steer(desired: Tensor, heading: Tensor, env_config: EnvConfig) -> Tensor:
    """Actions (B, N, 2) that turn from ``heading`` toward ``desired`` (radians, (B, N)) at
    up to the maximum turn rate; full speed unless the heading left after this step's turn is
    off the desired one, then the speed falls with its cosine (hovering to turn when the
    desired heading is more than max_turn_rate + 90 degrees away)."""
    error = torch.remainder(desired - heading + math.pi, 2 * math.pi) - math.pi
    turn_rate = env_config.uav_max_turn_rate
    turn = (error / turn_rate).clamp(-1.0, 1.0)
    residual = (error.abs() - turn_rate).clamp(min=0.0)
    speed = torch.cos(residual.clamp(max=math.pi / 2))
    return torch.stack(((2.0 * speed - 1.0).clamp(-1.0, 1.0), turn), -1)


class ClassicalPlanner:
    """Assignment plus potential field; see the module docstring. Keeps, between calls, the
    assignment and the target velocity estimate of every environment of the env it acts in,
    and forgets them where an episode restarts (its step counter does not advance by one)."""

    def __init__(self, config: ClassicalConfig, env_config: EnvConfig) -> None:
        self.config = config
        self.env_config = env_config
        self._assignment: Tensor | None = None
        self._cols: Tensor | None = None
        self._last_t: Tensor | None = None
        self._prev_target: Tensor | None = None
        self._velocity: Tensor | None = None
        self._side: Tensor | None = None
        self._duals: Tensor | None = None
        self.switches = torch.zeros(0, dtype=torch.long)
        """(B,) assignment changes made for a cheaper matching (not forced by a capture or a
        new episode) in each environment since the planner first acted or was reset."""

    @property
    def assignment(self) -> Tensor | None:
        """(B, N) the target each UAV steered toward at the last ``act`` (None before)."""
        return self._assignment

    def reset(self) -> None:
        """Forget every environment's assignment, velocity estimate and switch count."""
        self._assignment = self._cols = self._last_t = None
        self._prev_target = self._velocity = self._side = self._duals = None

    #: What the planner keeps between calls (each a tensor, or None before it first acts).
    MEMORY = ("_assignment", "_cols", "_last_t", "_prev_target", "_velocity", "_side", "_duals")

    def state_dict(self) -> dict[str, Tensor]:
        """What it keeps between calls (its memory of each environment), for checkpoints."""
        state = {name: getattr(self, name) for name in self.MEMORY}
        kept = {name: value.clone() for name, value in state.items() if value is not None}
        return {**kept, "switches": self.switches.clone()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        """Restore what ``state_dict`` returned: the next ``act`` continues as this one's."""
        for name in self.MEMORY:
            setattr(self, name, state[name].clone() if name in state else None)
        self.switches = state["switches"].clone()

    def _detour_side(
        self, view: Perception, away: Tensor, to_goal: Tensor, near: Tensor, fresh: Tensor
    ) -> Tensor:
        """(B, N, K) the side, +1 counter-clockwise or -1 clockwise, on which each UAV goes
        around each threat zone: the shorter arc from the UAV to its target around the zone's
        centre, unless that arc runs where the zone's early-warning ring leaves no room
        before a wall. Remembered while the UAV stays near the zone (so fuzzy noise does not
        flip it), and changed only for an arc shorter by DETOUR_HYSTERESIS or a blocked one."""
        c = self.env_config
        B, N, K = near.shape
        if self._side is None or self._side.shape != (B, N, K):
            self._side = torch.zeros(B, N, K, device=near.device)
        start = torch.atan2(away[..., 1], away[..., 0])  # the UAV's angle around the centre
        goal = away + to_goal[:, :, None]
        ccw = torch.remainder(torch.atan2(goal[..., 1], goal[..., 0]) - start, 2 * math.pi)
        cw = 2 * math.pi - ccw
        centre = view.pos[:, :, None] - away
        reach = c.threat_radius + c.uav_radius + c.warning_margin + c.uav_max_speed
        limit = c.arena_half_size - c.uav_radius
        walls = torch.tensor([0.0, math.pi / 2, math.pi, -math.pi / 2], device=near.device)
        no_room = torch.stack(
            (
                centre[..., 0] + reach > limit,
                centre[..., 1] + reach > limit,
                centre[..., 0] - reach < -limit,
                centre[..., 1] - reach < -limit,
            ),
            -1,
        )  # (B, N, K, 4): east, north, west, south
        offset = torch.remainder(walls - start[..., None], 2 * math.pi)
        blocked_ccw = (no_room & (offset < ccw[..., None])).any(-1)
        blocked_cw = (no_room & (2 * math.pi - offset < cw[..., None])).any(-1)
        score_ccw = ccw + 2 * math.pi * blocked_ccw
        score_cw = cw + 2 * math.pi * blocked_cw
        prefer = torch.where(score_ccw <= score_cw, 1.0, -1.0)
        kept = torch.where(fresh[:, None, None] | ~near, 0.0, self._side)
        keep_score = torch.where(kept > 0, score_ccw, score_cw)
        best_score = torch.minimum(score_ccw, score_cw)
        switch = (kept == 0) | (keep_score > best_score + DETOUR_HYSTERESIS)
        side = torch.where(switch, prefer, kept)
        self._side = torch.where(near, side, 0.0)
        return side

    def act(self, env: UAVSwarmEnv) -> Tensor:
        """(B, N, 2) actions in [-1, 1] for the current step of every environment."""
        cfg, c = self.config, self.env_config
        view = perceive(env, cfg.full_information)
        t = env.t.to(view.pos.device)
        B, N = view.pos.shape[:2]
        if (
            self._assignment is None
            or self._prev_target is None
            or self._assignment.shape != (B, N)
            or self._prev_target.shape != view.target_pos.shape
        ):
            self._assignment = view.env_assignment.clone()
            self._cols = self._assignment.clone()
            self._last_t = t - 2  # no continuity: everything starts fresh
            self._prev_target = view.target_pos.clone()
            self._velocity = torch.zeros_like(view.target_pos)
            self.switches = torch.zeros(B, dtype=torch.long, device=view.pos.device)
        assert self._last_t is not None
        assert self._prev_target is not None
        assert self._velocity is not None
        continued = t == self._last_t + 1
        fresh = ~continued & (t != self._last_t)  # a new episode (or a jump): forget it

        # The target velocity estimate, for the lead.
        beta = VELOCITY_SMOOTHING[cfg.full_information]
        moved = view.target_pos - self._prev_target
        velocity = torch.where(
            continued[:, None, None], (1 - beta) * self._velocity + beta * moved, self._velocity
        )
        self._velocity = torch.where(fresh[:, None, None], 0.0, velocity)
        self._prev_target, self._last_t = view.target_pos.clone(), t.clone()

        # The assignment: kept unless an episode began, a held target was captured, or a
        # matching cheaper by reassign_margin exists. A lower bound on every matching's cost
        # (from the column potentials of the last exact solve) skips the search in the
        # environments where no matching can be that much cheaper.
        dist = _norm(view.target_offset)  # (B, N, M)
        if cfg.assignment == "env":
            assignment = view.env_assignment
        else:
            assert self._cols is not None
            cost = assignment_cost_matrix(dist, view.alive)
            if self._duals is None or self._duals.shape != (B, cost.shape[2]):
                self._duals = torch.zeros(B, cost.shape[2], dtype=cost.dtype, device=cost.device)
            current = matching_cost(cost, self._cols)
            lost = ~view.alive.gather(1, self._assignment).all(1) & view.alive.any(1)
            slack = current - matching_lower_bound(cost, self._duals)
            need = fresh | lost | (slack > cfg.reassign_margin)
            assignment = self._assignment
            if bool(need.any()):
                idx = need.nonzero()[:, 0]
                if cfg.assignment == "hungarian":
                    cols, duals = hungarian_duals(cost[idx])
                    self._duals = self._duals.index_copy(0, idx, duals)
                else:
                    cols = greedy(cost[idx])
                better = current[idx] - matching_cost(cost[idx], cols) > cfg.reassign_margin
                switch = (fresh | lost)[idx] | better
                idx, cols = idx[switch], cols[switch]
                self._cols = self._cols.index_copy(0, idx, cols)
                new_targets = targets_of(cols, dist[idx], view.alive[idx])
                assignment = assignment.index_copy(0, idx, new_targets)
                self.switches = self.switches.index_add(
                    0, idx, (~(fresh | lost)[idx]).to(torch.long)
                )
        self._assignment = assignment

        # Attraction toward the assigned target (led by the velocity estimate).
        index = assignment[..., None, None].expand(B, N, 1, 2)
        to_goal = view.target_offset.gather(2, index)[:, :, 0]  # (B, N, 2)
        if cfg.lookahead > 0:
            lead_time = (_norm(to_goal)[..., None] / c.uav_max_speed).clamp(max=cfg.lookahead)
            target_velocity = self._velocity.gather(1, assignment[..., None].expand(B, N, 2))
            to_goal = to_goal + lead_time * target_velocity
        goal_dist = _norm(to_goal)[..., None]
        attract = to_goal / goal_dist.clamp(min=1e-9)
        force = attract.clone()

        # Threat zones: radial repulsion from the early-warning ring, and a tangential push
        # around a zone that lies toward the target, on a remembered side (below).
        away = -view.threat_offset  # (B, N, K, 2) from each zone's centre to the UAV
        zone_dist = _norm(away)
        normal = away / zone_dist.clamp(min=1e-9)[..., None]
        ring = c.threat_radius + c.uav_radius + c.warning_margin
        cap = cfg.max_repulsion
        gap = zone_dist - ring
        known = view.threat_known
        radial = _khatib(gap, cfg.repulsion_range, cfg.repulsion_gain, cap) * known
        nearness = (1.0 - gap / cfg.repulsion_range).clamp(0.0, 1.0) * known
        side = self._detour_side(view, away, to_goal, nearness > 0, fresh)
        tangent = side[..., None] * torch.stack((-normal[..., 1], normal[..., 0]), -1)
        blocking = (-(normal * attract[:, :, None]).sum(-1)).clamp(min=0.0)
        against = (-(tangent * attract[:, :, None]).sum(-1)).clamp(min=0.0) * (blocking > 0)
        sideways = cfg.tangential_gain * nearness * (blocking + against)
        force = force + (radial[..., None] * normal + sideways[..., None] * tangent).sum(2)

        # Teammates: mutual repulsion, capped at their early-warning ring.
        if N > 1:
            apart = view.pos[:, :, None] - view.pos[:, None]  # (B, N, N, 2) from j to i
            mate_dist = _norm(apart)
            not_self = ~torch.eye(N, dtype=torch.bool, device=force.device)
            mate_gap = mate_dist - (2 * c.uav_radius + c.warning_margin)
            push = _khatib(mate_gap, cfg.uav_repulsion_range, cfg.uav_repulsion_gain, cap)
            push = push * not_self
            force = force + (push[..., None] * apart / mate_dist.clamp(min=1e-9)[..., None]).sum(2)

        # Walls: the farthest a UAV can fly is arena_half_size - uav_radius on each axis.
        limit = c.arena_half_size - c.uav_radius
        force = (
            force
            + _khatib(view.pos + limit, cfg.wall_range, cfg.repulsion_gain, cap)
            - _khatib(limit - view.pos, cfg.wall_range, cfg.repulsion_gain, cap)
        )

        desired = torch.atan2(force[..., 1], force[..., 0])
        actions = steer(desired, view.heading, c)
        idle = ~view.alive.any(1)  # nothing left to chase: hover
        hover = torch.tensor([-1.0, 0.0], device=actions.device)
        return torch.where(idle[:, None, None], hover, actions)


def pure_pursuit(env: UAVSwarmEnv) -> Tensor:
    """The naive baseline, (B, N, 2): full speed, turning straight at the environment's
    assigned fuzzy target (read from the observation), with no avoidance of anything."""
    c, obs = env.config, env.obs
    layout = obs_layout(c)
    offset = obs[..., layout["assigned_offset"]]
    cos_sin = obs[..., layout["own_heading"]]
    desired = torch.atan2(offset[..., 1], offset[..., 0])
    heading = torch.atan2(cos_sin[..., 1], cos_sin[..., 0])
    error = torch.remainder(desired - heading + math.pi, 2 * math.pi) - math.pi
    turn = (error / c.uav_max_turn_rate).clamp(-1.0, 1.0)
    return torch.stack((torch.ones_like(turn), turn), -1)
