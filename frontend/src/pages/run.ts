/**
 * One run, live: the battlefield with playback of stored episodes, curves of the paper's
 * metrics growing as the worker reports them, status, events and the resolved config.
 *
 * Data flow: the live socket opens first and its messages wait in a buffer until the REST
 * snapshot of the series has loaded; every hello (the first, and each reconnect) and every
 * "dropped" notice reloads the snapshot, and the buffered points merge into it by step.
 */

import { AXIS_SERIES, CURVES, METRIC_LABELS, type RunDetail, type RunOut, api } from "../api/client.ts";
import { type Frame, geometryOf, isFrame } from "../battlefield/field.ts";
import { Player } from "../battlefield/player.ts";
import { Chart } from "../charts/chart.ts";
import { algoColor, withAlpha } from "../colors.ts";
import type { Context, Page } from "../context.ts";
import { SeriesStore } from "../data/series.ts";
import { X_AXES, type XAxis, ema, xValues } from "../data/transforms.ts";
import { LiveStream, type LiveMessage } from "../live.ts";
import { type RunAction, runAction } from "../ui/actions.ts";
import { clear, download, fmt, fmtDuration, fmtTime, h, select, toast } from "../ui/dom.ts";
import { ACTIVE, RETRYABLE, algoBadge, statusPill } from "../ui/status.ts";

const MAX_POINTS = 2000;
const RATES = ["capture_rate", "efficiency"];
const HEADLINE = ["reward", "tec", "capture_rate", "uav_conflicts", "efficiency", "env_steps", "wall_s", "transitions_per_s"];

function framesOf(raw: unknown[]): Frame[] {
  return raw.filter(isFrame);
}

