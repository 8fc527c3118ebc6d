/**
 * Playback of stored episodes on the battlefield canvas: pick an episode, play, pause, step,
 * scrub, change speed; "follow live" switches to each new episode as the worker stores it.
 * Keyboard on the canvas: space plays/pauses, arrows step, Home/End jump.
 */

import { FIELD_COLORS } from "../colors.ts";
import { h } from "../ui/dom.ts";
import { type Frame, type Geometry, drawField } from "./field.ts";

const FRAMES_PER_SECOND = 10; // at 1x

function cssVar(name: string): string {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

export interface PlayerOptions {
  color: string;
  geometry: Geometry;
  /** Fetch one stored episode's frames. */
  load(episode: number): Promise<Frame[]>;
}

export class Player {
  readonly el: HTMLElement;
  private readonly canvas: HTMLCanvasElement;
  private readonly episodeSelect: HTMLSelectElement;
  private readonly playButton: HTMLButtonElement;
  private readonly scrub: HTMLInputElement;
  private readonly position: HTMLElement;
  private readonly follow: HTMLInputElement;
  private readonly speed: HTMLSelectElement;
  private frames: Frame[] = [];
  private episode: number | null = null;
  private index = 0;
  private playing = false;
  private last = 0;
  private raf = 0;
  private size = 400;
  private readonly resize: ResizeObserver;
  private readonly redraw = (): void => this.draw();

  constructor(private options: PlayerOptions) {
    this.canvas = h("canvas", {
      class: "field",
      tabindex: 0,
      role: "img",
      "aria-label": "Battlefield. Space plays or pauses, arrow keys step through the frames.",
      onkeydown: (e: Event) => this.key(e as KeyboardEvent),
    });
    this.episodeSelect = h("select", {
      "aria-label": "Stored episode",
      onchange: () => void this.open(Number(this.episodeSelect.value)),
    });
    this.playButton = h("button", { type: "button", class: "play", "aria-pressed": "false", onclick: () => this.toggle() }, "Play");
    this.scrub = h("input", {
      type: "range",
      min: 0,
      max: 0,
      value: 0,
      step: 1,
      "aria-label": "Frame",
      oninput: () => this.seek(Number(this.scrub.value)),
    });
    this.position = h("span", { class: "muted mono", "aria-live": "off" }, "–");
    this.speed = h(
      "select",
      { "aria-label": "Playback speed" },
      ...["0.25", "0.5", "1", "2", "4"].map((s) => h("option", { value: s, selected: s === "1" }, `${s}×`)),
    );
    this.speed.value = "1";
    this.follow = h("input", { type: "checkbox", checked: true });
    const stepBack = h("button", { type: "button", "aria-label": "Previous frame", onclick: () => this.step(-1) }, "◀");
    const stepOn = h("button", { type: "button", "aria-label": "Next frame", onclick: () => this.step(1) }, "▶");
    this.el = h(
      "section",
      { class: "player", "aria-label": "Battlefield playback" },
      h("div", { class: "field-box" }, this.canvas),
      h(
        "div",
        { class: "row controls" },
        this.playButton,
        stepBack,
        stepOn,
        this.scrub,
        this.position,
      ),
      h(
        "div",
        { class: "row controls" },
        h("label", { class: "field inline" }, h("span", {}, "Episode"), this.episodeSelect),
        h("label", { class: "field inline" }, h("span", {}, "Speed"), this.speed),
        h("label", { class: "check" }, this.follow, " follow live episodes"),
      ),
      this.legend(),
    );
    this.resize = new ResizeObserver(() => this.fit());
    this.resize.observe(this.canvas.parentElement as HTMLElement);
    window.addEventListener("swarmdeck:theme", this.redraw);
  }

  private legend(): HTMLElement {
    const item = (cls: string, color: string, text: string): HTMLElement =>
      h("li", {}, h("span", { class: `glyph ${cls}`, style: `--c: ${color}` }), text);
    return h(
      "ul",
      { class: "legend field-legend", "aria-label": "Legend" },
      item("dot", this.options.color, "UAV, heading, trail"),
      item("ring", this.options.color, "sensing range"),
      item("dot", FIELD_COLORS.target, "target"),
      item("cross", FIELD_COLORS.target, "fuzzy target position"),
      item("dot", FIELD_COLORS.captured, "captured target"),
      item("dot", FIELD_COLORS.threat, "threat zone"),
      item("dashed", FIELD_COLORS.threat, "early-warning margin"),
    );
  }

  /** The stored episodes offered in the picker (oldest first). */
  setEpisodes(episodes: readonly number[]): void {
    const current = this.episode;
    this.episodeSelect.replaceChildren(
      ...[...episodes].reverse().map((e) => h("option", { value: e, selected: e === current }, `episode ${e}`)),
    );
    if (current !== null) this.episodeSelect.value = String(current);
  }

  /** Show an episode's frames from the start, playing. */
  show(episode: number, frames: Frame[], play = true): void {
    this.episode = episode;
    this.frames = frames;
    this.index = 0;
    this.scrub.max = String(Math.max(frames.length - 1, 0));
    if (![...this.episodeSelect.options].some((o) => o.value === String(episode))) {
      this.episodeSelect.prepend(h("option", { value: episode }, `episode ${episode}`));
    }
    this.episodeSelect.value = String(episode);
    this.el.dataset.episode = String(episode);
    if (play) this.play();
    this.draw();
  }

  /** A new episode streamed live: shown at once when following. */
  live(episode: number, frames: Frame[]): void {
    if (![...this.episodeSelect.options].some((o) => o.value === String(episode))) {
      this.episodeSelect.prepend(h("option", { value: episode }, `episode ${episode}`));
    }
    if (this.follow.checked || this.episode === null) this.show(episode, frames);
    else this.episodeSelect.value = String(this.episode);
  }

  private async open(episode: number): Promise<void> {
    this.follow.checked = false;
    try {
      this.show(episode, await this.options.load(episode));
    } catch {
      this.position.textContent = `episode ${episode} could not be loaded`;
    }
  }

  setColor(color: string, geometry: Geometry): void {
    this.options = { ...this.options, color, geometry };
    this.draw();
  }

  toggle(): void {
    if (this.playing) this.pause();
    else this.play();
  }

  play(): void {
    if (!this.frames.length) return;
    if (this.index >= this.frames.length - 1) this.index = 0;
    this.playing = true;
    this.playButton.textContent = "Pause";
    this.playButton.setAttribute("aria-pressed", "true");
    this.last = performance.now();
    cancelAnimationFrame(this.raf);
    this.raf = requestAnimationFrame((t) => this.tick(t));
  }

  pause(): void {
    this.playing = false;
    this.playButton.textContent = "Play";
    this.playButton.setAttribute("aria-pressed", "false");
    cancelAnimationFrame(this.raf);
  }

  private tick(now: number): void {
    if (!this.playing) return;
    const elapsed = (now - this.last) / 1000;
    const advance = elapsed * FRAMES_PER_SECOND * Number(this.speed.value);
    if (advance >= 1) {
      this.last = now;
      this.index += Math.floor(advance);
      if (this.index >= this.frames.length) this.index = 0; // loop
      this.draw();
    }
    this.raf = requestAnimationFrame((t) => this.tick(t));
  }

  private seek(index: number): void {
    this.pause();
    this.index = Math.min(Math.max(index, 0), Math.max(this.frames.length - 1, 0));
    this.draw();
  }

  private step(delta: number): void {
    this.seek(this.index + delta);
  }

  private key(e: KeyboardEvent): void {
    const actions: Record<string, () => void> = {
      " ": () => this.toggle(),
      ArrowLeft: () => this.step(-1),
      ArrowRight: () => this.step(1),
      Home: () => this.seek(0),
      End: () => this.seek(this.frames.length - 1),
    };
    const action = actions[e.key];
    if (action) {
      e.preventDefault();
      action();
    }
  }

  private fit(): void {
    const box = this.canvas.parentElement as HTMLElement;
    const size = Math.max(Math.min(box.clientWidth, 640), 200);
    const dpr = window.devicePixelRatio || 1;
    this.size = size;
    this.canvas.style.width = `${size}px`;
    this.canvas.style.height = `${size}px`;
    this.canvas.width = Math.round(size * dpr);
    this.canvas.height = Math.round(size * dpr);
    this.draw();
  }

  draw(): void {
    const ctx = this.canvas.getContext("2d");
    if (!ctx) return;
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    drawField(ctx, this.size, this.frames, this.index, this.options.geometry, this.options.color, {
      background: cssVar("--field-bg") || "#fff",
      grid: cssVar("--grid") || "#ddd",
      text: cssVar("--fg-muted") || "#555",
    });
    const n = this.frames.length;
    this.scrub.value = String(this.index);
    this.position.textContent = n ? `frame ${this.index + 1} / ${n}` : "no frames";
    this.el.dataset.frame = String(this.index);
  }

  dispose(): void {
    this.pause();
    this.resize.disconnect();
    window.removeEventListener("swarmdeck:theme", this.redraw);
  }
}
