"""``shield_imitation``: an actor loss that teaches the actors the threat shield's cuts (shield
distillation; not the paper's method).

Where the environment's threat shield cut or redirected a stored move, the move actually flown
is read back from the transition's observations: the speed from the next observation's own
speed, the turn from the own position at t and t+1. The loss pulls the actors' fresh commands
towards what was flown, so that the policy proposes only the moves the shield lets through
and may later fly without it. Shapes: N UAVs, b batch.
"""

import torch
from torch import Tensor

from swarmdeck.env.config import EnvConfig
from swarmdeck.env.dynamics import obs_layout


def shield_excess(
    env_config: EnvConfig, teach: str, fresh: Tensor, batch: dict[str, Tensor]
) -> Tensor:
    """(N,) the loss per agent, over the batch, on the transitions whose stored move the
    threat shield cut (zero on the others): as ``teach`` (``shield_imitation_of``) says, the
    squared excess of each fresh speed command (``fresh`` (N, b, 2)) over the command of the
    speed flown, and/or the squared gap of the fresh turn command to the turn of the move
    flown, on those cut moves whose UAV moved.

    The environment flies speed (command + 1) / 2 * max and observes the speed it flew, so a
    cut shows as a flown command below the stored one; uncut moves agree to float rounding."""
    flown, cut = shield_cut(env_config, batch)
    terms = []  # (N, b) each
    if "speed" in teach:
        terms.append(torch.relu(fresh[..., 0] - flown.T) * cut.T.to(fresh.dtype))
    if "turn" in teach:
        turn, moved = flown_turn(env_config, batch)
        terms.append((fresh[..., 1] - turn.T) * (cut & moved).T.to(fresh.dtype))
    return torch.stack(terms).square().sum(0).mean(1)


def shield_cut(env_config: EnvConfig, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """(b, N) the speed command of the speed each UAV flew (from the next observation's own
    speed), and (b, N) where it is below the stored command: where the shield cut the move."""
    column = obs_layout(env_config)["own_speed"].start
    flown = 2.0 * batch["next_obs"][..., column] - 1.0
    return flown, flown < batch["action"][..., 0] - 1e-4


def flown_turn(env_config: EnvConfig, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """(b, N) the turn command that would have pointed each UAV's heading along the move it
    flew (from its own position and heading at t to its position at t+1, as observed; the
    turn rate bounds it to [-1, 1]), and (b, N) where it moved at all (a stopped move has no
    direction). On a move nothing redirected it is the stored turn command: the environment
    turns first and then flies along the new heading."""
    layout = obs_layout(env_config)
    pos, heading = layout["own_pos"], layout["own_heading"]
    step = batch["next_obs"][..., pos] - batch["obs"][..., pos]  # (b, N, 2), scaled
    cos, sin = batch["obs"][..., heading].unbind(-1)
    # The move's angle in the UAV's heading frame at t: atan2(cross, dot).
    ahead = step[..., 0] * cos + step[..., 1] * sin
    left = step[..., 1] * cos - step[..., 0] * sin
    turn = torch.atan2(left, ahead) / env_config.uav_max_turn_rate
    moved = step.square().sum(-1) > 1e-10
    return turn.clamp(-1.0, 1.0), moved
