/**
 * The data transforms behind the charts and the comparison table: smoothing, resampling onto a
 * common x grid, seed bands, grouping by algorithm. Pure functions over plain arrays (no DOM),
 * unit-tested in transforms.test.ts.
 */

export type Value = number | null;

/** An x-axis the charts offer: the episode index, environment steps, or wall-clock seconds. */
export type XAxis = "episode" | "env_steps" | "wall_s";

export const X_AXES: Record<XAxis, string> = {
  episode: "episode",
  env_steps: "environment steps",
  wall_s: "wall time (s)",
};

/** How a group's spread over seeds is drawn. */
export type BandKind = "minmax" | "ci95" | "none";

function finite(v: Value | undefined): v is number {
  return typeof v === "number" && Number.isFinite(v);
}

/**
 * Exponential moving average with TensorBoard's debiasing, aware of gaps in ``steps``.
 *
 * ``weight`` in [0, 1) is the weight of the past per step (0: no smoothing). A point that comes
 * ``d`` steps after the previous one decays the past by ``weight ** d``, so a series the server
 * downsampled smooths like the full series would. Missing values (null, NaN) stay missing and
 * do not reset the average.
 */
export function ema(steps: readonly number[], values: readonly Value[], weight: number): Value[] {
  if (!(weight > 0)) return values.map((v) => (finite(v) ? v : null));
  const w = Math.min(weight, 0.9999);
  const out: Value[] = new Array<Value>(values.length);
  let acc = 0;
  let norm = 0;
  let last: number | undefined;
  for (let i = 0; i < values.length; i++) {
    const v = values[i];
    if (!finite(v)) {
      out[i] = null;
      continue;
    }
    const step = steps[i] ?? i;
    const gap = last === undefined ? 1 : Math.max(step - last, 0);
    const decay = Math.pow(w, gap);
    acc = acc * decay + (1 - decay) * v;
    norm = norm * decay + (1 - decay);
    last = step;
    out[i] = norm > 0 ? acc / norm : v;
  }
  return out;
}

/** Index of the last element of sorted ``xs`` that is <= x (-1 if none). */
export function bisectRight(xs: ArrayLike<number>, x: number): number {
  let lo = 0;
  let hi = xs.length;
  while (lo < hi) {
    const mid = (lo + hi) >>> 1;
    if ((xs[mid] as number) <= x) lo = mid + 1;
    else hi = mid;
  }
  return lo - 1;
}

/**
 * Linear interpolation of (xs, ys) at each of ``at`` (xs sorted ascending). Outside the
 * range of xs the result is null (a run contributes only where it has data); next to a
 * missing y it is null too.
 */
export function interpolate(xs: readonly number[], ys: readonly Value[], at: readonly number[]): Value[] {
  const n = xs.length;
  const first = xs[0];
  const last = xs[n - 1];
  return at.map((x) => {
    if (n === 0 || first === undefined || last === undefined || x < first || x > last) return null;
    const i = bisectRight(xs, x);
    const x0 = xs[i] as number;
    const y0 = ys[i];
    if (x0 === x) return finite(y0) ? y0 : null;
    const x1 = xs[i + 1];
    const y1 = ys[i + 1];
    if (x1 === undefined || !finite(y0) || !finite(y1)) return null;
    return y0 + ((y1 - y0) * (x - x0)) / (x1 - x0);
  });
}

/**
 * The x values of a series' points on the chosen axis. For "episode" they are the steps; for
 * "env_steps" and "wall_s" they are that series (reported every episode, monotone) interpolated
 * at the steps, clamped at its ends. Null when the axis series is missing.
 */
export function xValues(
  steps: readonly number[],
  axis: XAxis,
  axisSeries?: { step: readonly number[]; value: readonly Value[] },
): number[] | null {
  if (axis === "episode") return steps.slice();
  if (!axisSeries || axisSeries.step.length === 0) return null;
  const xs = axisSeries.step;
  const first = xs[0] as number;
  const last = xs[xs.length - 1] as number;
  const clamped = steps.map((s) => Math.min(Math.max(s, first), last));
  const out = interpolate(xs, axisSeries.value, clamped);
  // Monotone by construction; a gap in the axis series falls back to the previous x.
  let previous = 0;
  return out.map((x) => (previous = x ?? previous));
}

/**
 * The x grid the runs of a comparison are resampled onto: the union of their x values when that
 * has at most ``maxPoints`` of them (exact), else ``maxPoints`` evenly spaced points.
 */
export function commonGrid(xsList: readonly (readonly number[])[], maxPoints: number): number[] {
  const seen = new Set<number>();
  let lo = Infinity;
  let hi = -Infinity;
  for (const xs of xsList) {
    for (const x of xs) {
      if (seen.size <= maxPoints) seen.add(x);
      if (x < lo) lo = x;
      if (x > hi) hi = x;
    }
  }
  if (seen.size === 0) return [];
  if (seen.size <= maxPoints) return [...seen].sort((a, b) => a - b);
  const n = Math.max(maxPoints, 2);
  return Array.from({ length: n }, (_, i) => lo + ((hi - lo) * i) / (n - 1));
}

