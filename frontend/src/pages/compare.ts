/**
 * The comparison: runs grouped by algorithm, each group's mean with a seed band, EMA smoothing,
 * x axis episode / environment steps / wall time, the paper's metrics side by side in a table,
 * PNG and CSV export; on an experiment, share links (create, copy, revoke) for users.
 *
 * ``/experiments/:id`` follows the experiment live; ``/compare?runs=1,2,3`` compares any runs
 * and refreshes while some of them are still active. Chart state lives in the URL query.
 */

import {
  AXIS_SERIES,
  type ExperimentOut,
  METRIC_LABELS,
  type RunOut,
  TABLE_METRICS,
  api,
} from "../api/client.ts";
import { type BandSpec, Chart, type SeriesSpec } from "../charts/chart.ts";
import { algoColor, withAlpha } from "../colors.ts";
import type { Context, Page } from "../context.ts";
import { type Comparison, type RunSeries, compareRuns, compareTable } from "../data/compare.ts";
import { SeriesStore } from "../data/series.ts";
import { type BandKind, X_AXES, type XAxis, groupByAlgo } from "../data/transforms.ts";
import { LiveStream, type LiveMessage } from "../live.ts";
import { clear, csvCell, download, fmt, h, select } from "../ui/dom.ts";
import { ACTIVE, algoBadge, statusPill } from "../ui/status.ts";
import { sharePanel } from "./share.ts";

const DETAILS = ["500", "2000", "5000", "20000"];
const BANDS: [BandKind, string][] = [
  ["ci95", "95 % interval of the mean"],
  ["minmax", "min–max over seeds"],
  ["none", "no band"],
];
const CHART_METRICS = ["reward", "tec", "zone_steps", "capture_rate", "uav_conflicts", "efficiency", "early_warnings", "capture_time", "path_length", "critic_loss", "actor_loss"];
const TABLE_POINTS = 2000;
const RECOMPUTE_MS = 250;
const POLL_MS = 5000;

