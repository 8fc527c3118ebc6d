/**
 * A uPlot chart that follows the theme, resizes with its box, coalesces redraws into one per
 * animation frame, and pans and zooms by mouse and keyboard:
 * wheel (or +/-) zooms the x axis about the cursor, drag (or arrow keys) pans, double-click
 * (or 0) resets. Series and x data are aligned arrays (uPlot's AlignedData).
 */

import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";

import { h } from "../ui/dom.ts";

export interface SeriesSpec {
  label: string;
  color: string;
  width?: number;
  dash?: number[];
  /** Hidden from the legend (the edges of a band). */
  legend?: boolean;
  /** Line drawn at all (band edges are not). */
  line?: boolean;
}

export interface BandSpec {
  /** Indices into ``series`` (1-based, as uPlot counts, x being 0). */
  hi: number;
  lo: number;
  fill: string;
}

export interface ChartSpec {
  title: string;
  xLabel: string;
  yLabel?: string;
  series: SeriesSpec[];
  bands?: BandSpec[];
  height?: number;
  legend?: boolean;
  /** The y range always shown (a rate's [0, 1]); the data widen it when they go beyond. */
  yRange?: [number, number];
}

function yRange(min: number | null, max: number | null, fixed?: [number, number]): uPlot.Range.MinMax {
  if (min === null || max === null || !Number.isFinite(min) || !Number.isFinite(max)) return fixed ?? [0, 1];
  if (fixed) return [Math.min(fixed[0], min), Math.max(fixed[1], max)];
  if (min === max) {
    const pad = Math.abs(min) * 0.1 || 1;
    return [min - pad, max + pad];
  }
  return uPlot.rangeNum(min, max, 0.05, true);
}

type Data = uPlot.AlignedData;

function css(name: string): string {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || "#888";
}

/** Chart-level events for the benchmarks and tests: ``draw`` after every redraw. */
export type DrawListener = (at: number) => void;

export class Chart {
  readonly el: HTMLElement;
  private readonly box: HTMLElement;
  private plot: uPlot | null = null;
  private data: Data = [[]];
  private view: [number, number] | null = null;
  private pending = false;
  private resetOnNext = false;
  private readonly listeners = new Set<DrawListener>();
  private nextScale: { min: number; max: number } | null = null;
  private readonly resize: ResizeObserver;
  private readonly onTheme = (): void => this.build();

  constructor(private spec: ChartSpec) {
    this.box = h("div", {
      class: "chart-box",
      tabindex: 0,
      role: "img",
      "aria-label": `${spec.title}: chart. Keys: + and - zoom, arrows pan, 0 resets.`,
      onkeydown: (e: Event) => this.key(e as KeyboardEvent),
    });
    this.el = h("figure", { class: "chart" }, h("figcaption", {}, spec.title), this.box);
    this.resize = new ResizeObserver(() => this.fit());
    this.resize.observe(this.box);
    window.addEventListener("swarmdeck:theme", this.onTheme);
  }

  /** Change the series (a rebuild) and data. */
  setSpec(spec: ChartSpec, data: Data): void {
    this.spec = spec;
    this.data = data;
    this.build();
  }

  /** New data; the user's zoom stays unless ``resetZoom``. Drawn at the next frame. */
  setData(data: Data, resetZoom = false): void {
    this.data = data;
    if (resetZoom) this.view = null;
    this.resetOnNext = true;
    this.schedule();
  }

  onDraw(listener: DrawListener): () => void {
    this.listeners.add(listener);
    return () => this.listeners.delete(listener);
  }

  /** The plot's canvas (for PNG export), or null before the first draw. */
  get canvas(): HTMLCanvasElement | null {
    return this.plot?.ctx.canvas ?? null;
  }

  get uplot(): uPlot | null {
    return this.plot;
  }

  destroy(): void {
    this.resize.disconnect();
    window.removeEventListener("swarmdeck:theme", this.onTheme);
    this.plot?.destroy();
    this.plot = null;
  }

