/**
 * Colours, from Okabe & Ito's palette (readable with every common colour-vision deficiency).
 * Each algorithm keeps its colour on every page, chart and picture, the reports' included.
 */

export const ALGO_COLORS: Record<string, string> = {
  maddpg: "#0072B2", // blue
  "cmd-maddpg": "#D55E00", // vermillion
};

/** For algorithms beyond the two (and anything else that needs a distinct colour). */
export const EXTRA_COLORS = ["#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"];

export function algoColor(algo: string): string {
  const known = ALGO_COLORS[algo];
  if (known) return known;
  let hash = 0;
  for (const ch of algo) hash = (hash * 31 + ch.charCodeAt(0)) >>> 0;
  return EXTRA_COLORS[hash % (EXTRA_COLORS.length - 1)] as string;
}

/** The battlefield's glyphs (the UAVs take their algorithm's colour). */
export const FIELD_COLORS = {
  target: "#009E73", // bluish green
  threat: "#CC79A7", // reddish purple
  captured: "#999999",
};

/** ``#rrggbb`` with an alpha in [0, 1], as ``rgba()``. */
export function withAlpha(hex: string, alpha: number): string {
  const n = Number.parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}
