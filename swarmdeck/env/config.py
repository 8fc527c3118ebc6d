"""The environment's configuration and the registry of named scenarios.

Every constant of the battlefield is a field here, with its bounds and a description; the docs
page `docs/config.md` is generated from these declarations. The defaults are the paper's
(section 4: UAV 0.05, target 0.07, threat zone 0.09, UAV speed 0.02 per step) where it gives
them, and our documented choice (shared/design.md §2) where it does not. Torch-free.
"""

import math
from dataclasses import dataclass
from typing import Any

from swarmdeck.config import spec, validate_fields, with_overrides


@dataclass(frozen=True)
class EnvConfig:
    """One battlefield: its size, its entities, their motion, what UAVs sense, how they are paid."""

    # --- entities -------------------------------------------------------------------------
    n_uavs: int = spec(3, "Number of our UAVs (the learning agents).", lo=1, hi=64)
    n_targets: int = spec(3, "Number of dynamic enemy targets.", lo=1, hi=64)
    n_threats: int = spec(2, "Number of fixed threat zones (random each episode).", lo=0, hi=64)
    max_steps: int = spec(100, "Step limit of an episode (truncation).", lo=1, hi=100_000)
    # --- geometry (paper §4) --------------------------------------------------------------
    arena_half_size: float = spec(
        1.0, "Half the side of the square arena [-h, h]^2, origin at its centre.", lo=0.1, hi=100.0
    )
    uav_radius: float = spec(0.05, "UAV radius (paper: agent size 0.05).", lo=0.001, hi=1.0)
    target_radius: float = spec(0.07, "Target radius (paper: target size 0.07).", lo=0.001, hi=1.0)
    threat_radius: float = spec(
        0.09, "Threat zone radius (paper: threat area size 0.09).", lo=0.001, hi=1.0
    )
    warning_margin: float = spec(
        0.05,
        "Critical (early-warning) margin sigma added around threat zones and UAVs (§2.2, §3.4): "
        "inside it a UAV is paid the pseudo-collision penalty before any actual collision.",
        lo=0.0,
        hi=1.0,
    )
    # --- UAV kinematics, eqs. (1)-(4) -----------------------------------------------------
    uav_max_speed: float = spec(
        0.02,
        "UAV maximum speed per step (paper: 0.02); action[0] maps [-1, 1] to [0, max].",
        lo=1e-4,
        hi=1.0,
    )
    uav_max_turn_rate: float = spec(
        math.pi / 4,
        "UAV maximum heading change per step, radians; action[1] scales it.",
        lo=1e-3,
        hi=math.pi,
    )
    # --- targets (eq. 5 and §4) -----------------------------------------------------------
    target_max_speed: float = spec(
        0.01,
        "Target maximum speed per step; must stay below uav_max_speed (eq. 5).",
        lo=0.0,
        hi=1.0,
    )
    target_min_speed: float = spec(
        0.004,
        "Target minimum speed per step; each step's speed is drawn in [min, max].",
        lo=0.0,
        hi=1.0,
    )
    target_turn_prob: float = spec(
        0.2,
        "Per-step probability (Bernoulli switch) that a target redraws its heading among "
        "the 8 directions (every 45 degrees).",
        lo=0.0,
        hi=1.0,
    )
    target_evasive: bool = spec(
        False,
        "Targets flee, at top speed along the nearest of the 8 headings, from a UAV "
        "inside their detection radius.",
    )
    target_detection_radius: float = spec(
        0.3, "Distance at which an evasive target notices a UAV.", lo=0.0, hi=10.0
    )
    # --- incomplete information -----------------------------------------------------------
    sensing_range: float = spec(
        0.4,
        "Sensing range SR: a threat zone is observed only when its edge is within SR of "
        "the UAV's centre.",
        lo=0.0,
        hi=10.0,
    )
    threat_ego_features: bool = spec(
        False,
        "Add to each UAV's observation, per threat zone, its offset in the UAV's own heading "
        "frame (ahead, left) and the distance from the UAV to the zone's contact edge, zeros "
        "outside the sensing range. The same information as threat_offsets, in the frame a "
        "steering decision needs (docs/experiments.md); appended after the other parts.",
    )
    threat_contact_features: bool = spec(
        False,
        "Add to each UAV's observation, per threat zone, whether the UAV is inside it (in "
        "contact) and how soon its current heading runs into it: 1 - d / sensing_range, with "
        "d the distance along the heading to the zone's contact edge, 0 when the heading "
        "misses the zone or d is beyond the sensing range; zeros outside the sensing range. "
        "A function of threat_offsets and the heading that a small network finds hard to "
        "compute (docs/experiments.md); appended after the other parts.",
    )
    threat_shield: bool = spec(
        False,
        "A safety layer between the policy and the dynamics, not part of the paper's method: "
        "when a UAV's move (the segment to where the arena's wall leaves it) would cross the "
        "contact edge of a threat zone it can sense, the move stops just short of the edge "
        "(the heading change stands); a UAV already inside is left free to fly out. A "
        "deterministic function of the state and the action, so to a learner it is part of "
        "the dynamics; shield_steps counts its interventions.",
    )
    shield_margin: float = spec(
        1e-4,
        "How far short of a zone's contact edge threat_shield stops a move: a UAV never comes "
        "closer to a zone's centre than uav_radius + threat_radius + shield_margin by its own "
        "move (one already that close may still turn and leave). uav_separation keeps the "
        "same margin outside a teammate's contact distance.",
        lo=1e-6,
        hi=1.0,
    )
    shield_slide: bool = spec(
        False,
        "Where threat_shield cuts a move, the rest of it goes on along the zone's margin "
        "circle (its part towards the zone's centre dropped) instead of stopping, if that "
        "keeps the UAV out of every zone's margin and inside the wall; the heading stands "
        "as commanded. Flies round a zone as a reactive planner would, not through it.",
    )
    shield_share: float = spec(
        1.0,
        "Share of the episodes in which threat_shield acts, drawn at each episode's start; "
        "in the others the UAVs fly unshielded and meet the zones' real cost. For training "
        "a policy that must later fly without the shield (shield_imitation). 1: every "
        "episode.",
        lo=0.0,
        hi=1.0,
    )
    uav_separation: bool = spec(
        False,
        "A safety layer for the UAV-UAV conflicts, like threat_shield and not part of the "
        "paper's method: the UAVs move one after another in index order, and a move that "
        "would bring a UAV within 2 uav_radius + shield_margin of a teammate (where the "
        "teammate stands after its own move this step, or before it if it moves later) stops "
        "at the first such point; a UAV already that close may only move away, and one "
        "already in contact is left free. The heading change stands. No two UAVs apart come "
        "into contact; separation_steps counts its interventions. After threat_shield, and "
        "never into a zone the shield keeps the UAV out of.",
    )
    target_position_noise: float = spec(
        0.05,
        "Standard deviation of the Gaussian noise on the fuzzy target positions that the "
        "UAVs observe (a new draw every step, shared by the team).",
        lo=0.0,
        hi=10.0,
    )
    # --- reward: partial local terms and the global term (§3.4) ---------------------------
    progress_weight: float = spec(
        10.0,
        "Reward per unit of distance closed toward the assigned target (eqs. 14-15).",
        lo=0.0,
        hi=1e4,
    )
    progress_potential: bool = spec(
        False,
        "Pay the progress term as a potential difference (potential-based shaping, Ng et al. "
        "1999): a re-assignment after a capture costs the distance it adds, and the episode's "
        "end pays each UAV the distance it had left, so a finished episode's progress is the "
        "UAVs' first distances, however they flew. False: a re-assigned UAV closes its new "
        "distance afresh and is paid for it again (docs/experiments.md: the learners earn "
        "two thirds more progress than the classical planner on 3a2o that way).",
    )
    capture_bonus: float = spec(10.0, "Reward to a UAV that captures a target.", lo=0.0, hi=1e4)
    threat_penalty: float = spec(
        1.0,
        "Penalty per step per threat zone a UAV is inside (an actual collision). The paper "
        "gives no value; 1.0 keeps the penalties on the scale of the progress reward, which "
        "the learners need (docs/experiments.md: at 10.0 they learn to hover).",
        lo=0.0,
        hi=1e4,
    )
    threat_entry_penalty: float = spec(
        0.0,
        "Penalty a UAV pays once each time it enters a threat zone (what tec counts), on top "
        "of threat_penalty for every step inside; part of the threat_collision term. 0: "
        "none, the paper's per-step penalty alone.",
        lo=0.0,
        hi=1e4,
    )
    shield_penalty: float = spec(
        0.0,
        "Penalty a UAV pays each step threat_shield cuts its move (what shield_steps counts); "
        "part of the threat_collision term, so zone_penalty_ramp ramps it too. 0: none.",
        lo=0.0,
        hi=1e4,
    )
    warning_penalty: float = spec(
        0.1,
        "Penalty per step per threat zone or teammate whose early-warning margin a UAV is "
        "inside (the pseudo-collision).",
        lo=0.0,
        hi=1e4,
    )
    conflict_penalty: float = spec(
        0.5,
        "Penalty per step per teammate a UAV is in contact with (UAV-UAV conflict).",
        lo=0.0,
        hi=1e4,
    )
    boundary_penalty: float = spec(
        1.0, "Penalty per step a UAV is held at the arena's boundary.", lo=0.0, hi=1e4
    )
    time_penalty: float = spec(
        0.05, "Penalty per step per UAV while targets remain.", lo=0.0, hi=1e4
    )
    local_reward_weight: float = spec(
        1.0, "Weight of a UAV's own (partial local) reward terms in its reward.", lo=0.0, hi=1e3
    )
    global_reward_weight: float = spec(
        1.0,
        "Weight of the global term (the team's mean of the local terms) in every UAV's reward.",
        lo=0.0,
        hi=1e3,
    )
    # --- spawning -------------------------------------------------------------------------
    spawn_min_target_distance: float = spec(
        0.3, "A target spawns at least this far from every UAV.", lo=0.0, hi=10.0
    )

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.target_max_speed >= self.uav_max_speed:
            raise ValueError(
                f"EnvConfig.target_max_speed: expected < uav_max_speed ({self.uav_max_speed}) "
                f"by eq. (5), got {self.target_max_speed}"
            )
        if self.target_min_speed > self.target_max_speed:
            raise ValueError(
                f"EnvConfig.target_min_speed: expected <= target_max_speed "
                f"({self.target_max_speed}), got {self.target_min_speed}"
            )
        reach = self.uav_radius + self.uav_max_speed + self.shield_margin
        if self.threat_shield and self.sensing_range < reach:
            raise ValueError(
                f"EnvConfig.sensing_range: threat_shield needs it >= uav_radius + uav_max_speed "
                f"+ shield_margin ({reach}) so that every zone whose margin a UAV can enter in "
                f"one step is sensed, got {self.sensing_range}"
            )
        if self.shield_penalty > 0 and not self.threat_shield:
            raise ValueError(
                f"EnvConfig.shield_penalty: only paid with threat_shield=true, got "
                f"{self.shield_penalty} without it"
            )
        if self.shield_slide and not self.threat_shield:
            raise ValueError(
                "EnvConfig.shield_slide: slides the moves threat_shield cuts, so needs "
                "threat_shield=true, got true without it"
            )
        if self.shield_share < 1.0 and not self.threat_shield:
            raise ValueError(
                f"EnvConfig.shield_share: the share of shielded episodes needs "
                f"threat_shield=true, got {self.shield_share} without it"
            )
        largest = 2 * max(self.uav_radius, self.target_radius, self.threat_radius)
        if largest >= 2 * self.arena_half_size:
            raise ValueError(
                f"EnvConfig.arena_half_size: expected room for the entities (> {largest / 2}), "
                f"got {self.arena_half_size}"
            )

    @property
    def capture_radius(self) -> float:
        """Centre distance at which a UAV touches a target, and captures it."""
        return self.uav_radius + self.target_radius


