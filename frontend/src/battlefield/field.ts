/**
 * The battlefield on a canvas: the arena, threat zones with their early-warning margins, each
 * UAV's sensing range, targets (true and fuzzy positions, captured ones greyed), UAVs with their
 * headings and trails, and each UAV's assignment. World coordinates are [-h, h]^2, y up.
 */

import { FIELD_COLORS, withAlpha } from "../colors.ts";

export type XY = [number, number];

/** One environment snapshot, as the worker records it (env 0, once per step). */
export interface Frame {
  t: number;
  uav_pos: XY[];
  uav_heading: number[];
  target_pos: XY[];
  fuzzy_target_pos?: XY[];
  target_alive?: boolean[];
  threat_pos: XY[];
  assignment?: number[];
}

/** The sizes the picture needs, from the run's resolved_config.env. */
export interface Geometry {
  arena_half_size: number;
  uav_radius: number;
  target_radius: number;
  threat_radius: number;
  warning_margin: number;
  sensing_range: number;
}

export const DEFAULT_GEOMETRY: Geometry = {
  arena_half_size: 1,
  uav_radius: 0.05,
  target_radius: 0.07,
  threat_radius: 0.09,
  warning_margin: 0.05,
  sensing_range: 0.4,
};

export function geometryOf(env: Record<string, unknown> | undefined): Geometry {
  const out = { ...DEFAULT_GEOMETRY };
  for (const key of Object.keys(out) as (keyof Geometry)[]) {
    const v = env?.[key];
    if (typeof v === "number" && Number.isFinite(v)) out[key] = v;
  }
  return out;
}

export function isFrame(x: unknown): x is Frame {
  const f = x as Frame | null;
  return !!f && Array.isArray(f.uav_pos) && Array.isArray(f.target_pos) && Array.isArray(f.threat_pos);
}

export interface Theme {
  background: string;
  grid: string;
  text: string;
}

function circle(ctx: CanvasRenderingContext2D, x: number, y: number, r: number): void {
  ctx.beginPath();
  ctx.arc(x, y, Math.max(r, 0.5), 0, Math.PI * 2);
}

