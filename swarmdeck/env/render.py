"""Battlefield pictures: record an episode's frames and draw them as one PNG.

    from swarmdeck.env import make
    from swarmdeck.env.render import pursuit_policy, record_episode, render_frames

    env = make("5a5o", n_envs=1, seed=3, auto_reset=False)
    frames = record_episode(env, pursuit_policy)
    render_frames(frames, env.config, "battlefield.png")

A frame is ``UAVSwarmEnv.snapshot``: one environment's battlefield as plain lists. Recording
needs torch only; drawing needs matplotlib (the ``viz`` extra), imported when a picture is
drawn, never at module import. Pictures are drawn on matplotlib's non-interactive Agg canvas
directly, without pyplot, so drawing changes no global backend and opens no window.
"""

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["UAV_COLOURS", "pursuit_policy", "record_episode", "render_frames", "render_png"]

#: A policy for recording: the env in, actions (n_envs, n_uavs, 2) in [-1, 1] out.
Policy = Callable[[UAVSwarmEnv], Tensor]

#: Okabe-Ito colour-blind-safe palette, one colour per UAV path (cycled, dashed on the
#: second pass). Orange is left out: it is the UAVs' own fill colour.
UAV_COLOURS = (
    "#0072B2",  # blue
    "#D55E00",  # vermillion
    "#009E73",  # bluish green
    "#CC79A7",  # reddish purple
    "#56B4E9",  # sky blue
    "#000000",  # black
    "#F0E442",  # yellow
)
UAV_FILL = "#E69F00"  # Okabe-Ito orange
TARGET_FILL = "#00CED1"  # cyan (dark turquoise, readable on white)
TARGET_EDGE = "#007C80"
THREAT_FILL = "#9E9E9E"
THREAT_EDGE = "#555555"

_VIZ_HINT = (
    "swarmdeck.env.render needs matplotlib to draw pictures; install it with "
    "`pip install swarmdeck[viz]`"
)


# ----------------------------------------------------------------------------- recording
def pursuit_policy(env: UAVSwarmEnv) -> Tensor:
    """Scripted pursuit: every UAV flies at full speed and turns toward the fuzzy position of
    its assigned target, as fast as its turn rate allows. Batched; (B, N, 2) in [-1, 1]."""
    fuzzy = env.fuzzy_target_pos  # (B, M, 2)
    index = env.assignment[..., None].expand(-1, -1, 2)  # (B, N, 2)
    goal = fuzzy.gather(1, index)  # (B, N, 2)
    offset = goal - env.uav_pos
    bearing = torch.atan2(offset[..., 1], offset[..., 0])
    error = bearing - env.uav_heading
    error = math.pi - torch.remainder(math.pi - error, 2 * math.pi)  # wrapped to (-pi, pi]
    turn = (error / env.config.uav_max_turn_rate).clamp(-1.0, 1.0)
    return torch.stack((torch.ones_like(turn), turn), dim=-1).to(torch.float32)


def record_episode(
    env: UAVSwarmEnv,
    policy: Policy,
    env_index: int = 0,
    max_frames: int | None = None,
) -> list[dict[str, Any]]:
    """Step ``env`` with ``policy`` until environment ``env_index``'s episode ends, and return
    its snapshots: one before the first step, then one after every step (so a full episode
    of L steps gives L + 1 frames, the last one showing the final battlefield). Stops early
    once ``max_frames`` frames are recorded.

    The env must be built with ``auto_reset=False``: an auto-resetting env would replace the
    final battlefield with the next episode's first one. Every environment of the batch is
    stepped; only ``env_index`` is recorded.
    """
    if env.auto_reset:
        raise ValueError(
            "env: expected an env built with auto_reset=False (an auto-reset env replaces the "
            "episode's final frame with the next episode's first); use make(..., "
            "auto_reset=False)"
        )
    if isinstance(env_index, bool) or not 0 <= env_index < env.n_envs:
        raise ValueError(f"env_index: expected integer in [0, {env.n_envs - 1}], got {env_index!r}")
    if max_frames is not None and (isinstance(max_frames, bool) or max_frames < 1):
        raise ValueError(f"max_frames: expected integer >= 1 or None, got {max_frames!r}")
    t = int(env.t[env_index])
    if t >= env.config.max_steps or not bool(env.target_alive[env_index].any()):
        raise ValueError(
            f"env_index: the episode of environment {env_index} has already ended (step {t}); "
            "call env.reset() first"
        )
    frames = [env.snapshot(env_index)]
    steps = env.config.max_steps - t  # the episode ends by then at the latest
    if max_frames is not None:
        steps = min(steps, max_frames - 1)
    for _ in range(steps):
        out = env.step(policy(env))
        frames.append(env.snapshot(env_index))
        if bool(out.done[env_index]):
            break
    return frames


