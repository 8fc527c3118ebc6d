"""Per-episode metrics, each defined once here and in the same words in docs/metrics.md.

The tracker accumulates, for every environment, the counts that the definitions need, and
`finish` turns them into one value per environment when an episode ends.
"""

import torch
from torch import Tensor

from swarmdeck.env.config import EnvConfig

#: The metric of every finished episode, with its one definition (docs/metrics.md repeats it).
METRICS: dict[str, str] = {
    "reward": "Global reward: the sum over steps and UAVs of every UAV's unweighted local "
    "reward terms (progress, capture, threat collision, early warning, UAV-UAV conflict, "
    "boundary, time).",
    "tec": "TEC, total threat-zone collisions: the number of times a UAV entered a threat zone "
    "(centre distance < UAV radius + threat radius), counted once per entry per (UAV, zone).",
    "zone_steps": "Threat-zone steps: the UAV-steps spent inside a threat zone (inside at least "
    "one), summed over the UAVs; beside tec it tells a graze (a step or two per entry) from "
    "a flight through a zone.",
    "shield_steps": "Shield interventions: the UAV-steps at which threat_shield cut a UAV's "
    "move short to keep it out of a threat zone; 0 without the shield.",
    "shielded": "1 if threat_shield acted in the episode, else 0: each episode draws it with "
    "probability shield_share (or the share a training curriculum, shield_fade, has lowered "
    "it to); 0 without the shield.",
    "separation_steps": "Separation interventions: the UAV-steps at which uav_separation cut "
    "a UAV's move short to keep it out of contact with a teammate; 0 without it.",
    "uav_conflicts": "UAV-UAV conflicts: the number of times two UAVs came into contact "
    "(centre distance < twice the UAV radius), counted once per entry per pair.",
    "early_warnings": "Early-warning intrusions: the number of times a UAV entered the critical "
    "margin sigma around a threat zone or a teammate, once per entry per (UAV, zone) and per "
    "pair; an actual collision is always also an intrusion.",
    "boundary_hits": "UAV-steps spent held at the arena's boundary.",
    "captures": "Targets captured (touched by any UAV) in the episode.",
    "capture_rate": "captures / n_targets.",
    "missed_by_zone": "Targets left uncaptured at the episode's end whose centre lies nearer a "
    "threat zone's centre than threat radius + target radius + UAV radius, so that a UAV "
    "touching one from the zone's side would be inside the zone. Beside capture_rate it "
    "tells a miss next to a zone, which an avoiding UAV may have to make, from one in the "
    "open.",
    "capture_time": "Mean step at which the targets were captured; a target never captured "
    "counts as max_steps (censored).",
    "path_length": "Mean over UAVs of the distance each flew in the episode.",
    "efficiency": "Eq. (7): mean over UAVs of t_e / t_r, capped at 1, where t_e is the "
    "straight-line flight time at full speed from the UAV's start to the contact distance of "
    "its initially assigned target's start, and t_r is the step at which that target was "
    "captured (by any UAV); 0 for a target never captured.",
    "episode_length": "Steps the episode lasted.",
}


#: Accumulators of the state that the metrics read; zeroed when an episode starts.
ACCUMULATORS = (
    "ep_reward",
    "ep_tec",
    "ep_zone_steps",
    "ep_shield_steps",
    "ep_separation_steps",
    "ep_uav_conflicts",
    "ep_early_warnings",
    "ep_boundary_hits",
    "ep_path_length",
)


def episode_metrics(state: dict[str, Tensor], config: EnvConfig) -> dict[str, Tensor]:
    """Every metric of METRICS, (B,), from the (env-minor) state at the end of the episodes."""
    c = config
    capture_step = state["capture_step"]  # (M, B)
    captured = capture_step >= 0
    captures = captured.sum(0).to(torch.float32)
    censored = torch.where(captured, capture_step, torch.full_like(capture_step, c.max_steps))
    missed_by_zone = (~captured & beside_a_zone(state, c)).sum(0).to(torch.float32)
    own_capture = capture_step.gather(0, state["initial_target"]).to(torch.float32)
    ratio = torch.where(
        own_capture > 0, state["expected_time"] / own_capture.clamp(min=1.0), 0.0
    ).clamp(max=1.0)
    return {
        "reward": state["ep_reward"].clone(),
        "tec": state["ep_tec"].clone(),
        "zone_steps": state["ep_zone_steps"].clone(),
        "shield_steps": state["ep_shield_steps"].clone(),
        "shielded": (state["shield_on"] & c.threat_shield).to(torch.float32),
        "separation_steps": state["ep_separation_steps"].clone(),
        "uav_conflicts": state["ep_uav_conflicts"].clone(),
        "early_warnings": state["ep_early_warnings"].clone(),
        "boundary_hits": state["ep_boundary_hits"].clone(),
        "captures": captures,
        "capture_rate": captures / c.n_targets,
        "missed_by_zone": missed_by_zone,
        "capture_time": censored.to(torch.float32).mean(0),
        "path_length": state["ep_path_length"].mean(0),
        "efficiency": ratio.mean(0),
        "episode_length": state["t"].to(torch.float32),  # int -> float: a copy
    }


def beside_a_zone(state: dict[str, Tensor], config: EnvConfig) -> Tensor:
    """(M, B) whether each target's centre lies nearer a zone's centre than threat radius +
    target radius + UAV radius (``missed_by_zone``); all False without zones."""
    targets, zones = state["target_pos"], state["threat_pos"]  # (2, M, B), (2, K, B)
    if zones.shape[1] == 0:
        return torch.zeros(targets.shape[1:], dtype=torch.bool, device=targets.device)
    nearest = (targets[:, :, None] - zones[:, None]).square().sum(0).amin(1)  # (M, B) squared
    reach = config.threat_radius + config.target_radius + config.uav_radius
    return nearest < reach**2