export function runPage(ctx: Context, params: Record<string, string>, query: URLSearchParams): Page {
  const runId = Number(params.id);
  let run: RunDetail | null = null;
  let axis: XAxis = (Object.keys(X_AXES) as XAxis[]).includes(query.get("x") as XAxis) ? (query.get("x") as XAxis) : "episode";
  let smoothing = Math.min(Math.max(Number(query.get("smooth") ?? 0.6) || 0, 0), 0.99);
  let disposed = false;
  let live: LiveStream | null = null;
  let ready = false;
  let buffered: LiveMessage[] = [];
  let chartsPending = false;
  const awaiting: { receivedAt: number; step: number }[] = [];
  const store = new SeriesStore([...CURVES, ...AXIS_SERIES, ...HEADLINE]);
  const charts = new Map<string, Chart>();
  let player: Player | null = null;

  const title = h("h1", {}, `Run #${runId}`);
  const badges = h("div", { class: "row badges" });
  const actions = h("div", { class: "row actions" });
  const progress = h("div", { class: "run-progress" });
  const headline = h("dl", { class: "headline" });
  const events = h("tbody");
  const configBox = h("div", { class: "config-tables" });
  const fieldBox = h("div", { class: "field-col" }, h("p", { class: "muted" }, "Loading…"));
  const chartGrid = h("div", { class: "chart-grid" });
  const curveLegend = h("ul", { class: "legend" });
  const pointsInfo = h("span", { class: "muted", id: "points-info", "aria-live": "off" });

  const controls = h(
    "div",
    { class: "row controls" },
    select("x axis", (Object.entries(X_AXES) as [XAxis, string][]).map(([k, v]) => [k, v] as const), axis, (v) => {
      axis = v as XAxis;
      saveQuery();
      updateCharts(true);
    }),
    h(
      "label",
      { class: "field inline" },
      h("span", {}, "Smoothing"),
      h("input", {
        type: "range",
        min: 0,
        max: 0.99,
        step: 0.01,
        value: smoothing,
        "aria-label": "EMA smoothing weight",
        oninput: (e: Event) => {
          smoothing = Number((e.target as HTMLInputElement).value);
          (e.target as HTMLInputElement).nextElementSibling!.textContent = smoothing.toFixed(2);
          saveQuery();
          updateCharts();
        },
      }),
      h("output", { class: "mono" }, smoothing.toFixed(2)),
    ),
    pointsInfo,
  );

  function saveQuery(): void {
    const q = new URLSearchParams();
    if (axis !== "episode") q.set("x", axis);
    if (smoothing !== 0.6) q.set("smooth", String(smoothing));
    ctx.setQuery(q);
  }

  function showRun(next: RunOut | RunDetail): void {
    run = { ...(run ?? ({ resolved_config: {}, events: [] } as unknown as RunDetail)), ...next };
    const r = run;
    title.textContent = `Run #${r.id}`;
    clear(
      badges,
      algoBadge(r.algo),
      h("span", { class: "chip" }, r.scenario),
      h("span", { class: "chip" }, `seed ${r.seed}`),
      statusPill(r.status),
      r.experiment_id ? h("a", { href: ctx.href(`/experiments/${r.experiment_id}`), "data-link": true }, `experiment #${r.experiment_id} →`) : "",
      r.status === "failed" && r.reason ? h("span", { class: "error" }, r.reason) : "",
    );
    const pct = Math.round(r.progress * 100);
    clear(
      progress,
      h("span", { class: "progress wide", role: "progressbar", "aria-valuenow": pct, "aria-valuemin": 0, "aria-valuemax": 100, "aria-label": "Progress" }, h("span", { style: `width:${pct}%` })),
      h("span", { class: "mono" }, ` ${r.episodes_done} / ${r.total_episodes} episodes · attempt ${r.attempt}/${r.attempt_limit}`),
    );
    const buttons: HTMLElement[] = [];
    const act = (action: RunAction, label: string, cls = ""): HTMLElement =>
      h("button", { type: "button", class: cls, "data-action": action, onclick: () => void runAction(action, r).then((done) => {
        if (done && action === "delete") ctx.navigate("/");
        else if (done) void refreshRun();
      }) }, label);
    if (ctx.who.can_write) {
      if (ACTIVE.includes(r.status)) buttons.push(act("cancel", "Cancel run", "danger"));
      if (RETRYABLE.includes(r.status)) buttons.push(act("retry", "Retry"));
      if (r.status !== "running") buttons.push(act("delete", "Delete", "ghost"));
    }
    if (run?.viewer_url) {
      // A `swarmdeck view` of this run is running and said where it listens.
      buttons.push(h("a", { class: "button", href: run.viewer_url, target: "_blank", rel: "noopener", "data-viewer": true }, "Open in viser ↗"));
    }
    buttons.push(
      h("button", { type: "button", onclick: () => void exportFile("csv") }, "Metrics CSV"),
      h("button", { type: "button", onclick: () => void exportFile("json") }, "Metrics JSON"),
    );
    clear(actions, ...buttons);
    updateHeadline();
  }

  function updateHeadline(): void {
    const values: Record<string, unknown> = { ...(run?.latest ?? {}) };
    for (const name of HEADLINE) {
      const s = store.get(name);
      const v = s?.value[s.value.length - 1];
      if (typeof v === "number") values[name] = v;
    }
    clear(
      headline,
      ...HEADLINE.flatMap((name) => [
        h("dt", {}, name === "wall_s" ? "wall time" : name === "transitions_per_s" ? "transitions/s" : METRIC_LABELS[name] ?? name.replaceAll("_", " ")),
        h("dd", { class: "mono", "data-metric": name }, name === "wall_s" ? fmtDuration(values[name] as number) : fmt(values[name])),
      ]),
    );
  }

  function showDetail(detail: RunDetail): void {
    showRun(detail);
    clear(
      events,
      ...detail.events.map((e) =>
        h("tr", {}, h("td", { class: "mono" }, fmtTime(e.at)), h("td", {}, e.from_status ?? "–", " → ", e.to_status), h("td", { class: "num" }, e.attempt), h("td", {}, e.reason)),
      ),
    );
    const overrides = detail.config;
    const tables = Object.entries(detail.resolved_config as Record<string, Record<string, unknown>>).map(([part, fields]) =>
      h(
        "table",
        { class: "config" },
        h("caption", {}, part === "algo" ? "Algorithm" : part === "env" ? "Environment" : part),
        h("tbody", {}, ...Object.entries(fields).map(([k, v]) =>
          h(
            "tr",
            { class: k in overrides ? "overridden" : "", title: k in overrides ? "set by this run" : "default" },
            h("th", { scope: "row" }, k, k in overrides ? h("span", { class: "sr-only" }, " (set by this run)") : ""),
            h("td", { class: "mono" }, typeof v === "number" ? fmt(v, 6) : JSON.stringify(v)),
          ),
        )),
      ),
    );
    clear(configBox, ...tables);
    const geometry = geometryOf((detail.resolved_config as { env?: Record<string, unknown> }).env);
    if (!player) {
      player = new Player({
        color: algoColor(detail.algo),
        geometry,
        load: async (episode) => {
          const t = await api.get("/api/runs/{run_id}/trajectories", { path: { run_id: runId }, query: { episode } });
          return framesOf(t.trajectories[0]?.frames ?? []);
        },
      });
      clear(fieldBox, player.el);
    } else {
      player.setColor(algoColor(detail.algo), geometry);
    }
  }

  async function refreshRun(): Promise<void> {
    try {
      const detail = await api.get("/api/runs/{run_id}", { path: { run_id: runId } });
      if (!disposed) showDetail(detail);
    } catch (error) {
      if (!disposed && !run) {
        clear(el, h("section", { class: "panel empty", role: "alert" }, h("h1", {}, `Run #${runId}`), h("p", {}, error instanceof Error ? error.message : String(error)), h("a", { href: ctx.href("/"), "data-link": true }, "Back to the runs")));
      }
    }
  }

  async function loadSeries(): Promise<void> {
    ready = false;
    const names = [...new Set([...CURVES, ...AXIS_SERIES, ...HEADLINE])].join(",");
    try {
      const snapshot = await api.get("/api/runs/{run_id}/metrics", { path: { run_id: runId }, query: { series: names, max_points: MAX_POINTS } });
      if (disposed) return;
      store.load(snapshot.series);
      ready = true;
      const pending = buffered;
      buffered = [];
      onMessages(pending, performance.now());
      updateCharts(true);
    } catch (error) {
      pointsInfo.textContent = `series not loaded: ${error instanceof Error ? error.message : String(error)}`;
    }
  }

  async function loadTrajectories(): Promise<void> {
    try {
      const t = await api.get("/api/runs/{run_id}/trajectories", { path: { run_id: runId }, query: { last: 1 } });
      if (disposed || !player) return;
      player.setEpisodes(t.episodes);
      const latest = t.trajectories[t.trajectories.length - 1];
      if (latest) player.live(latest.episode, framesOf(latest.frames));
      else player.draw();
    } catch {
      // no stored episode yet; the next one arrives live
    }
  }

  function chartFor(name: string): Chart {
    let chart = charts.get(name);
    if (!chart) {
      const color = algoColor(run?.algo ?? "");
      chart = new Chart({
        title: METRIC_LABELS[name] ?? name,
        xLabel: X_AXES[axis],
        series: [
          { label: "per episode", color: withAlpha(color, 0.3), width: 1 },
          { label: `EMA ${smoothing.toFixed(2)}`, color, width: 2 },
        ],
        height: 190,
        legend: false,
        yRange: RATES.includes(name) ? [0, 1] : undefined,
      });
      chart.el.dataset.metric = name;
      charts.set(name, chart);
      chartGrid.append(chart.el);
      if (name === CURVES[0]) chart.onDraw(onFirstChartDrawn);
    }
    return chart;
  }

  function onFirstChartDrawn(): void {
    if (!awaiting.length) return;
    const batch = awaiting.splice(0);
    requestAnimationFrame(() => {
      const drawnAt = performance.now();
      for (const item of batch) {
        window.dispatchEvent(new CustomEvent("swarmdeck:point-drawn", { detail: { run: runId, step: item.step, receivedAt: item.receivedAt, drawnAt } }));
      }
    });
  }

  function updateCharts(rebuild = false): void {
    if (chartsPending && !rebuild) return;
    chartsPending = true;
    requestAnimationFrame(() => {
      chartsPending = false;
      if (disposed) return;
      const color = algoColor(run?.algo ?? "");
      for (const name of CURVES) {
        const chart = chartFor(name);
        const data = store.get(name);
        const steps = data?.step ?? [];
        const x = xValues(steps, axis, store.get(axis)) ?? steps;
        const cols: [number[], (number | null)[], (number | null)[]] = [x, data?.value ?? [], ema(steps, data?.value ?? [], smoothing)];
        if (rebuild) {
          chart.setSpec(
            {
              title: METRIC_LABELS[name] ?? name,
              xLabel: X_AXES[axis],
              series: [
                { label: "per episode", color: withAlpha(color, 0.3), width: 1 },
                { label: `EMA ${smoothing.toFixed(2)}`, color, width: 2 },
              ],
              height: 190,
              legend: false,
              yRange: RATES.includes(name) ? [0, 1] : undefined,
            },
            cols,
          );
        } else {
          chart.setData(cols);
        }
      }
      clear(
        curveLegend,
        h("li", {}, h("span", { class: "swatch", style: `--c: ${withAlpha(color, 0.35)}` }), "each episode"),
        h("li", {}, h("span", { class: "swatch", style: `--c: ${color}` }), `EMA, weight ${smoothing.toFixed(2)} (${run?.algo ?? ""})`),
      );
      const n = store.get("reward")?.step.length ?? 0;
      pointsInfo.textContent = `${n} points`;
      pointsInfo.dataset.points = String(n);
      updateHeadline();
    });
  }

  function onMessages(messages: LiveMessage[], receivedAt: number): void {
    if (!ready) {
      buffered.push(...messages);
      return;
    }
    let resync = false;
    let grew = false;
    for (const m of messages) {
      if (m.dropped) resync = true;
      if (m.type === "points" && m.run_id === runId) {
        if (store.append(m.points)) grew = true;
        const last = m.points[m.points.length - 1];
        if (last) awaiting.push({ receivedAt, step: last.step });
        if (run && m.episodes_done > run.episodes_done) showRun({ ...run, episodes_done: m.episodes_done, progress: Math.min(m.episodes_done / Math.max(run.total_episodes, 1), 1) });
      } else if (m.type === "frames" && m.run_id === runId) {
        player?.live(m.episode, framesOf(m.frames));
      } else if (m.type === "status" && m.run.id === runId) {
        const ended = !ACTIVE.includes(m.run.status);
        showRun(m.run);
        if (ended) void refreshRun();
      }
    }
    if (resync || store.size > 4 * MAX_POINTS) void loadSeries();
    else if (grew) updateCharts();
  }

  async function exportFile(kind: "csv" | "json"): Promise<void> {
    try {
      const blob = await api.blob(`/api/runs/${runId}/metrics.${kind}`);
      download(`run-${runId}-metrics.${kind}`, blob);
    } catch (error) {
      toast(`Export failed: ${error instanceof Error ? error.message : String(error)}`, "error");
    }
  }

  const el = h(
    "section",
    { class: "page run-page", "data-run": runId },
    h("div", { class: "row head" }, title, badges, h("span", { class: "spacer" }), actions),
    progress,
    h(
      "div",
      { class: "run-grid" },
      h("section", { class: "panel", "aria-label": "Battlefield" }, h("h2", {}, "Battlefield"), fieldBox),
      h(
        "section",
        { class: "panel curves", "aria-label": "Curves" },
        h("div", { class: "row" }, h("h2", {}, "Curves"), h("span", { class: "spacer" }), controls),
        curveLegend,
        chartGrid,
      ),
    ),
    h("section", { class: "panel" }, h("h2", {}, "Latest episode"), headline),
    h(
      "div",
      { class: "two-col" },
      h("section", { class: "panel" }, h("h2", {}, "Events"), h("table", { class: "events" }, h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "at"), h("th", { scope: "col" }, "transition"), h("th", { scope: "col", class: "num" }, "attempt"), h("th", { scope: "col" }, "reason"))), events)),
      h("section", { class: "panel" }, h("h2", {}, "Resolved config"), h("p", { class: "muted" }, "Fields this run set are marked •; the rest are defaults."), configBox),
    ),
  );

  void refreshRun().then(() => {
    if (disposed || !run) return;
    for (const name of CURVES) chartFor(name);
    live = new LiveStream(`/api/runs/${runId}/live`, ctx.auth.token, {
      hello: (hello) => {
        if (hello.run) showRun(hello.run);
        void loadSeries();
        void loadTrajectories();
      },
      messages: onMessages,
      state: (state, detail) => ctx.connection(state, detail),
    });
  });

  // The run's detail again every 10 s: a viewer started (or stopped) meanwhile shows up.
  const detailPoll = window.setInterval(() => void refreshRun(), 10_000);

  return {
    title: `run #${runId}`,
    el,
    dispose() {
      disposed = true;
      window.clearInterval(detailPoll);
      live?.close();
      player?.dispose();
      for (const chart of charts.values()) chart.destroy();
    },
  };
}