/** Draw ``frames[index]`` (and the trails up to it) filling a square canvas of ``size`` CSS px. */
export function drawField(
  ctx: CanvasRenderingContext2D,
  size: number,
  frames: readonly Frame[],
  index: number,
  geometry: Geometry,
  uavColor: string,
  theme: Theme,
): void {
  const h = geometry.arena_half_size;
  const pad = 8;
  const scale = (size - 2 * pad) / (2 * h);
  const px = (x: number): number => pad + (x + h) * scale;
  const py = (y: number): number => pad + (h - y) * scale;
  const r = (world: number): number => world * scale;

  ctx.save();
  ctx.fillStyle = theme.background;
  ctx.fillRect(0, 0, size, size);
  // arena and a grid every quarter
  ctx.strokeStyle = theme.grid;
  ctx.lineWidth = 1;
  for (let i = 1; i < 8; i++) {
    const v = -h + (2 * h * i) / 8;
    ctx.beginPath();
    ctx.moveTo(px(v), py(-h));
    ctx.lineTo(px(v), py(h));
    ctx.moveTo(px(-h), py(v));
    ctx.lineTo(px(h), py(v));
    ctx.stroke();
  }
  ctx.strokeStyle = theme.text;
  ctx.lineWidth = 1.5;
  ctx.strokeRect(px(-h), py(h), 2 * h * scale, 2 * h * scale);

  const frame = frames[Math.min(Math.max(index, 0), frames.length - 1)];
  if (!frame) {
    ctx.fillStyle = theme.text;
    ctx.font = "14px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.fillText("no stored episode yet", size / 2, size / 2);
    ctx.restore();
    return;
  }

  // everything inside the arena (a sensing range may reach past its edge)
  ctx.save();
  ctx.beginPath();
  ctx.rect(px(-h), py(h), 2 * h * scale, 2 * h * scale);
  ctx.clip();

  // threat zones, with the early-warning margin as a dashed ring
  for (const [x, y] of frame.threat_pos) {
    circle(ctx, px(x), py(y), r(geometry.threat_radius));
    ctx.fillStyle = withAlpha(FIELD_COLORS.threat, 0.45);
    ctx.fill();
    ctx.strokeStyle = FIELD_COLORS.threat;
    ctx.lineWidth = 1.5;
    ctx.stroke();
    circle(ctx, px(x), py(y), r(geometry.threat_radius + geometry.warning_margin));
    ctx.setLineDash([4, 3]);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  // sensing ranges
  ctx.lineWidth = 1;
  for (const [x, y] of frame.uav_pos) {
    circle(ctx, px(x), py(y), r(geometry.sensing_range));
    ctx.fillStyle = withAlpha(uavColor, 0.05);
    ctx.fill();
    ctx.strokeStyle = withAlpha(uavColor, 0.3);
    ctx.stroke();
  }

  // trails
  const upto = Math.min(index, frames.length - 1);
  ctx.lineWidth = 1.5;
  ctx.strokeStyle = withAlpha(uavColor, 0.6);
  for (let u = 0; u < frame.uav_pos.length; u++) {
    ctx.beginPath();
    for (let i = 0; i <= upto; i++) {
      const p = frames[i]?.uav_pos[u];
      if (!p) continue;
      if (i === 0) ctx.moveTo(px(p[0]), py(p[1]));
      else ctx.lineTo(px(p[0]), py(p[1]));
    }
    ctx.stroke();
  }

  // assignments: each UAV to the fuzzy position of its target
  const fuzzy = frame.fuzzy_target_pos ?? frame.target_pos;
  ctx.setLineDash([2, 4]);
  ctx.strokeStyle = withAlpha(theme.text, 0.5);
  frame.assignment?.forEach((target, u) => {
    const from = frame.uav_pos[u];
    const to = fuzzy[target];
    if (!from || !to || frame.target_alive?.[target] === false) return;
    ctx.beginPath();
    ctx.moveTo(px(from[0]), py(from[1]));
    ctx.lineTo(px(to[0]), py(to[1]));
    ctx.stroke();
  });
  ctx.setLineDash([]);

  // targets: true position filled, fuzzy position (what the UAVs see) as a cross
  frame.target_pos.forEach(([x, y], i) => {
    const alive = frame.target_alive?.[i] !== false;
    const color = alive ? FIELD_COLORS.target : FIELD_COLORS.captured;
    circle(ctx, px(x), py(y), r(geometry.target_radius));
    ctx.fillStyle = withAlpha(color, alive ? 0.85 : 0.3);
    ctx.fill();
    ctx.strokeStyle = color;
    ctx.lineWidth = 1;
    ctx.stroke();
    const f = fuzzy[i];
    if (alive && f && frame.fuzzy_target_pos) {
      const c = 4;
      ctx.beginPath();
      ctx.moveTo(px(f[0]) - c, py(f[1]) - c);
      ctx.lineTo(px(f[0]) + c, py(f[1]) + c);
      ctx.moveTo(px(f[0]) - c, py(f[1]) + c);
      ctx.lineTo(px(f[0]) + c, py(f[1]) - c);
      ctx.strokeStyle = FIELD_COLORS.target;
      ctx.lineWidth = 1.5;
      ctx.stroke();
    }
  });

  // UAVs with a heading tick and their index
  ctx.font = "bold 10px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  frame.uav_pos.forEach(([x, y], u) => {
    const heading = frame.uav_heading[u] ?? 0;
    const radius = Math.max(r(geometry.uav_radius), 5);
    circle(ctx, px(x), py(y), radius);
    ctx.fillStyle = uavColor;
    ctx.fill();
    ctx.strokeStyle = theme.background;
    ctx.lineWidth = 1;
    ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(px(x), py(y));
    ctx.lineTo(px(x) + Math.cos(heading) * radius * 2, py(y) - Math.sin(heading) * radius * 2);
    ctx.strokeStyle = uavColor;
    ctx.lineWidth = 2.5;
    ctx.stroke();
    ctx.fillStyle = "#ffffff";
    ctx.fillText(String(u + 1), px(x), py(y));
  });

  ctx.restore();

  ctx.fillStyle = theme.text;
  ctx.font = "12px system-ui, sans-serif";
  ctx.textAlign = "left";
  ctx.textBaseline = "top";
  ctx.fillText(`t = ${frame.t}`, pad + 4, pad + 4);
  ctx.restore();
}
