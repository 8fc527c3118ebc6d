"""One step of every battlefield as a pure function of the state: the env's hot path.

``StepKernel(config, device)(state, actions) -> (state, out)`` reads and returns plain dicts of
tensors with no data-dependent Python branching, so the same code runs eagerly or fused by
``torch.compile`` (equal to float rounding; the random streams are bit-identical).

Layout. The public tensors are ``(n_envs, n_agents, ...)``; the state is stored env-minor,
``(..., n_envs)``, so every operation runs over long contiguous rows of environments instead
of tiny trailing dimensions of 2 or 3 (measured on 2 cores: 4x faster eagerly and 3x when
compiled than the env-major layout). Shapes, with B = n_envs, N = n_uavs, M = n_targets,
K = n_threats, E = 2M + K + N:

    uav_pos (2, N, B) x/y rows, uav_heading (N, B) radians, uav_speed (N, B) per step,
    target_pos (2, M, B), target_heading (M, B) index into HEADINGS, target_alive (M, B),
    fuzzy_target_pos (2, M, B) what the team observes, threat_pos (2, K, B),
    assignment (N, B) target index, t (B,) step of the episode, draws (B,) steps ever taken
    (the RNG counter), rng_key (B,), assigned_dist (N, B), in_contact / in_warning
    (N, K + N, B) contacts of the previous step (to count onsets), capture_step (M, B),
    expected_time / initial_target (N, B), shield_on (B,) whether threat_shield acts in the
    episode (shield_share), and the episode accumulators ep_* (B,) or (N, B).

``out`` holds the public views: obs (B, N, D), reward and every reward term (B, N),
terminated and truncated (B,).
"""

import math

import torch
from torch import Tensor

from swarmdeck.env import rng
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.separation import flown_before, separate, share_flown

#: The 8 target headings, every 45 degrees, as unit vectors.
HEADINGS = [(math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)) for k in range(8)]

#: The reward terms reported separately every step, each (B, N), signed, unweighted.
REWARD_TERMS = (
    "progress",
    "capture",
    "threat_collision",
    "early_warning",
    "uav_conflict",
    "boundary",
    "time",
)

State = dict[str, Tensor]


def obs_layout(config: EnvConfig) -> dict[str, slice]:
    """Where each part of a UAV's observation vector lies (see ``StepKernel.observe``)."""
    N, M, K = config.n_uavs, config.n_targets, config.n_threats
    sizes = {
        "own_pos": 2,
        "own_heading": 2,
        "own_speed": 1,
        "assigned_offset": 2,
        "assigned_distance": 1,
        "mate_offsets": 2 * (N - 1),
        "mate_headings": 2 * (N - 1),
        "target_offsets": 2 * M,
        "target_alive": M,
        "target_mine": M,
        "threat_offsets": 2 * K,
        "threat_visible": K,
        "time": 1,
    }
    if config.threat_ego_features:
        sizes.update(threat_ego_offsets=2 * K, threat_edge_distance=K)
    if config.threat_contact_features:
        sizes.update(threat_inside=K, threat_heading_contact=K)
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


def weighted_reward(local: Tensor, config: EnvConfig, agent_dim: int) -> Tensor:
    """Each UAV's reward from local terms laid out with the UAVs along ``agent_dim``:
    ``local_reward_weight`` × its own plus ``global_reward_weight`` × the team's mean (§3.4).
    Linear, so it also weighs any part of the terms (the learners' zone curriculum)."""
    team = local.mean(agent_dim, keepdim=True)
    return config.local_reward_weight * local + config.global_reward_weight * team


def obs_dim(config: EnvConfig) -> int:
    """Length of one UAV's observation vector."""
    return max(int(part.stop) for part in obs_layout(config).values())


