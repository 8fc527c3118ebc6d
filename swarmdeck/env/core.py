"""The batched multi-UAV battlefield (paper sections 2 and 4): state, spawning, auto-reset.

``UAVSwarmEnv`` holds ``n_envs`` battlefields as tensors shaped ``(n_envs, ...)`` on one device
(see swarmdeck.env.dynamics for every state tensor and the step itself). It loops over
entities at spawn, never over environments; finished environments restart in place through a
boolean mask. ``compile=True`` fuses the step with ``torch.compile`` (the first step then takes
tens of seconds to build the kernels; results equal eager ones to float rounding: the
random streams are bit-identical, vectorised sin/cos/sqrt differ in the last bits).
"""

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from swarmdeck.env import rng
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.dynamics import REWARD_TERMS, State, StepKernel, obs_dim
from swarmdeck.env.metrics import ACCUMULATORS, episode_metrics


@dataclass(slots=True)
class StepOutput:
    """What one ``step`` returns. B = n_envs, N = n_uavs, D = obs_dim."""

    obs: Tensor
    """(B, N, D) observation to act on next: already the first of a new episode where done."""
    reward: Tensor
    """(B, N) local terms * local_reward_weight + team mean * global_reward_weight."""
    terminated: Tensor
    """(B,) every target was captured."""
    truncated: Tensor
    """(B,) the step limit was reached with targets remaining."""
    next_obs: Tensor
    """(B, N, D) observation that ends this transition, before any reset: for replay."""
    reward_terms: dict[str, Tensor]
    """Each of REWARD_TERMS, (B, N): the unweighted local terms that make up the reward."""
    episode: dict[str, Tensor] | None
    """Metrics (B,) of episodes that ended this step, valid where ``done``; None if none did."""

    @property
    def done(self) -> Tensor:
        """(B,) the episode ended this step."""
        return self.terminated | self.truncated