  private schedule(): void {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      if (!this.plot) this.build();
      else if (this.resetOnNext) this.apply();
      this.resetOnNext = false;
    });
  }

  private apply(): void {
    const plot = this.plot;
    if (!plot) return;
    const view = this.view; // setData re-ranges x, which the setScale hook would take as a reset
    plot.batch(() => {
      plot.setData(this.data, true);
      if (view) plot.setScale("x", { min: view[0], max: view[1] });
    });
    this.view = view;
  }

  private extent(): [number, number] | null {
    const xs = this.data[0] as ArrayLike<number>;
    if (!xs.length) return null;
    return [xs[0] as number, xs[xs.length - 1] as number];
  }

  private build(): void {
    this.plot?.destroy();
    const text = css("--fg-muted");
    const grid = css("--grid");
    const width = Math.max(this.box.clientWidth, 200);
    const axis = (label: string | undefined): uPlot.Axis => ({
      stroke: text,
      grid: { stroke: grid, width: 1 },
      ticks: { stroke: grid, width: 1 },
      label,
      labelSize: label ? 20 : 0,
      font: "12px system-ui, sans-serif",
      labelFont: "12px system-ui, sans-serif",
    });
    const opts: uPlot.Options = {
      width,
      height: this.spec.height ?? 220,
      scales: { x: { time: false }, y: { range: (_u, min, max) => yRange(min, max, this.spec.yRange) } },
      axes: [axis(this.spec.xLabel), axis(this.spec.yLabel)],
      legend: { show: this.spec.legend ?? true, live: true },
      cursor: { drag: { x: false, y: false }, points: { size: 6 } },
      series: [
        { label: this.spec.xLabel },
        ...this.spec.series.map(
          (s): uPlot.Series => ({
            label: s.label,
            stroke: s.line === false ? "transparent" : s.color,
            width: s.line === false ? 0 : (s.width ?? 1.5),
            dash: s.dash,
            spanGaps: true,
            points: { show: false },
          }),
        ),
      ],
      bands: (this.spec.bands ?? []).map((b) => ({ series: [b.hi, b.lo], fill: b.fill })),
      hooks: {
        draw: [
          () => {
            const at = performance.now();
            for (const listener of this.listeners) listener(at);
          },
        ],
        setScale: [
          (u, key) => {
            if (key !== "x") return;
            const full = this.extent();
            const { min, max } = u.scales.x ?? {};
            if (full && min !== undefined && max !== undefined && min !== null && max !== null) {
              this.view = min <= full[0] && max >= full[1] ? null : [min, max];
            }
          },
        ],
      },
    };
    const view = this.view;
    this.plot = new uPlot(opts, this.data, this.box);
    this.view = view;
    this.spec.series.forEach((s, i) => {
      if (s.legend === false) {
        const row = this.plot?.root.querySelectorAll<HTMLElement>(".u-legend .u-series")[i + 1];
        if (row) row.style.display = "none";
      }
    });
    if (this.view) this.plot.setScale("x", { min: this.view[0], max: this.view[1] });
    this.interactions(this.plot);
  }

  private fit(): void {
    if (!this.plot) return;
    const width = Math.max(this.box.clientWidth, 200);
    if (Math.abs(width - this.plot.width) > 1) {
      this.plot.setSize({ width, height: this.spec.height ?? 220 });
    }
  }

  /** Set the x range at the next frame: a burst of wheel or mouse events draws once. */
  private scaleTo(min: number, max: number): void {
    const first = this.nextScale === null;
    this.nextScale = { min, max };
    this.view = [min, max];
    if (!first) return;
    requestAnimationFrame(() => {
      const next = this.nextScale;
      this.nextScale = null;
      if (next) this.plot?.setScale("x", next);
    });
  }

  /** Zoom the x axis by ``factor`` (< 1 zooms in) about the value ``at``. */
  zoom(factor: number, at?: number): void {
    const plot = this.plot;
    const full = this.extent();
    if (!plot || !full) return;
    const [lo, hi] = this.nextScale ? [this.nextScale.min, this.nextScale.max] : (this.view ?? full);
    const centre = at ?? (lo + hi) / 2;
    const span = Math.max((hi - lo) * factor, (full[1] - full[0]) * 1e-4, 1e-9);
    const share = hi > lo ? (centre - lo) / (hi - lo) : 0.5;
    let min = centre - span * share;
    let max = min + span;
    if (span >= full[1] - full[0]) [min, max] = full;
    else if (min < full[0]) [min, max] = [full[0], full[0] + span];
    else if (max > full[1]) [min, max] = [full[1] - span, full[1]];
    this.scaleTo(min, max);
  }

  /** Pan by a fraction of the visible span (negative: left). */
  pan(fraction: number): void {
    const full = this.extent();
    if (!this.plot || !full || !this.view) return;
    const [lo, hi] = this.view;
    const shift = (hi - lo) * fraction;
    const min = Math.min(Math.max(lo + shift, full[0]), full[1] - (hi - lo));
    this.scaleTo(min, min + (hi - lo));
  }

  resetZoom(): void {
    const full = this.extent();
    this.view = null;
    if (full) this.plot?.setScale("x", { min: full[0], max: full[1] });
  }

  private key(e: KeyboardEvent): void {
    const actions: Record<string, () => void> = {
      "+": () => this.zoom(0.7),
      "=": () => this.zoom(0.7),
      "-": () => this.zoom(1 / 0.7),
      ArrowLeft: () => this.pan(-0.1),
      ArrowRight: () => this.pan(0.1),
      "0": () => this.resetZoom(),
      Home: () => this.resetZoom(),
    };
    const action = actions[e.key];
    if (action) {
      e.preventDefault();
      action();
    }
  }

  private interactions(plot: uPlot): void {
    const over = plot.over;
    over.addEventListener(
      "wheel",
      (e: WheelEvent) => {
        e.preventDefault();
        const rect = over.getBoundingClientRect();
        const at = plot.posToVal(e.clientX - rect.left, "x");
        this.zoom(e.deltaY < 0 ? 0.8 : 1.25, at);
      },
      { passive: false },
    );
    over.addEventListener("dblclick", () => this.resetZoom());
    over.addEventListener("mousedown", (e: MouseEvent) => {
      if (e.button !== 0 || !this.view) return;
      const startX = e.clientX;
      const [lo, hi] = this.view;
      const perPx = (hi - lo) / Math.max(plot.bbox.width / devicePixelRatio, 1);
      const move = (ev: MouseEvent): void => {
        const full = this.extent();
        if (!full) return;
        const shift = -(ev.clientX - startX) * perPx;
        const min = Math.min(Math.max(lo + shift, full[0]), full[1] - (hi - lo));
        this.scaleTo(min, min + (hi - lo));
      };
      const up = (): void => {
        window.removeEventListener("mousemove", move);
        window.removeEventListener("mouseup", up);
      };
      window.addEventListener("mousemove", move);
      window.addEventListener("mouseup", up);
    });
  }
}
