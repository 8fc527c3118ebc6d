import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { SeriesStore } from "./series.ts";
import {
  commonGrid,
  ema,
  groupByAlgo,
  interpolate,
  seedBand,
  stats,
  t975,
  tailMean,
  xValues,
} from "./transforms.ts";

function close(actual: (number | null)[], expected: (number | null)[], tol = 1e-9): void {
  assert.equal(actual.length, expected.length);
  actual.forEach((a, i) => {
    const e = expected[i];
    if (e === null || e === undefined) assert.equal(a, null, `index ${i}`);
    else assert.ok(a !== null && Math.abs(a - e) <= tol, `index ${i}: ${a} != ${e}`);
  });
}

describe("ema", () => {
  test("weight 0 is the identity, NaN becomes missing", () => {
    assert.deepEqual(ema([0, 1, 2], [1, NaN, 3], 0), [1, null, 3]);
  });

  test("matches TensorBoard's debiased EMA on regular steps", () => {
    const w = 0.6;
    const ys = [2, 4, 8, 16];
    let last = 0;
    const expected = ys.map((y, i) => {
      last = last * w + (1 - w) * y;
      return last / (1 - w ** (i + 1));
    });
    close(ema([0, 1, 2, 3], ys, w), expected);
  });

  test("the first point is itself, a constant stays constant", () => {
    close(ema([0, 1, 2, 3], [5, 5, 5, 5], 0.9), [5, 5, 5, 5]);
  });

  test("a gap of d steps decays the past like d regular steps of the same value", () => {
    const full = ema([0, 1, 2, 3, 4], [0, 10, 10, 10, 10], 0.5);
    const sparse = ema([0, 4], [0, 10], 0.5);
    close([sparse[1] ?? null], [full[4] ?? null]);
  });

  test("missing values are skipped, not zeroed", () => {
    const out = ema([0, 1, 2], [4, null, 4], 0.8);
    close(out, [4, null, 4]);
  });
});

describe("interpolate and x axes", () => {
  test("linear inside, null outside the range and next to a gap", () => {
    close(interpolate([0, 10], [0, 100], [-1, 0, 2.5, 10, 11]), [null, 0, 25, 100, null]);
    close(interpolate([0, 1, 2], [0, null, 2], [0.5, 2]), [null, 2]);
  });

  test("env steps interpolated at each point's episode and clamped at the ends", () => {
    const axis = { step: [0, 10], value: [100, 200] };
    assert.deepEqual(xValues([0, 5, 10, 12], "env_steps", axis), [100, 150, 200, 200]);
    assert.deepEqual(xValues([3, 4], "episode"), [3, 4]);
    assert.equal(xValues([3], "wall_s"), null);
  });
});

describe("common grid", () => {
  test("the union of x values when it is small enough", () => {
    assert.deepEqual(commonGrid([[0, 2, 4], [1, 2, 3]], 10), [0, 1, 2, 3, 4]);
  });

  test("evenly spaced over the whole range otherwise", () => {
    assert.deepEqual(commonGrid([[0, 1, 2, 3, 4, 5, 6, 7, 8]], 5), [0, 2, 4, 6, 8]);
    assert.deepEqual(commonGrid([], 5), []);
  });
});

describe("seed bands", () => {
  const grid = [0, 1, 2];
  const runs = [
    { x: [0, 1, 2], y: [1, 2, 3] },
    { x: [0, 1, 2], y: [3, 4, 5] },
    { x: [0, 1], y: [2, 6] },
  ];

  test("min-max band and mean; a shorter run counts only where it has data", () => {
    const band = seedBand(grid, runs, "minmax");
    close(band.mean, [2, 4, 4]);
    close(band.lo, [1, 2, 3]);
    close(band.hi, [3, 6, 5]);
    assert.deepEqual(band.n, [3, 3, 2]);
  });

  test("95 % interval of the mean with Student's t", () => {
    const band = seedBand([0], [{ x: [0], y: [1] }, { x: [0], y: [3] }], "ci95");
    const half = 12.706 * Math.sqrt(2 / 2); // sd = sqrt(2), n = 2
    close(band.lo, [2 - half], 1e-9);
    close(band.hi, [2 + half], 1e-9);
    assert.equal(t975(4), 2.776);
    assert.equal(t975(200), 1.96);
  });

  test("one run has no interval; no runs, no mean", () => {
    const single = seedBand([0, 5], [{ x: [0, 1], y: [1, 1] }], "ci95");
    close(single.mean, [1, null]);
    close(single.lo, [null, null]);
  });

  test("runs on other x values are interpolated onto the grid", () => {
    const band = seedBand([0, 5, 10], [{ x: [0, 10], y: [0, 10] }, { x: [0, 10], y: [10, 0] }], "minmax");
    close(band.mean, [5, 5, 5]);
    close(band.lo, [0, 5, 0]);
  });
});