class UAVSwarmEnv:
    """``n_envs`` independent battlefields stepped together as batched tensors."""

    def __init__(
        self,
        config: EnvConfig,
        n_envs: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        auto_reset: bool = True,
        compile: bool = False,
    ) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or not 1 <= n_envs <= 65536:
            raise ValueError(f"n_envs: expected integer in [1, 65536], got {n_envs!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: expected an integer or None, got {seed!r}")
        self.config = config
        self.n_envs = n_envs
        self.n_uavs, self.n_targets, self.n_threats = (
            config.n_uavs,
            config.n_targets,
            config.n_threats,
        )
        self.obs_dim = obs_dim(config)
        self.device = torch.device(device)
        self.auto_reset = auto_reset
        self.seed = int(torch.randint(0, 2**31 - 1, ()).item()) if seed is None else seed
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(self.seed)
        #: The share of new episodes that threat_shield acts in: the config's shield_share,
        #: until a training curriculum changes it (set_shield_share).
        self.shield_share = config.shield_share
        self.kernel = StepKernel(config, self.device)
        if compile:
            self.kernel.compile()
        self.state = self._empty_state()
        self._obs = self.reset()

    def _empty_state(self) -> State:
        """Every state tensor, env-minor (see swarmdeck.env.dynamics for the shapes)."""
        B, N, M, K = self.n_envs, self.n_uavs, self.n_targets, self.n_threats
        dev, i64 = self.device, torch.int64
        state = {
            "uav_pos": torch.zeros(2, N, B, device=dev),
            "uav_heading": torch.zeros(N, B, device=dev),
            "uav_speed": torch.zeros(N, B, device=dev),
            "target_pos": torch.zeros(2, M, B, device=dev),
            "target_heading": torch.zeros(M, B, dtype=i64, device=dev),
            "target_alive": torch.ones(M, B, dtype=torch.bool, device=dev),
            "fuzzy_target_pos": torch.zeros(2, M, B, device=dev),
            "threat_pos": torch.zeros(2, K, B, device=dev),
            "assignment": torch.zeros(N, B, dtype=i64, device=dev),
            "t": torch.zeros(B, dtype=i64, device=dev),
            "draws": torch.zeros(B, dtype=i64, device=dev),
            "rng_key": rng.env_keys(self.seed, B, dev),
            "assigned_dist": torch.zeros(N, B, device=dev),
            "in_contact": torch.zeros(N, K + N, B, dtype=torch.bool, device=dev),
            "in_warning": torch.zeros(N, K + N, B, dtype=torch.bool, device=dev),
            "capture_step": torch.full((M, B), -1, dtype=i64, device=dev),
            "expected_time": torch.zeros(N, B, device=dev),
            "initial_target": torch.zeros(N, B, dtype=i64, device=dev),
            "shield_on": torch.ones(B, dtype=torch.bool, device=dev),
        }
        for name in ACCUMULATORS:
            shape = (N, B) if name == "ep_path_length" else (B,)
            state[name] = torch.zeros(shape, device=dev)
        return state

    # ------------------------------------------------------------------ reset and spawning
    def reset(self, mask: Tensor | None = None) -> Tensor:
        """Start new episodes where ``mask`` (B,) is true (everywhere if None); returns obs."""
        if mask is None:
            idx = torch.arange(self.n_envs, device=self.device)
        else:
            idx = mask.nonzero().squeeze(1)
        if idx.numel() > 0:
            self._spawn(idx)
        self._obs = self.kernel.observe(self.state)
        return self._obs

    def set_shield_share(self, share: float) -> None:
        """From now on, threat_shield acts in this share of the new episodes (drawn at each
        one's start; the episodes under way keep their draw). For a training curriculum
        (``shield_fade``); a config's own shield_share is the share from the start."""
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 <= share <= 1:
            raise ValueError(f"shield_share: expected a number in [0, 1], got {share!r}")
        if share < 1.0 and self.config.threat_shield:
            self.kernel.partial_shield = True
        self.shield_share = float(share)

    def _uniform(self, *shape: int) -> Tensor:
        return torch.rand(*shape, generator=self.generator, device=self.device)

    def _place(self, n: int, placed: list[Tensor], clearance: list[float], margin: float) -> Tensor:
        """(2, n) positions in the arena, each at least ``clearance[e]`` from ``placed[e]``."""
        half = self.config.arena_half_size - margin
        pos = (self._uniform(2, n) * 2 - 1) * half
        if not placed:
            return pos
        others = torch.stack(placed, 1)  # (2, E, n)
        need = torch.tensor(clearance, device=self.device)[:, None]
        for _ in range(256):
            bad = ((pos[:, None] - others).norm(dim=0) < need).any(0)
            if not bool(bad.any()):
                return pos
            pos = torch.where(bad, (self._uniform(2, n) * 2 - 1) * half, pos)
        raise ValueError(
            "n_threats: the arena is too crowded to spawn every entity clear of the others; "
            "lower n_uavs, n_targets, n_threats or the radii, or raise arena_half_size"
        )

    def _spawn(self, idx: Tensor) -> None:
        """New random battlefields for environments ``idx``: UAVs apart from each other,
        targets away from the UAVs, threat zones clear of every UAV and target."""
        c, n, s = self.config, idx.numel(), self.state
        uavs: list[Tensor] = []
        for _ in range(self.n_uavs):
            gap = [2 * c.uav_radius + c.warning_margin] * len(uavs)
            uavs.append(self._place(n, uavs, gap, c.uav_radius))
        targets: list[Tensor] = []
        for _ in range(self.n_targets):
            gap = [c.spawn_min_target_distance] * len(uavs)
            targets.append(self._place(n, uavs, gap, c.target_radius))
        clear = [c.threat_radius + c.uav_radius + c.warning_margin] * len(uavs) + [
            c.threat_radius + c.target_radius + c.warning_margin
        ] * len(targets)
        threats = [
            self._place(n, uavs + targets, clear, c.threat_radius) for _ in range(self.n_threats)
        ]
        uav_pos, target_pos = torch.stack(uavs, 1), torch.stack(targets, 1)  # (2, *, n)
        s["uav_pos"][..., idx] = uav_pos
        s["uav_heading"][:, idx] = (self._uniform(self.n_uavs, n) * 2 - 1) * math.pi
        s["uav_speed"][:, idx] = 0.0
        s["target_pos"][..., idx] = target_pos
        s["target_heading"][:, idx] = (self._uniform(self.n_targets, n) * 8).long().clamp_(max=7)
        if threats:
            s["threat_pos"][..., idx] = torch.stack(threats, 1)
        # Drawn only with a share below 1, so that every other config spawns as it did.
        if c.threat_shield and self.shield_share < 1.0:
            s["shield_on"][idx] = self._uniform(n) < self.shield_share
        elif self.kernel.partial_shield:
            s["shield_on"][idx] = True
        self._begin(idx)

    def _begin(self, idx: Tensor) -> None:
        """Start the episodes of environments ``idx`` from their current positions: every
        target alive, the one-to-one assignment, fresh fuzzy positions and zeroed counters."""
        c, s, n = self.config, self.state, idx.numel()
        target_pos = s["target_pos"][..., idx]
        noise = torch.randn(2, self.n_targets, n, generator=self.generator, device=self.device)
        s["fuzzy_target_pos"][..., idx] = target_pos + c.target_position_noise * noise
        s["target_alive"][:, idx] = True
        # One-to-one correspondence (§2.1): UAV i pursues target i (i mod M if fewer targets).
        assignment = self.kernel.rows.remainder(self.n_targets)[:, None].expand(-1, n)
        s["assignment"][:, idx] = assignment
        dist = (s["uav_pos"][..., idx] - target_pos[:, assignment[:, 0]]).norm(dim=0)  # (N, n)
        s["assigned_dist"][:, idx] = dist
        s["expected_time"][:, idx] = (dist - c.capture_radius).clamp(min=0.0) / c.uav_max_speed
        s["initial_target"][:, idx] = assignment
        s["t"][idx] = 0
        s["in_contact"][..., idx] = False
        s["in_warning"][..., idx] = False
        s["capture_step"][:, idx] = -1
        for name in ACCUMULATORS:
            s[name][..., idx] = 0.0

    def place(
        self,
        uav_pos: Tensor | None = None,
        uav_heading: Tensor | None = None,
        target_pos: Tensor | None = None,
        target_heading: Tensor | None = None,
        threat_pos: Tensor | None = None,
    ) -> Tensor:
        """Set the battlefield by hand, as at the start of an episode, in public (B, ...)
        shapes: uav_pos (B, N, 2), uav_heading (B, N), target_pos (B, M, 2), target_heading
        (B, M) indices into the 8 headings, threat_pos (B, K, 2). For scripted scenarios and
        tests; the fuzzy positions are redrawn and the episode counters restart."""
        s = self.state
        for name, value, layout in (
            ("uav_pos", uav_pos, (2, 1, 0)),
            ("uav_heading", uav_heading, (1, 0)),
            ("target_pos", target_pos, (2, 1, 0)),
            ("target_heading", target_heading, (1, 0)),
            ("threat_pos", threat_pos, (2, 1, 0)),
        ):
            if value is None:
                continue
            value = value.to(self.device).permute(*layout)
            if value.shape != s[name].shape:
                raise ValueError(
                    f"{name}: expected shape {tuple(s[name].permute(*layout).shape)}, "
                    f"got {tuple(value.permute(*layout).shape)}"
                )
            s[name] = value.to(s[name].dtype).contiguous()
        self._begin(torch.arange(self.n_envs, device=self.device))
        self._obs = self.kernel.observe(s)
        return self._obs

    # ------------------------------------------------------------------------- the step
    def step(self, actions: Tensor) -> StepOutput:
        """Advance every environment one step. ``actions`` (B, N, 2) in [-1, 1] (clipped):
        [0] speed command (-1 = hover at 0, 1 = max speed), [1] turn-rate command."""
        if actions.shape != (self.n_envs, self.n_uavs, 2):
            raise ValueError(
                f"actions: expected shape {(self.n_envs, self.n_uavs, 2)}, "
                f"got {tuple(actions.shape)}"
            )
        actions = actions.to(self.device, torch.float32)
        self.state, out = self.kernel(self.state, actions)
        terminated, truncated, next_obs = out["terminated"], out["truncated"], out["obs"]
        done = terminated | truncated
        obs, episode = next_obs, None
        if bool(done.any()):
            episode = episode_metrics(self.state, self.config)
            if self.auto_reset:
                obs = self.reset(done)
        self._obs = obs
        terms = {name: out[name] for name in REWARD_TERMS}
        return StepOutput(obs, out["reward"], terminated, truncated, next_obs, terms, episode)

    @property
    def obs(self) -> Tensor:
        """(B, N, D) the current observation."""
        return self._obs

    # Public (B, ...) views of the battlefield, for planners, pictures and streams.
    @property
    def uav_pos(self) -> Tensor:
        """(B, N, 2) UAV positions."""
        return self.state["uav_pos"].permute(2, 1, 0)

    @property
    def uav_heading(self) -> Tensor:
        """(B, N) UAV headings, radians."""
        return self.state["uav_heading"].T

    @property
    def target_pos(self) -> Tensor:
        """(B, M, 2) true target positions (not observed by the UAVs)."""
        return self.state["target_pos"].permute(2, 1, 0)

    @property
    def fuzzy_target_pos(self) -> Tensor:
        """(B, M, 2) the fuzzy target positions the team observes this step."""
        return self.state["fuzzy_target_pos"].permute(2, 1, 0)

    @property
    def target_alive(self) -> Tensor:
        """(B, M) targets not yet captured."""
        return self.state["target_alive"].T

    @property
    def threat_pos(self) -> Tensor:
        """(B, K, 2) threat zone centres (not observed beyond the sensing range)."""
        return self.state["threat_pos"].permute(2, 1, 0)

    @property
    def assignment(self) -> Tensor:
        """(B, N) index of the target each UAV pursues."""
        return self.state["assignment"].T

    @property
    def t(self) -> Tensor:
        """(B,) step of the current episode."""
        return self.state["t"]

    def snapshot(self, env_index: int = 0) -> dict[str, Any]:
        """One environment's battlefield as plain lists: a trajectory frame."""
        i = env_index
        return {
            "t": int(self.t[i]),
            "uav_pos": self.uav_pos[i].tolist(),
            "uav_heading": self.uav_heading[i].tolist(),
            "target_pos": self.target_pos[i].tolist(),
            "fuzzy_target_pos": self.fuzzy_target_pos[i].tolist(),
            "target_alive": self.target_alive[i].tolist(),
            "threat_pos": self.threat_pos[i].tolist(),
            "assignment": self.assignment[i].tolist(),
        }