# ------------------------------------------------------------------------------- drawing
def render_frames(
    frames: Sequence[dict[str, Any]],
    config: EnvConfig,
    path: str | Path,
    title: str | None = None,
) -> Path:
    """Draw the battlefield of the last frame with the trajectories of all frames, and write
    it as a PNG at ``path`` (parent folders are created). Returns the path.

    Shown: the arena's boundary; threat zones (grey discs) with their early-warning ring at
    threat_radius + uav_radius + warning_margin (a UAV centre inside it is in the critical
    margin); each UAV's sensing range at its final position; targets (cyan; captured ones
    hollow with an x) and their fuzzy observed positions (dots); UAVs (orange, numbered, with
    a heading arrow) and their paths, one colour each; the targets' paths, dotted.
    """
    if not frames:
        raise ValueError("frames: expected at least one frame, got none")
    Figure, FigureCanvasAgg = _matplotlib()
    path = Path(path)
    last = frames[-1]
    c = config
    h = c.arena_half_size

    fig = Figure(figsize=(6.0, 6.6), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.1, 0.125, 0.85, 0.805))
    ax.set_xlim(-h, h)
    ax.set_ylim(-h, h)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=8)
    ax.set_facecolor("#FBFBF8")
    ax.grid(True, color="#E6E6E6", linewidth=0.6, zorder=0)
    ax.add_patch(_rect(-h, -h, 2 * h, 2 * h, "#333333"))

    _draw_threats(ax, last, c)
    _draw_targets(ax, frames, c)
    _draw_uavs(ax, frames, c)

    if title is None:
        alive = last["target_alive"]
        title = (
            f"{c.n_uavs} UAVs, {c.n_targets} targets, {c.n_threats} threat zones: step "
            f"{last['t']}, {len(alive) - sum(alive)}/{len(alive)} captured"
        )
    ax.set_title(title, fontsize=10)
    _legend(fig, ax, c)

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=120)
    return path


def render_png(env: UAVSwarmEnv, path: str | Path, env_index: int = 0) -> Path:
    """Draw environment ``env_index``'s current battlefield (one frame, no trajectories)."""
    return render_frames([env.snapshot(env_index)], env.config, path)


# ------------------------------------------------------------------------------ helpers
def _matplotlib() -> tuple[Any, Any]:
    """matplotlib's Figure and Agg canvas classes, or an ImportError naming the extra."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ImportError(_VIZ_HINT) from error
    return Figure, FigureCanvasAgg


def _circle(xy: Sequence[float], radius: float, **style: Any) -> Any:
    from matplotlib.patches import Circle

    return Circle((float(xy[0]), float(xy[1])), radius, **style)


def _rect(x: float, y: float, w: float, h: float, colour: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle(
        (x, y), w, h, fill=False, edgecolor=colour, linewidth=1.6, clip_on=False, zorder=1
    )


def _uav_style(i: int) -> tuple[str, str]:
    """Colour and line style of UAV ``i``'s path: the palette, dashed once it repeats."""
    colour = UAV_COLOURS[i % len(UAV_COLOURS)]
    return colour, "-" if i < len(UAV_COLOURS) else "--"


def _draw_threats(ax: "Axes", frame: dict[str, Any], c: EnvConfig) -> None:
    ring = c.threat_radius + c.uav_radius + c.warning_margin
    for xy in frame["threat_pos"]:
        ax.add_patch(
            _circle(
                xy,
                ring,
                fill=False,
                edgecolor=THREAT_EDGE,
                linestyle=(0, (4, 3)),
                linewidth=0.9,
                zorder=2,
            )
        )
        ax.add_patch(
            _circle(
                xy,
                c.threat_radius,
                facecolor=THREAT_FILL,
                edgecolor=THREAT_EDGE,
                linewidth=1.0,
                alpha=0.85,
                zorder=2,
            )
        )


def _draw_targets(ax: "Axes", frames: Sequence[dict[str, Any]], c: EnvConfig) -> None:
    last = frames[-1]
    n = len(last["target_pos"])
    for j in range(n):
        if len(frames) > 1:
            xs = [f["target_pos"][j][0] for f in frames]
            ys = [f["target_pos"][j][1] for f in frames]
            ax.plot(xs, ys, linestyle=":", linewidth=1.1, color=TARGET_EDGE, zorder=3)
        x, y = last["target_pos"][j]
        if last["target_alive"][j]:
            ax.add_patch(
                _circle(
                    (x, y),
                    c.target_radius,
                    facecolor=TARGET_FILL,
                    edgecolor=TARGET_EDGE,
                    linewidth=1.0,
                    zorder=4,
                )
            )
            fx, fy = last["fuzzy_target_pos"][j]
            ax.plot([x, fx], [y, fy], color=TARGET_EDGE, linewidth=0.6, alpha=0.6, zorder=4)
            ax.plot(fx, fy, marker="o", markersize=3.2, color=TARGET_EDGE, zorder=5)
        else:
            ax.add_patch(
                _circle(
                    (x, y),
                    c.target_radius,
                    facecolor="none",
                    edgecolor=TARGET_EDGE,
                    linewidth=1.0,
                    alpha=0.55,
                    zorder=4,
                )
            )
            ax.plot(
                x,
                y,
                marker="x",
                markersize=6,
                markeredgewidth=1.4,
                color=TARGET_EDGE,
                alpha=0.7,
                zorder=4,
            )