export function comparePage(ctx: Context, params: Record<string, string>, query: URLSearchParams): Page {
  const experimentId = params.id ? Number(params.id) : null;
  const runIds = (query.get("runs") ?? "").split(",").map(Number).filter((n) => Number.isInteger(n) && n > 0);
  const state = {
    metric: CHART_METRICS.includes(query.get("metric") ?? "") ? (query.get("metric") as string) : "reward",
    axis: (Object.keys(X_AXES) as XAxis[]).includes(query.get("x") as XAxis) ? (query.get("x") as XAxis) : "episode",
    smoothing: Math.min(Math.max(Number(query.get("smooth") ?? 0.6) || 0, 0), 0.99),
    band: (BANDS.map((b) => b[0]) as string[]).includes(query.get("band") ?? "") ? (query.get("band") as BandKind) : "minmax",
    seeds: query.get("seeds") === "1",
    points: DETAILS.includes(query.get("points") ?? "") ? (query.get("points") as string) : "2000",
  };
  let experiment: ExperimentOut | null = null;
  let runs: RunOut[] = [];
  const chartStores = new Map<number, SeriesStore>();
  const tableStores = new Map<number, SeriesStore>();
  let comparison: Comparison | null = null;
  let disposed = false;
  let live: LiveStream | null = null;
  let recomputeTimer = 0;
  let pollTimer = 0;
  let loadToken = 0;

  const title = h("h1", {}, experimentId ? `Experiment #${experimentId}` : "Comparison");
  const subtitle = h("p", { class: "muted" });
  const runList = h("div", { class: "run-chips" });
  const legend = h("ul", { class: "legend", "aria-label": "Groups" });
  const chart = new Chart({ title: "", xLabel: "", series: [] });
  chart.el.classList.add("compare-chart");
  const chartNote = h("p", { class: "muted", "aria-live": "polite" });
  const table = h("table", { class: "metrics-table" });
  const perRun = h("table", { class: "metrics-table per-run" });
  const shareBox = h("div");
  const body = h("div", { class: "compare-body" }, h("p", { class: "muted" }, "Loading…"));

  function saveQuery(): void {
    const q = new URLSearchParams();
    if (!experimentId && runIds.length) q.set("runs", runIds.join(","));
    if (state.metric !== "reward") q.set("metric", state.metric);
    if (state.axis !== "episode") q.set("x", state.axis);
    if (state.smoothing !== 0.6) q.set("smooth", String(state.smoothing));
    if (state.band !== "minmax") q.set("band", state.band);
    if (state.seeds) q.set("seeds", "1");
    if (state.points !== "2000") q.set("points", state.points);
    ctx.setQuery(q);
  }

  const controls = h(
    "div",
    { class: "row controls", role: "group", "aria-label": "Chart options" },
    select("Metric", CHART_METRICS.map((m) => [m, METRIC_LABELS[m] ?? m] as const), state.metric, (v) => { state.metric = v; saveQuery(); void loadChartSeries(); }, "cmp-metric"),
    select("x axis", (Object.entries(X_AXES) as [XAxis, string][]).map(([k, v]) => [k, v] as const), state.axis, (v) => { state.axis = v as XAxis; saveQuery(); void loadChartSeries(); }, "cmp-axis"),
    h(
      "label",
      { class: "field inline" },
      h("span", {}, "Smoothing"),
      h("input", {
        type: "range", min: 0, max: 0.99, step: 0.01, value: state.smoothing, id: "cmp-smooth", "aria-label": "EMA smoothing weight",
        oninput: (e: Event) => {
          state.smoothing = Number((e.target as HTMLInputElement).value);
          (e.target as HTMLInputElement).nextElementSibling!.textContent = state.smoothing.toFixed(2);
          saveQuery();
          recompute(true);
        },
      }),
      h("output", { class: "mono" }, state.smoothing.toFixed(2)),
    ),
    select("Band", BANDS, state.band, (v) => { state.band = v as BandKind; saveQuery(); recompute(true); }, "cmp-band"),
    h("label", { class: "check" }, h("input", { type: "checkbox", id: "cmp-seeds", checked: state.seeds, onchange: (e: Event) => { state.seeds = (e.target as HTMLInputElement).checked; saveQuery(); recompute(true); } }), " each seed"),
    select("Detail", DETAILS.map((d) => [d, `${Number(d).toLocaleString("en-US")} points/run`] as const), state.points, (v) => { state.points = v; saveQuery(); void loadChartSeries(); }, "cmp-points"),
    h("span", { class: "spacer" }),
    h("button", { type: "button", id: "export-png", onclick: () => exportPng() }, "PNG"),
    h("button", { type: "button", id: "export-csv", onclick: () => exportCsv() }, "CSV"),
  );

  function showRuns(): void {
    const groups = groupByAlgo(runs);
    clear(
      runList,
      ...groups.map((g) =>
        h(
          "div",
          { class: "group-runs" },
          algoBadge(g.algo),
          ...g.runs.map((r) =>
            h("a", { href: ctx.href(`/runs/${r.id}`), "data-link": true, class: "run-chip", "data-run": r.id }, `#${r.id} seed ${r.seed} `, statusPill(r.status), h("span", { class: "mono muted" }, ` ${r.episodes_done}/${r.total_episodes}`)),
          ),
        ),
      ),
    );
    const scenarios = [...new Set(runs.map((r) => r.scenario))].join(", ");
    subtitle.textContent = `${runs.length} runs on ${scenarios || "–"} · ${groups.map((g) => `${g.algo} × ${g.runs.length}`).join(" vs ")}`;
  }

  async function fetchSeries(run: RunOut, names: string[], points: number): Promise<Record<string, { step: number[]; value: (number | null)[] }>> {
    const out = await api.get("/api/runs/{run_id}/metrics", { path: { run_id: run.id }, query: { series: names.join(","), max_points: points } });
    return out.series;
  }

  async function loadChartSeries(): Promise<void> {
    const token = ++loadToken;
    const names = [state.metric, ...(state.axis === "episode" ? [] : [state.axis])];
    chartNote.textContent = "Loading series…";
    try {
      const all = await Promise.all(runs.map((r) => fetchSeries(r, names, Number(state.points))));
      if (disposed || token !== loadToken) return;
      runs.forEach((r, i) => {
        const store = new SeriesStore([state.metric, ...AXIS_SERIES]);
        store.load(all[i] ?? {});
        chartStores.set(r.id, store);
      });
      recompute(true, true);
    } catch (error) {
      chartNote.textContent = `Could not load the series: ${error instanceof Error ? error.message : String(error)}`;
    }
  }

  async function loadTableSeries(): Promise<void> {
    const names = TABLE_METRICS.map((m) => m.name);
    try {
      const all = await Promise.all(runs.map((r) => fetchSeries(r, names, TABLE_POINTS)));
      if (disposed) return;
      runs.forEach((r, i) => {
        const store = new SeriesStore(names);
        store.load(all[i] ?? {});
        tableStores.set(r.id, store);
      });
      renderTable();
    } catch {
      // the chart's note already says the server is unhappy
    }
  }

  function seriesSpecs(): { series: SeriesSpec[]; bands: BandSpec[]; columns: (cmp: Comparison) => (number | null)[][] } {
    const series: SeriesSpec[] = [];
    const bands: BandSpec[] = [];
    const groups = comparison?.groups ?? [];
    for (const g of groups) {
      const color = algoColor(g.algo);
      const hasBand = state.band !== "none";
      series.push({ label: `${g.algo} mean`, color, width: 2.5 });
      if (hasBand) {
        series.push({ label: `${g.algo} high`, color, legend: false, line: false });
        series.push({ label: `${g.algo} low`, color, legend: false, line: false });
        bands.push({ hi: series.length - 1, lo: series.length, fill: withAlpha(color, 0.18) });
      }
      if (state.seeds) {
        for (const r of g.runs) series.push({ label: `${g.algo} seed ${r.run.seed} (#${r.run.id})`, color: withAlpha(color, 0.45), width: 1, legend: false });
      }
    }
    const columns = (cmp: Comparison): (number | null)[][] =>
      cmp.groups.flatMap((g) => [
        g.mean,
        ...(state.band !== "none" ? [g.hi, g.lo] : []),
        ...(state.seeds ? g.runs.map((r) => r.y) : []),
      ]);
    return { series, bands, columns };
  }

  let lastShape = "";

  /** Recompute the comparison from the stores (throttled unless ``now``). */
  function recompute(now = false, resetZoom = false): void {
    window.clearTimeout(recomputeTimer);
    if (!now) {
      recomputeTimer = window.setTimeout(() => recompute(true), RECOMPUTE_MS);
      return;
    }
    const input: RunSeries[] = runs.flatMap((r) => {
      const store = chartStores.get(r.id);
      const s = store?.get(state.metric);
      if (!s || !s.step.length) return [];
      const axis = state.axis === "episode" ? undefined : store?.get(state.axis);
      return [{ run: { id: r.id, algo: r.algo, seed: r.seed }, step: s.step, value: s.value, axis }];
    });
    comparison = compareRuns(input, { axis: state.axis, smoothing: state.smoothing, band: state.band, maxPoints: Number(state.points) });
    const { series, bands, columns } = seriesSpecs();
    const shape = JSON.stringify([series.map((s) => s.label), state.axis, state.metric]);
    const data = [comparison.x, ...columns(comparison)] as [number[], ...(number | null)[][]];
    const spec = { title: METRIC_LABELS[state.metric] ?? state.metric, xLabel: X_AXES[state.axis], series, bands, height: 360, legend: false };
    if (shape !== lastShape) {
      lastShape = shape;
      chart.setSpec(spec, data);
    } else {
      chart.setData(data, resetZoom);
    }
    const perGroup = comparison.groups.map((g) => `${g.algo}: ${g.runs.length} run${g.runs.length === 1 ? "" : "s"}`).join(" · ");
    chartNote.textContent = comparison.x.length
      ? `${perGroup}. ${comparison.x.length.toLocaleString("en-US")} x values. Wheel or +/− zooms, drag or arrows pan, double-click or 0 resets.`
      : "No points yet: the curves appear as the runs train.";
    chart.el.dataset.points = String(comparison.x.length);
    chart.el.dataset.series = String(series.length);
    clear(
      legend,
      ...comparison.groups.map((g) =>
        h("li", {}, h("span", { class: "swatch", style: `--c: ${algoColor(g.algo)}` }), h("strong", {}, g.algo), ` mean of ${g.runs.length} seed${g.runs.length === 1 ? "" : "s"}`, state.band !== "none" ? `, band: ${BANDS.find((b) => b[0] === state.band)?.[1]}` : ""),
      ),
    );
  }

  function renderTable(): void {
    const input = runs.map((r) => {
      const store = tableStores.get(r.id);
      const series: Record<string, { step: number[]; value: (number | null)[] } | undefined> = {};
      for (const m of TABLE_METRICS) series[m.name] = store?.get(m.name);
      return { run: { id: r.id, algo: r.algo, seed: r.seed }, series };
    });
    const rows = compareTable(TABLE_METRICS, input);
    const groups = groupByAlgo(runs);
    clear(
      table,
      h("caption", {}, "The paper's metrics: each run's mean over its last 10 % of episodes, then mean ± sd over seeds (n). Bold: the better group."),
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "metric"), h("th", { scope: "col" }, "better"), ...groups.map((g) => h("th", { scope: "col", class: "num" }, algoBadge(g.algo))))),
      h(
        "tbody",
        {},
        ...rows.map((row) => {
          const meta = TABLE_METRICS.find((m) => m.name === row.metric);
          return h(
            "tr",
            { "data-metric": row.metric },
            h("th", { scope: "row" }, meta?.label ?? row.metric),
            h("td", { class: "muted" }, meta?.better === "high" ? "higher ↑" : "lower ↓"),
            ...row.cells.map((c) =>
              h("td", { class: `num mono ${c.best ? "best" : ""}` }, c.stats ? (c.stats.n > 1 ? `${fmt(c.stats.mean, 3)} ± ${fmt(c.stats.sd, 2)} (${c.stats.n})` : `${fmt(c.stats.mean, 3)} (1)`) : "–", c.best ? h("span", { class: "sr-only" }, " (better)") : ""),
            ),
          );
        }),
      ),
    );
    clear(
      perRun,
      h("caption", {}, "Per run (mean over the last 10 % of episodes)"),
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "run"), h("th", { scope: "col" }, "algorithm"), h("th", { scope: "col", class: "num" }, "seed"), ...TABLE_METRICS.map((m) => h("th", { scope: "col", class: "num" }, METRIC_LABELS[m.name] ?? m.name)))),
      h(
        "tbody",
        {},
        ...groups.flatMap((g) =>
          g.runs.map((r) => {
            const store = tableStores.get(r.id);
            const table1 = compareTable(TABLE_METRICS, [{ run: r, series: Object.fromEntries(TABLE_METRICS.map((m) => [m.name, store?.get(m.name)])) }]);
            return h(
              "tr",
              {},
              h("td", {}, h("a", { href: ctx.href(`/runs/${r.id}`), "data-link": true }, `#${r.id}`)),
              h("td", {}, algoBadge(r.algo)),
              h("td", { class: "num" }, r.seed),
              ...table1.map((row) => h("td", { class: "num mono" }, fmt(row.cells[0]?.stats?.mean, 3))),
            );
          }),
        ),
      ),
    );
  }

  function onMessages(messages: LiveMessage[]): void {
    let grew = false;
    let resync = false;
    for (const m of messages) {
      if (m.dropped) resync = true;
      if (m.type === "points") {
        chartStores.get(m.run_id)?.append(m.points);
        tableStores.get(m.run_id)?.append(m.points);
        const run = runs.find((r) => r.id === m.run_id);
        if (run) run.episodes_done = Math.max(run.episodes_done, m.episodes_done);
        grew = true;
      } else if (m.type === "status") {
        const i = runs.findIndex((r) => r.id === m.run.id);
        if (i >= 0) runs[i] = m.run;
        else if (experimentId && m.run.experiment_id === experimentId) runs.push(m.run);
        grew = true;
      }
    }
    if (resync) {
      void loadChartSeries();
      void loadTableSeries();
    } else if (grew) {
      recompute();
      scheduleTable();
    }
    showRuns();
  }

  let tableTimer = 0;
  function scheduleTable(): void {
    if (tableTimer) return;
    tableTimer = window.setTimeout(() => {
      tableTimer = 0;
      renderTable();
    }, 1000);
  }

  function exportCsv(): void {
    if (!comparison) return;
    const header = [X_AXES[state.axis]];
    const cols: (number | null)[][] = [];
    for (const g of comparison.groups) {
      header.push(`${g.algo} mean`, `${g.algo} low`, `${g.algo} high`, `${g.algo} n`);
      cols.push(g.mean, g.lo, g.hi, g.n);
      for (const r of g.runs) {
        header.push(`${g.algo} seed ${r.run.seed} run ${r.run.id}`);
        cols.push(r.y);
      }
    }
    const lines = [header.map(csvCell).join(",")];
    comparison.x.forEach((x, i) => lines.push([x, ...cols.map((c) => c[i] ?? "")].map(csvCell).join(",")));
    const name = `${experiment ? `experiment-${experiment.id}` : "comparison"}-${state.metric}-by-${state.axis}.csv`;
    download(name, new Blob([`${lines.join("\n")}\n`], { type: "text/csv" }));
  }

  function exportPng(): void {
    const source = chart.canvas;
    if (!source || !comparison) return;
    const styles = getComputedStyle(document.documentElement);
    const bg = styles.getPropertyValue("--bg").trim() || "#fff";
    const fg = styles.getPropertyValue("--fg").trim() || "#000";
    const dpr = window.devicePixelRatio || 1;
    const head = 56 * dpr;
    const out = document.createElement("canvas");
    out.width = source.width;
    out.height = source.height + head;
    const g = out.getContext("2d");
    if (!g) return;
    g.fillStyle = bg;
    g.fillRect(0, 0, out.width, out.height);
    g.fillStyle = fg;
    g.font = `${15 * dpr}px system-ui, sans-serif`;
    const heading = `${experiment?.name ?? "Comparison"} — ${METRIC_LABELS[state.metric] ?? state.metric} by ${X_AXES[state.axis]} (EMA ${state.smoothing.toFixed(2)})`;
    g.fillText(heading, 12 * dpr, 22 * dpr);
    let x = 12 * dpr;
    g.font = `${12 * dpr}px system-ui, sans-serif`;
    for (const group of comparison.groups) {
      g.fillStyle = algoColor(group.algo);
      g.fillRect(x, 34 * dpr, 14 * dpr, 10 * dpr);
      g.fillStyle = fg;
      const label = `${group.algo} (${group.runs.length} seeds${state.band !== "none" ? `, ${BANDS.find((b) => b[0] === state.band)?.[1]}` : ""})`;
      g.fillText(label, x + 20 * dpr, 44 * dpr);
      x += g.measureText(label).width + 44 * dpr;
    }
    g.drawImage(source, 0, head);
    out.toBlob((blob) => {
      if (blob) download(`${experiment ? `experiment-${experiment.id}` : "comparison"}-${state.metric}.png`, blob);
    }, "image/png");
  }

  async function load(): Promise<void> {
    try {
      if (experimentId) {
        experiment = await api.get("/api/experiments/{experiment_id}", { path: { experiment_id: experimentId } });
        runs = experiment.runs;
        title.textContent = experiment.name;
      } else {
        if (!runIds.length) {
          clear(body, h("div", { class: "empty" }, h("h2", {}, "Nothing to compare"), h("p", {}, "Select runs in the ", h("a", { href: ctx.href("/"), "data-link": true }, "runs list"), ", or open an experiment.")));
          return;
        }
        runs = await Promise.all(runIds.map((id) => api.get("/api/runs/{run_id}", { path: { run_id: id } })));
      }
    } catch (error) {
      clear(body, h("div", { class: "empty error", role: "alert" }, h("h2", {}, "Could not load the comparison"), h("p", {}, error instanceof Error ? error.message : String(error))));
      return;
    }
    if (disposed) return;
    showRuns();
    clear(
      body,
      h("section", { class: "panel" }, controls, legend, chart.el, chartNote),
      h("section", { class: "panel" }, h("h2", {}, "Metrics side by side"), h("div", { class: "table-wrap" }, table)),
      h("details", { class: "panel" }, h("summary", {}, "Per run"), h("div", { class: "table-wrap" }, perRun)),
    );
    await Promise.all([loadChartSeries(), loadTableSeries()]);
    if (experimentId) {
      live = new LiveStream(`/api/experiments/${experimentId}/live`, ctx.auth.token, {
        hello: (hello) => {
          if (hello.experiment) {
            runs = hello.experiment.runs;
            showRuns();
          }
          if (live && live.attempts > 1) {
            void loadChartSeries();
            void loadTableSeries();
          }
        },
        messages: (m) => onMessages(m),
        state: (s, detail) => ctx.connection(s, detail),
      });
      if (ctx.who.can_write && experiment) shareBox.replaceChildren(sharePanel(experiment));
    } else {
      poll();
    }
  }

  function poll(): void {
    pollTimer = window.setTimeout(async () => {
      if (disposed) return;
      if (runs.some((r) => ACTIVE.includes(r.status)) && document.visibilityState === "visible") {
        try {
          runs = await Promise.all(runs.map((r) => api.get("/api/runs/{run_id}", { path: { run_id: r.id } })));
          showRuns();
          await Promise.all([loadChartSeries(), loadTableSeries()]);
        } catch {
          // try again at the next tick
        }
      }
      poll();
    }, POLL_MS);
  }

  const el = h(
    "section",
    { class: "page compare-page", "data-experiment": experimentId ?? "" },
    h("div", { class: "row head" }, title, h("span", { class: "spacer" }), shareBox),
    subtitle,
    runList,
    body,
  );
  void load();

  return {
    title: experimentId ? `experiment #${experimentId}` : "comparison",
    el,
    dispose() {
      disposed = true;
      live?.close();
      window.clearTimeout(recomputeTimer);
      window.clearTimeout(pollTimer);
      window.clearTimeout(tableTimer);
      chart.destroy();
    },
  };
}
