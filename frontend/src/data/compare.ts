/**
 * The comparison of runs grouped by algorithm: each run smoothed (EMA, in its own episode
 * steps), placed on the chosen x axis, resampled onto one common grid, then each group's mean
 * and seed band. Pure; the compare page charts and exports what this returns.
 */

import {
  type BandKind,
  type Value,
  type XAxis,
  commonGrid,
  ema,
  groupByAlgo,
  interpolate,
  seedBand,
  stats,
  type Stats,
  tailMean,
  xValues,
} from "./transforms.ts";

export interface RunRef {
  id: number;
  algo: string;
  seed: number;
}

export interface RunSeries {
  run: RunRef;
  step: readonly number[];
  value: readonly Value[];
  /** The x-axis series (env_steps or wall_s) when the axis is not the episode. */
  axis?: { step: readonly number[]; value: readonly Value[] };
}

export interface CompareOptions {
  axis: XAxis;
  smoothing: number;
  band: BandKind;
  maxPoints: number;
}

export interface GroupCurve {
  algo: string;
  mean: Value[];
  lo: Value[];
  hi: Value[];
  n: number[];
  runs: { run: RunRef; y: Value[] }[];
}

export interface Comparison {
  x: number[];
  groups: GroupCurve[];
}

export function compareRuns(series: readonly RunSeries[], options: CompareOptions): Comparison {
  const placed = series
    .map((s) => {
      const x = xValues(s.step, options.axis, s.axis);
      return x ? { run: s.run, x, y: ema(s.step, s.value, options.smoothing) } : null;
    })
    .filter((s): s is { run: RunRef; x: number[]; y: Value[] } => s !== null && s.x.length > 0);
  const x = commonGrid(
    placed.map((p) => p.x),
    options.maxPoints,
  );
  const groups = groupByAlgo(placed.map((p) => ({ ...p, id: p.run.id, algo: p.run.algo, seed: p.run.seed }))).map(
    (group): GroupCurve => {
      const band = seedBand(x, group.runs, options.band);
      return {
        algo: group.algo,
        ...band,
        runs: group.runs.map((r) => ({ run: r.run, y: interpolate(r.x, r.y, x) })),
      };
    },
  );
  return { x, groups };
}

export interface TableCell {
  algo: string;
  stats: Stats | null;
  best: boolean;
}

/**
 * The comparison table: for each metric and group, the mean and sd over the group's runs of each
 * run's tail mean (its last 10 % of episodes); ``best`` marks the better group by the metric's
 * direction when the groups' values differ.
 */
export function compareTable(
  metrics: readonly { name: string; better: "high" | "low" }[],
  runs: readonly { run: RunRef; series: Record<string, { step: readonly number[]; value: readonly Value[] } | undefined> }[],
): { metric: string; cells: TableCell[] }[] {
  const groups = groupByAlgo(runs.map((r) => ({ ...r, id: r.run.id, algo: r.run.algo, seed: r.run.seed })));
  return metrics.map(({ name, better }) => {
    const cells = groups.map((g): TableCell => {
      const tails = g.runs.map((r) => {
        const s = r.series[name];
        return s ? tailMean(s.step, s.value) : null;
      });
      return { algo: g.algo, stats: stats(tails), best: false };
    });
    const means = cells.map((c) => c.stats?.mean).filter((m): m is number => m !== undefined);
    if (means.length > 1 && new Set(means).size > 1) {
      const target = better === "high" ? Math.max(...means) : Math.min(...means);
      for (const c of cells) c.best = c.stats?.mean === target;
    }
    return { metric: name, cells };
  });
}