def _draw_uavs(ax: "Axes", frames: Sequence[dict[str, Any]], c: EnvConfig) -> None:
    last = frames[-1]
    arrow = max(1.8 * c.uav_radius, 0.05 * c.arena_half_size)  # beyond the disc's edge
    for i, ((x, y), heading) in enumerate(zip(last["uav_pos"], last["uav_heading"], strict=True)):
        colour, style = _uav_style(i)
        ax.add_patch(
            _circle(
                (x, y), c.sensing_range, facecolor=colour, edgecolor="none", alpha=0.035, zorder=1
            )
        )
        ax.add_patch(
            _circle(
                (x, y),
                c.sensing_range,
                fill=False,
                edgecolor=colour,
                alpha=0.3,
                linewidth=0.7,
                linestyle=(0, (1, 2)),
                zorder=1,
            )
        )
        if len(frames) > 1:
            xs = [f["uav_pos"][i][0] for f in frames]
            ys = [f["uav_pos"][i][1] for f in frames]
            ax.plot(xs, ys, color=colour, linestyle=style, linewidth=1.8, alpha=0.9, zorder=6)
            ax.plot(
                xs[0],
                ys[0],
                marker="o",
                markersize=4.5,
                markerfacecolor="white",
                markeredgecolor=colour,
                markeredgewidth=1.3,
                zorder=6,
            )
        ux, uy = math.cos(heading), math.sin(heading)
        start = (x + c.uav_radius * ux, y + c.uav_radius * uy)
        tip = (start[0] + arrow * ux, start[1] + arrow * uy)
        ax.annotate(
            "",
            xy=tip,
            xytext=start,
            zorder=8,
            arrowprops={
                "arrowstyle": "-|>",
                "color": "#222222",
                "linewidth": 1.2,
                "shrinkA": 0,
                "shrinkB": 0,
                "mutation_scale": 9,
            },
        )
        ax.add_patch(
            _circle(
                (x, y), c.uav_radius, facecolor=UAV_FILL, edgecolor=colour, linewidth=1.6, zorder=7
            )
        )
        ax.text(
            x,
            y,
            str(i),
            ha="center",
            va="center",
            fontsize=7,
            fontweight="bold",
            color="#111111",
            zorder=9,
        )


def _legend(fig: Any, ax: "Axes", c: EnvConfig) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Line2D(
            [],
            [],
            marker="o",
            linestyle="none",
            markersize=10,
            markerfacecolor=UAV_FILL,
            markeredgecolor=UAV_COLOURS[0],
            label="UAV (heading arrow)",
        ),
        Line2D(
            [],
            [],
            color=UAV_COLOURS[0],
            linewidth=1.8,
            marker="o",
            markersize=4,
            markerfacecolor="white",
            label="UAV path (from o), one colour each",
        ),
        Line2D(
            [],
            [],
            linestyle=(0, (1, 2)),
            linewidth=0.9,
            color=UAV_COLOURS[0],
            alpha=0.6,
            label=f"sensing range ({c.sensing_range:g})",
        ),
        Line2D(
            [],
            [],
            marker="o",
            linestyle="none",
            markersize=10,
            markerfacecolor=TARGET_FILL,
            markeredgecolor=TARGET_EDGE,
            label="target",
        ),
        Line2D(
            [],
            [],
            marker="x",
            linestyle="none",
            markersize=7,
            markeredgewidth=1.4,
            color=TARGET_EDGE,
            label="captured target",
        ),
        Line2D(
            [],
            [],
            marker="o",
            linestyle="none",
            markersize=3.5,
            color=TARGET_EDGE,
            label="fuzzy (observed) target",
        ),
        Line2D([], [], linestyle=":", linewidth=1.1, color=TARGET_EDGE, label="target path"),
        Patch(facecolor=THREAT_FILL, edgecolor=THREAT_EDGE, label="threat zone"),
        Line2D(
            [],
            [],
            linestyle=(0, (4, 3)),
            linewidth=0.9,
            color=THREAT_EDGE,
            label=f"early-warning ring (\u03c3 = {c.warning_margin:g})",
        ),
    ]
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=3,
        fontsize=7,
        frameon=False,
        bbox_to_anchor=(0.5, 0.005),
        handlelength=2.2,
        columnspacing=1.2,
    )