// Two-sided 97.5 % quantiles of Student's t for 1..30 degrees of freedom.
const T975 = [
  12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.16,
  2.145, 2.131, 2.12, 2.11, 2.101, 2.093, 2.086, 2.08, 2.074, 2.069, 2.064, 2.06, 2.056, 2.052,
  2.048, 2.045, 2.042,
];

/** Student's t quantile for a two-sided 95 % interval with ``df`` degrees of freedom. */
export function t975(df: number): number {
  if (df < 1) return NaN;
  return T975[df - 1] ?? 1.96;
}

export interface Band {
  mean: Value[];
  lo: Value[];
  hi: Value[];
  /** How many runs had data at each grid point. */
  n: number[];
}

/**
 * Mean over the runs at each grid point, and the spread drawn around it: the min-max of the
 * runs, or the 95 % confidence interval of the mean (Student's t; a single run has none).
 * Each run is linearly interpolated onto the grid and counts only inside its own x range.
 */
export function seedBand(
  grid: readonly number[],
  runs: readonly { x: readonly number[]; y: readonly Value[] }[],
  kind: BandKind,
): Band {
  const resampled = runs.map((r) => interpolate(r.x, r.y, grid));
  const band: Band = { mean: [], lo: [], hi: [], n: [] };
  for (let g = 0; g < grid.length; g++) {
    let n = 0;
    let sum = 0;
    let sumSq = 0;
    let min = Infinity;
    let max = -Infinity;
    for (const ys of resampled) {
      const v = ys[g];
      if (!finite(v)) continue;
      n++;
      sum += v;
      sumSq += v * v;
      if (v < min) min = v;
      if (v > max) max = v;
    }
    band.n.push(n);
    if (n === 0) {
      band.mean.push(null);
      band.lo.push(null);
      band.hi.push(null);
      continue;
    }
    const mean = sum / n;
    band.mean.push(mean);
    if (kind === "minmax") {
      band.lo.push(min);
      band.hi.push(max);
    } else if (kind === "ci95" && n > 1) {
      const variance = Math.max((sumSq - n * mean * mean) / (n - 1), 0);
      const half = t975(n - 1) * Math.sqrt(variance / n);
      band.lo.push(mean - half);
      band.hi.push(mean + half);
    } else {
      band.lo.push(null);
      band.hi.push(null);
    }
  }
  return band;
}

/** The algorithms in the order every page lists them (others follow, alphabetically). */
export const ALGO_ORDER = ["maddpg", "cmd-maddpg"];

export interface Group<T> {
  algo: string;
  runs: T[];
}

/** Runs grouped by algorithm, groups in ALGO_ORDER, runs by seed then id within a group. */
export function groupByAlgo<T extends { algo: string; seed: number; id: number }>(
  runs: readonly T[],
): Group<T>[] {
  const groups = new Map<string, T[]>();
  for (const run of runs) {
    const list = groups.get(run.algo) ?? [];
    list.push(run);
    groups.set(run.algo, list);
  }
  const rank = (algo: string): number => {
    const i = ALGO_ORDER.indexOf(algo);
    return i < 0 ? ALGO_ORDER.length : i;
  };
  return [...groups.entries()]
    .sort(([a], [b]) => rank(a) - rank(b) || a.localeCompare(b))
    .map(([algo, list]) => ({
      algo,
      runs: list.sort((a, b) => a.seed - b.seed || a.id - b.id),
    }));
}

/**
 * A run's headline value of a series: the mean of its points over the last ``fraction`` of its
 * steps (at least the last point). Null when the series has no finite value there.
 */
export function tailMean(steps: readonly number[], values: readonly Value[], fraction = 0.1): Value {
  const n = steps.length;
  if (n === 0) return null;
  const first = steps[0] as number;
  const last = steps[n - 1] as number;
  const from = last - (last - first) * fraction;
  let sum = 0;
  let count = 0;
  for (let i = n - 1; i >= 0 && (steps[i] as number) >= from; i--) {
    const v = values[i];
    if (finite(v)) {
      sum += v;
      count++;
    }
  }
  return count ? sum / count : null;
}

export interface Stats {
  mean: number;
  sd: number;
  n: number;
}

/** Mean and sample standard deviation of the finite values (null when there are none). */
export function stats(values: readonly Value[]): Stats | null {
  const xs = values.filter(finite);
  const n = xs.length;
  if (!n) return null;
  const mean = xs.reduce((a, b) => a + b, 0) / n;
  const sd = n > 1 ? Math.sqrt(xs.reduce((a, b) => a + (b - mean) ** 2, 0) / (n - 1)) : 0;
  return { mean, sd, n };
}