class StepKernel:
    """The step function of one config, with its constant tensors built once on the device."""

    def __init__(self, config: EnvConfig, device: torch.device) -> None:
        c = config
        N, M, K = c.n_uavs, c.n_targets, c.n_threats
        self.config = config
        self.headings = torch.tensor(HEADINGS, dtype=torch.float32, device=device).T.contiguous()
        self.rows = torch.arange(N, device=device)
        self.target_ids = torch.arange(M, device=device)[:, None]  # (M, 1)
        self.mates = torch.tensor(
            [[j for j in range(N) if j != i] for i in range(N)], dtype=torch.long, device=device
        ).reshape(N, N - 1)
        # Contact thresholds against [threat zones..., teammates...]; a UAV never touches itself.
        touch = [c.uav_radius + c.threat_radius] * K + [2 * c.uav_radius] * N
        self.touch = torch.tensor(touch, device=device)[None, :, None]  # (1, K + N, 1)
        self.warn = self.touch + c.warning_margin
        not_self = torch.ones(N, K + N, dtype=torch.bool, device=device)
        not_self[self.rows, K + self.rows] = False
        self.not_self = not_self[..., None]  # (N, K + N, 1)
        self.lanes = rng.lane_offsets(4 * M, device)
        #: Whether some episodes fly without threat_shield (shield_on), from the config's
        #: shield_share or once a curriculum lowers the env's share.
        self.partial_shield = c.threat_shield and c.shield_share < 1.0

    def compile(self) -> None:
        """Fuse each stage of the step with ``torch.compile``. The stages stay separate graphs
        on purpose: their outputs are then materialised once, instead of being recomputed
        inside every consumer (measured at 8192 envs: 17.7 ms per step as one graph, 13.5 ms as
        three)."""
        self.move = torch.compile(self.move, dynamic=False)  # type: ignore[method-assign]
        self.events = torch.compile(self.events, dynamic=False)  # type: ignore[method-assign]
        self.observe = torch.compile(self.observe, dynamic=False)  # type: ignore[method-assign]

    # ------------------------------------------------------------------------ the step
    def __call__(self, state: State, actions: Tensor) -> tuple[State, State]:
        """Advance every environment one step; ``actions`` (B, N, 2) in [-1, 1] (clipped)."""
        # ALGO LOGIC (environment): the order of one step is the model of the paper's world.
        state, boundary, flown, cuts = self.move(state, actions)
        state, out = self.events(state, boundary, flown, *cuts)
        out["obs"] = self.observe(state)
        return state, out

    def move(
        self, state: State, actions: Tensor
    ) -> tuple[State, Tensor, Tensor, tuple[Tensor, Tensor]]:
        """UAVs fly, targets move, the team observes fuzzy target positions. Returns the
        state, where UAVs were held at the boundary (N, B), the distance each flew (N, B) and
        where the threat shield and the separation layer cut a move (two (N, B); never
        without them)."""
        c = self.config
        s = dict(state)
        before = s["uav_pos"]
        boundary, cuts = self._fly_uavs(s, actions.permute(2, 1, 0))
        moved = s["uav_pos"] - before
        flown = (moved[0].square() + moved[1].square()).sqrt()
        u = rng.uniforms(s["rng_key"], s["draws"], self.lanes).T.reshape(4, c.n_targets, -1)
        s["draws"] = s["draws"] + 1
        self._move_targets(s, u)
        radius = torch.sqrt(-2.0 * torch.log1p(-u[2]))  # Box-Muller from (u2, u3)
        angle = (2 * math.pi) * u[3]
        noise = torch.stack((radius * angle.cos(), radius * angle.sin()))
        s["fuzzy_target_pos"] = s["target_pos"] + c.target_position_noise * noise
        return s, boundary, flown, cuts

    def events(
        self, state: State, boundary: Tensor, flown: Tensor, shielded: Tensor, separated: Tensor
    ) -> tuple[State, State]:
        """Contacts, captures, re-assignment, the reward terms and the episode counts."""
        c = self.config
        M, K = c.n_targets, c.n_threats
        s = dict(state)
        rel = relative_positions(s)  # (2, N, E, B)
        dist = (rel[0].square() + rel[1].square()).sqrt()  # (N, E, B)
        target_dist = dist[:, M : 2 * M]
        alive_before = s["target_alive"]
        touching = (target_dist <= c.capture_radius) & alive_before  # (N, M, B)
        captured_now = touching.any(0)
        s["target_alive"] = alive_before & ~captured_now
        s["t"] = s["t"] + 1
        s["capture_step"] = torch.where(captured_now, s["t"], s["capture_step"])

        held_dist, held = s["assigned_dist"], s["assignment"]
        s["assignment"] = self._reassign(s)
        s["assigned_dist"] = target_dist.gather(1, s["assignment"][:, None])[:, 0]
        if c.progress_potential:  # the potential -distance, 0 once every target has fallen
            left = torch.where(s["target_alive"].any(0), s["assigned_dist"], 0.0)
            closed = torch.where(alive_before.any(0), held_dist - left, 0.0)
        else:  # towards the target held before any re-assignment
            closed = held_dist - target_dist.gather(1, held[:, None])[:, 0]

        body_dist = dist[:, 2 * M :]  # (N, K + N, B): threat zones, then teammates
        contact = (body_dist < self.touch) & self.not_self
        warning = (body_dist < self.warn) & self.not_self
        new_contact = contact & ~s["in_contact"]
        new_warning = warning & ~s["in_warning"]
        s["in_contact"], s["in_warning"] = contact, warning

        # An episode ends once: when its last target falls, or when it reaches the step limit
        # (an env left un-reset with auto_reset=False reports no second end).
        terminated = ~s["target_alive"].any(0) & alive_before.any(0)
        running = s["target_alive"].any(0).to(torch.float32).expand(c.n_uavs, -1)
        f32 = torch.float32
        terms = {
            "progress": c.progress_weight * closed,
            "capture": c.capture_bonus * touching.sum(1).to(f32),
            "threat_collision": -c.threat_penalty * contact[:, :K].sum(1).to(f32)
            - c.threat_entry_penalty * new_contact[:, :K].sum(1).to(f32),
            "early_warning": -c.warning_penalty * warning.sum(1).to(f32),
            "uav_conflict": -c.conflict_penalty * contact[:, K:].sum(1).to(f32),
            "boundary": -c.boundary_penalty * boundary.to(f32),
            "time": -c.time_penalty * running,
        }
        if c.shield_penalty > 0:  # a config constant: the default step has no shield term
            cut = c.shield_penalty * shielded.to(f32)
            terms["threat_collision"] = terms["threat_collision"] - cut
        local = sum(terms.values(), torch.zeros_like(closed))  # (N, B)
        reward = weighted_reward(local, c, agent_dim=0)
        truncated = (s["t"] == c.max_steps) & ~terminated

        s["ep_reward"] = s["ep_reward"] + local.sum(0)
        s["ep_path_length"] = s["ep_path_length"] + flown
        s["ep_tec"] = s["ep_tec"] + new_contact[:, :K].sum((0, 1))
        s["ep_zone_steps"] = s["ep_zone_steps"] + contact[:, :K].any(1).sum(0)
        # A UAV pair appears twice (i sees j, j sees i): halve to count pairs.
        s["ep_uav_conflicts"] = s["ep_uav_conflicts"] + new_contact[:, K:].sum((0, 1)) * 0.5
        s["ep_early_warnings"] = (
            s["ep_early_warnings"]
            + new_warning[:, :K].sum((0, 1))
            + new_warning[:, K:].sum((0, 1)) * 0.5
        )
        s["ep_boundary_hits"] = s["ep_boundary_hits"] + boundary.sum(0)
        if c.threat_shield:
            s["ep_shield_steps"] = s["ep_shield_steps"] + shielded.sum(0)
        if c.uav_separation:
            s["ep_separation_steps"] = s["ep_separation_steps"] + separated.sum(0)

        out = {name: value.T.contiguous() for name, value in terms.items()}
        out["reward"] = reward.T.contiguous()
        out["terminated"], out["truncated"] = terminated, truncated
        return s, out

    def _fly_uavs(self, s: State, actions: Tensor) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """Eqs. (1)-(4), semi-implicit Euler: phi += omega, then (x, y) += v (cos phi, sin phi).
        UAVs are held inside the arena; returns (N, B) true where one was held, and two (N, B)
        true where ``threat_shield`` and ``uav_separation`` cut its move."""
        c = self.config
        actions = actions.clamp(-1.0, 1.0)  # (2, N, B)
        speed = (actions[0] + 1.0) * (0.5 * c.uav_max_speed)
        heading = s["uav_heading"] + actions[1] * c.uav_max_turn_rate
        heading = torch.remainder(heading + math.pi, 2 * math.pi) - math.pi
        direction = torch.stack((heading.cos(), heading.sin()))
        moved = s["uav_pos"] + speed * direction
        limit = c.arena_half_size - c.uav_radius
        held = moved.clamp(-limit, limit)
        boundary = (held != moved).any(0)
        shielded = separated = torch.zeros_like(boundary)
        if c.threat_shield and c.n_threats > 0:
            held, kept, shielded = self._shield(s, held)
            speed = speed * kept
        if c.uav_separation and c.n_uavs > 1:
            held, kept, separated = separate(c, s, held)
            speed = speed * kept
        s["uav_pos"], s["uav_heading"], s["uav_speed"] = held, heading, speed
        return boundary, (shielded, separated)

    def _shield(self, s: State, moved: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``EnvConfig.threat_shield``: the UAVs' positions after their moves (2, N, B) kept
        out of the sensed threat zones they are outside of, the fraction of each move's length
        flown (N, B), and where the shield cut a move (N, B). The move is the straight segment
        from the UAV's position to where the wall's clamp left it; one that crosses the circle
        ``shield_margin`` outside a zone's contact circle stops at its first crossing (so a
        move that would pass right through a zone is cut too), and one that starts inside that
        margin may only move outward. With ``shield_slide`` the rest of a cut move goes on
        along that circle's tangent (``_slide``). Should rounding still leave the point inside
        a zone, the UAV stays where it was, outside every zone it was not already in."""
        c = self.config
        pos = s["uav_pos"]
        reach = c.uav_radius + c.threat_radius
        step = (moved - pos)[:, :, None]  # (2, N, 1, B)
        start = pos[:, :, None] - s["threat_pos"][:, None]  # (2, N, K, B) zone centre to UAV
        start_sq = start.square().sum(0)
        outside = start_sq >= reach**2
        sensed = start_sq <= (c.sensing_range + c.threat_radius) ** 2
        keep, zone = flown_before(start, step, reach + c.shield_margin, outside & sensed).min(1)
        shielded = pos + keep * (moved - pos)
        cut = keep < 1.0
        if c.shield_slide:
            guarded = outside & sensed
            shielded = self._slide(s, moved, shielded, keep, zone, start_sq, guarded)
        end = shielded[:, :, None] - s["threat_pos"][:, None]
        entered = (end.square().sum(0) < reach**2) & outside & sensed
        stay = entered.any(1)  # (N, B)
        shielded = torch.where(stay, pos, shielded)
        cut = cut | stay
        # A slid move's share of the length flown; a stopped one's keep, 0 where it stayed.
        keep = share_flown(pos, moved, shielded) if c.shield_slide else torch.where(stay, 0.0, keep)
        if self.partial_shield:  # the episodes that drew no shield fly as they would
            shielded = torch.where(s["shield_on"], shielded, moved)
            keep = torch.where(s["shield_on"], keep, 1.0)
            cut = cut & s["shield_on"]
        return shielded, keep, cut

    def _slide(
        self,
        s: State,
        moved: Tensor,
        stopped: Tensor,
        keep: Tensor,
        zone: Tensor,
        start_sq: Tensor,
        guarded: Tensor,
    ) -> Tensor:
        """``EnvConfig.shield_slide``: from where the shield stopped a move (``stopped``,
        ``keep`` of it flown, short of zone ``zone``'s margin circle), the rest of the move
        without its part towards that zone's centre: along the circle's tangent, which never
        leads inside it. The slid point stands only if it keeps out of every guarded zone's
        margin circle that the UAV was outside of and comes no closer to one it was inside
        of, and inside the arena's wall; else the move stops."""
        c = self.config
        pos = s["uav_pos"]
        rest = (1.0 - keep) * (moved - pos)  # (2, N, B)
        centre = s["threat_pos"].gather(1, zone[None].expand(2, -1, -1))  # (2, N, B)
        normal = stopped - centre
        normal = normal / normal.norm(dim=0).clamp(min=1e-12)
        inward = (rest * normal).sum(0).clamp(max=0.0)
        limit = c.arena_half_size - c.uav_radius
        slid = (stopped + rest - inward * normal).clamp(-limit, limit)
        gap = (slid[:, :, None] - s["threat_pos"][:, None]).square().sum(0)  # (N, K, B)
        edge_sq = (c.uav_radius + c.threat_radius + c.shield_margin) ** 2
        clear = (gap >= torch.clamp(start_sq, max=edge_sq) - 1e-6) | ~guarded
        return torch.where(clear.all(1), slid, stopped)

    def _move_targets(self, s: State, u: Tensor) -> None:
        """Bernoulli switch among 8 headings, a speed drawn each step below the UAVs' (eq. 5),
        optional evasion, and a bounce off the boundary (targets patrol inside the arena)."""
        c = self.config
        heading = s["target_heading"]
        if c.target_turn_prob > 0:
            # u0 < p switches; u0 / p is then uniform in [0, 1) and picks the new heading.
            redraw = (u[0] * (8.0 / c.target_turn_prob)).long().clamp(max=7)
            heading = torch.where(u[0] < c.target_turn_prob, redraw, heading)
        speed = c.target_min_speed + (c.target_max_speed - c.target_min_speed) * u[1]
        if c.target_evasive:
            heading, speed = self._evade(s, heading, speed)
        pos = s["target_pos"] + (speed * s["target_alive"]) * self.headings[:, heading]
        limit = c.arena_half_size - c.target_radius
        out = pos.abs() > limit
        pos = torch.where(out, pos.sign() * (2 * limit) - pos, pos)
        heading = torch.where(out[0], (4 - heading).remainder(8), heading)
        heading = torch.where(out[1], (8 - heading).remainder(8), heading)
        s["target_pos"], s["target_heading"] = pos, heading

    def _evade(self, s: State, heading: Tensor, speed: Tensor) -> tuple[Tensor, Tensor]:
        """A target with a UAV inside its detection radius flees it at top speed, along the
        nearest of the 8 headings to straight away."""
        c = self.config
        away = s["target_pos"][:, :, None] - s["uav_pos"][:, None]  # (2, M, N, B)
        dist = (away[0].square() + away[1].square()).sqrt()  # (M, N, B)
        nearest = dist.argmin(1, keepdim=True)  # (M, 1, B)
        near_dist = dist.gather(1, nearest)[:, 0]
        vec = away.gather(2, nearest[None].expand(2, -1, -1, -1))[:, :, 0]  # (2, M, B)
        flee = torch.round(torch.atan2(vec[1], vec[0]) / (math.pi / 4)).long()
        threatened = near_dist < c.target_detection_radius
        heading = torch.where(threatened, flee.remainder(8), heading)
        speed = torch.where(threatened, torch.full_like(speed, c.target_max_speed), speed)
        return heading, speed

    def _reassign(self, s: State) -> Tensor:
        """§3.4: each UAV whose target was taken, in index order, takes the nearest living
        target by fuzzy position, preferring one that no teammate holds. (N, B)."""
        alive, assignment = s["target_alive"], s["assignment"]
        lost = ~alive.gather(0, assignment) & alive.any(0)  # (N, B)
        if not torch.compiler.is_compiling() and not bool(lost.any()):
            return assignment  # eager shortcut; the compiled path is branch-free
        mine = assignment[:, None] == self.target_ids  # (N, M, B)
        held = (mine & ~lost[:, None]).any(0)  # (M, B) targets kept by UAVs that still have one
        offset = s["fuzzy_target_pos"][:, None] - s["uav_pos"][:, :, None]  # (2, N, M, B)
        fuzzy_dist = (offset[0].square() + offset[1].square()).sqrt()
        penalty = 1e4 * (~alive).to(torch.float32)
        columns = []
        for i in range(self.config.n_uavs):
            cost = fuzzy_dist[i] + 100.0 * held.to(torch.float32) + penalty  # (M, B)
            choice = cost.argmin(0)
            columns.append(torch.where(lost[i], choice, assignment[i]))
            held = held | ((choice == self.target_ids) & lost[i])
        return torch.stack(columns)

    # --------------------------------------------------------------------- observation
    def observe(self, s: State) -> Tensor:
        """Each UAV's incomplete view, (B, N, D), lengths scaled by the arena's half size, in
        the order of ``obs_layout`` (pairs of coordinates as all x, then all y):

        own position, heading (cos, sin), speed / max | assigned target's fuzzy offset and
        distance | teammates' offsets and headings | every target's fuzzy offset (zero once
        captured), alive flag, is-mine flag | every threat zone's offset and visibility flag,
        zeros outside the sensing range | elapsed fraction of the episode | with
        ``threat_ego_features``, every threat zone's offset in the UAV's heading frame (ahead,
        left) and the distance to its contact edge, zeros outside the sensing range | with
        ``threat_contact_features``, every threat zone's inside flag and how soon the current
        heading meets its contact edge (``EnvConfig.threat_contact_features``). No target
        heading or speed is observed, nor any threat zone beyond the sensing range.
        """
        c = self.config
        N, M, K = c.n_uavs, c.n_targets, c.n_threats
        rel = relative_positions(s)
        B = rel.shape[-1]
        scale = 1.0 / c.arena_half_size
        heading = torch.stack((s["uav_heading"].cos(), s["uav_heading"].sin()))  # (2, N, B)
        alive = s["target_alive"][None].expand(N, M, B)
        fuzzy = rel[:, :, :M] * scale * alive  # (2, N, M, B)
        index = s["assignment"][None, :, None].expand(2, N, 1, B)
        assigned = fuzzy.gather(2, index)[:, :, 0]  # (2, N, B)
        threats = rel[:, :, 2 * M : 2 * M + K]  # (2, N, K, B)
        visible = threats.square().sum(0) <= (c.sensing_range + c.threat_radius) ** 2
        mates = rel[:, :, 2 * M + K :][:, self.rows[:, None], self.mates] * scale

        def rows(x: Tensor) -> Tensor:  # (2, N, P, B) -> (2P, N, B)
            return x.transpose(1, 2).reshape(-1, N, B)

        mine = s["assignment"][:, None] == self.target_ids
        parts = [
            s["uav_pos"] * scale,
            heading,
            (s["uav_speed"] / c.uav_max_speed)[None],
            assigned,
            (assigned[0].square() + assigned[1].square()).sqrt()[None],
            rows(mates),
            rows(heading[:, self.mates]),
            rows(fuzzy),
            alive.to(torch.float32).transpose(0, 1),
            mine.to(torch.float32).transpose(0, 1),
            rows(threats * scale * visible),
            visible.to(torch.float32).transpose(0, 1),
            (s["t"].to(torch.float32) / c.max_steps).expand(1, N, B),
        ]
        if c.threat_ego_features:
            cos, sin = heading[:, :, None]  # (N, 1, B) each
            ahead = cos * threats[0] + sin * threats[1]  # (N, K, B)
            left = cos * threats[1] - sin * threats[0]
            edge = threats.square().sum(0).sqrt() - (c.threat_radius + c.uav_radius)
            parts += [
                rows(torch.stack((ahead, left)) * scale * visible),
                (edge * scale * visible).transpose(0, 1),
            ]
        if c.threat_contact_features:
            parts += self._contact_features(heading, threats, visible)
        return torch.cat(parts).permute(2, 1, 0).contiguous()

    def _contact_features(self, heading: Tensor, threats: Tensor, visible: Tensor) -> list[Tensor]:
        """(K, N, B) inside flags and heading-contact imminence (``threat_contact_features``)
        from the headings (2, N, B) and the zones' offsets (2, N, K, B)."""
        c = self.config
        cos, sin = heading[:, :, None]
        ahead = cos * threats[0] + sin * threats[1]  # (N, K, B), unscaled
        left = cos * threats[1] - sin * threats[0]
        reach = c.threat_radius + c.uav_radius  # the contact distance
        inside = threats.square().sum(0) < reach**2
        half_chord = (reach**2 - left.square()).clamp(min=0.0).sqrt()
        hit = (left.abs() <= reach) & (ahead + half_chord > 0)  # the heading's ray meets it
        along = (ahead - half_chord).clamp(min=0.0)  # distance to the contact edge on the ray
        horizon = max(c.sensing_range, c.uav_max_speed)
        soon = torch.where(hit, (1.0 - along / horizon).clamp(min=0.0), 0.0)
        return [
            (inside & visible).to(torch.float32).transpose(0, 1),
            (soon * visible).transpose(0, 1),
        ]


def relative_positions(s: State) -> Tensor:
    """(2, N, E, B): fuzzy targets, true targets, threat zones, UAVs, minus each UAV."""
    others = torch.cat((s["fuzzy_target_pos"], s["target_pos"], s["threat_pos"], s["uav_pos"]), 1)
    return others[:, None] - s["uav_pos"][:, :, None]