describe("grouping and summaries", () => {
  test("groups in the fixed algorithm order, runs by seed", () => {
    const runs = [
      { id: 1, algo: "cmd-maddpg", seed: 1 },
      { id: 2, algo: "zeta", seed: 0 },
      { id: 3, algo: "maddpg", seed: 2 },
      { id: 4, algo: "cmd-maddpg", seed: 0 },
      { id: 5, algo: "maddpg", seed: 0 },
    ];
    const groups = groupByAlgo(runs);
    assert.deepEqual(
      groups.map((g) => [g.algo, g.runs.map((r) => r.id)]),
      [
        ["maddpg", [5, 3]],
        ["cmd-maddpg", [4, 1]],
        ["zeta", [2]],
      ],
    );
  });

  test("tail mean over the last tenth of the steps", () => {
    const steps = Array.from({ length: 101 }, (_, i) => i);
    const values = steps.map((s) => (s >= 90 ? 1 : 0));
    assert.equal(tailMean(steps, values), 1);
    assert.equal(tailMean([], []), null);
    assert.equal(tailMean([0, 1], [null, null]), null);
  });

  test("mean and sample sd", () => {
    const s = stats([1, 2, 3, null]);
    assert.ok(s);
    assert.equal(s.mean, 2);
    assert.equal(s.sd, 1);
    assert.equal(s.n, 3);
    assert.equal(stats([null]), null);
  });
});

describe("series store", () => {
  test("appends in order, replaces a repeated step, inserts a late one", () => {
    const store = new SeriesStore(["reward"]);
    store.load({ reward: { step: [0, 2], value: [1, 3] }, tec: { step: [0], value: [9] } });
    assert.equal(store.get("tec"), undefined);
    const added = store.append([
      { step: 3, values: { reward: 4, tec: 1 } },
      { step: 2, values: { reward: 30 } },
      { step: 1, values: { reward: 2 } },
      { step: 4, values: { reward: NaN } },
    ]);
    assert.equal(added, 3);
    assert.deepEqual(store.get("reward"), { step: [0, 1, 2, 3, 4], value: [1, 2, 30, 4, null] });
    assert.equal(store.size, 5);
  });
});

describe("comparison", async () => {
  const { compareRuns, compareTable } = await import("./compare.ts");
  const run = (id: number, algo: string, seed: number) => ({ id, algo, seed });

  test("groups by algorithm on one grid, band over seeds, smoothing per run", () => {
    const out = compareRuns(
      [
        { run: run(2, "cmd-maddpg", 0), step: [0, 1, 2], value: [10, 10, 10] },
        { run: run(1, "maddpg", 0), step: [0, 1, 2], value: [0, 2, 4] },
        { run: run(3, "maddpg", 1), step: [0, 1, 2], value: [2, 4, 6] },
      ],
      { axis: "episode", smoothing: 0, band: "minmax", maxPoints: 100 },
    );
    assert.deepEqual(out.x, [0, 1, 2]);
    assert.deepEqual(out.groups.map((g) => g.algo), ["maddpg", "cmd-maddpg"]);
    close(out.groups[0]?.mean ?? [], [1, 3, 5]);
    close(out.groups[0]?.lo ?? [], [0, 2, 4]);
    close(out.groups[1]?.hi ?? [], [10, 10, 10]);
    assert.deepEqual(out.groups[0]?.runs.map((r) => r.run.seed), [0, 1]);
  });

  test("env-steps axis: runs land where their env steps say", () => {
    const out = compareRuns(
      [{ run: run(1, "maddpg", 0), step: [0, 1], value: [1, 3], axis: { step: [0, 1], value: [100, 200] } }],
      { axis: "env_steps", smoothing: 0, band: "none", maxPoints: 10 },
    );
    assert.deepEqual(out.x, [100, 200]);
    close(out.groups[0]?.mean ?? [], [1, 3]);
    const missing = compareRuns([{ run: run(1, "maddpg", 0), step: [0], value: [1] }], {
      axis: "wall_s",
      smoothing: 0,
      band: "none",
      maxPoints: 10,
    });
    assert.deepEqual(missing.groups, []);
  });

  test("table: tail means per run, mean over seeds, the better group marked", () => {
    const series = (v: number) => ({ reward: { step: [0, 10], value: [0, v] }, tec: { step: [0, 10], value: [5, 5] } });
    const table = compareTable(
      [
        { name: "reward", better: "high" },
        { name: "tec", better: "low" },
      ],
      [
        { run: run(1, "maddpg", 0), series: series(1) },
        { run: run(2, "maddpg", 1), series: series(3) },
        { run: run(3, "cmd-maddpg", 0), series: series(4) },
      ],
    );
    const reward = table[0]?.cells ?? [];
    assert.equal(reward[0]?.stats?.mean, 2);
    assert.equal(reward[0]?.stats?.n, 2);
    assert.deepEqual(reward.map((c) => c.best), [false, true]);
    assert.deepEqual(table[1]?.cells.map((c) => c.best), [false, false]); // a tie marks nobody
  });
});