#: The fields that act only with ``threat_shield`` (and are refused without it): a checkpoint
#: trained with the shield and evaluated without it leaves them at their defaults.
SHIELD_ONLY_FIELDS = ("shield_penalty", "shield_share", "shield_slide")


def evaluation_fields(trained: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """The environment fields to evaluate a run trained with ``trained`` under
    ``overrides``: the overrides win, and turning the shield off takes its own fields
    (SHIELD_ONLY_FIELDS) with it."""
    if overrides.get("threat_shield") is False:
        trained = {k: v for k, v in trained.items() if k not in SHIELD_ONLY_FIELDS}
    return {**trained, **overrides}


#: Named scenarios "xayo": x targets (one UAV each) and y threat zones, as in the paper's figures.
SCENARIOS: dict[str, dict[str, Any]] = {
    "3a2o": {"n_uavs": 3, "n_targets": 3, "n_threats": 2},
    "5a5o": {"n_uavs": 5, "n_targets": 5, "n_threats": 5},
    "7a5o": {"n_uavs": 7, "n_targets": 7, "n_threats": 5},
    "10a5o": {"n_uavs": 10, "n_targets": 10, "n_threats": 5},
}


def scenario_config(scenario: str = "3a2o", **overrides: Any) -> EnvConfig:
    """The named scenario's config with ``overrides`` applied (any EnvConfig field)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario: unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
    return with_overrides(EnvConfig(), {**SCENARIOS[scenario], **overrides})
