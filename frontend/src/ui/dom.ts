/** A few DOM helpers: element creation, number formatting, dialogs, toasts, downloads. */

type Child = Node | string | number | null | undefined | false;
type Attrs = Record<string, string | number | boolean | EventListener | null | undefined>;

/**
 * ``h("button", {class: "primary", onclick: go}, "Launch")``. Attributes starting with "on"
 * are listeners; ``true`` sets a boolean attribute, ``false``/null/undefined leave it out.
 */
export function h<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  attrs: Attrs = {},
  ...children: (Child | Child[])[]
): HTMLElementTagNameMap[K] {
  const el = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (name.startsWith("on") && typeof value === "function") {
      el.addEventListener(name.slice(2), value);
    } else if (name === "value" && "value" in el) {
      (el as HTMLInputElement).value = String(value);
    } else {
      el.setAttribute(name, value === true ? "" : String(value));
    }
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : String(child));
  }
  return el;
}

export function clear(el: Element, ...children: (Node | string)[]): void {
  el.replaceChildren(...children);
}

// Intl formatters are costly to create; a 1,000-row table formats thousands of values.
const INTEGER = new Intl.NumberFormat("en-US", { maximumFractionDigits: 0 });
const DATE_TIME = new Intl.DateTimeFormat(undefined, { dateStyle: "short", timeStyle: "medium" });

/** A number the way a table should show it: 4 significant digits, no "-0". */
export function fmt(x: unknown, digits = 4): string {
  if (typeof x !== "number" || !Number.isFinite(x)) return "–";
  if (x === 0) return "0";
  if (Number.isInteger(x) && Math.abs(x) < 1e13) return INTEGER.format(x);
  const abs = Math.abs(x);
  if (abs >= 1e6 || abs < 1e-3) return Number(x.toPrecision(digits)).toExponential();
  return String(Number(x.toPrecision(digits)));
}

export function fmtTime(unixSeconds: number | null | undefined): string {
  if (!unixSeconds) return "–";
  return DATE_TIME.format(new Date(unixSeconds * 1000));
}

export function fmtAgo(unixSeconds: number): string {
  const s = Math.max(0, Date.now() / 1000 - unixSeconds);
  if (s < 60) return `${Math.round(s)} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return `${Math.round(s / 86400)} d ago`;
}

export function fmtDuration(seconds: number | null | undefined): string {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  if (seconds < 60) return `${seconds.toFixed(1)} s`;
  const m = Math.floor(seconds / 60);
  if (m < 60) return `${m} min ${Math.round(seconds % 60)} s`;
  return `${Math.floor(m / 60)} h ${m % 60} min`;
}

/** A modal yes/no question (Esc or the cancel button says no). */
export function confirmDialog(message: string, confirmLabel: string, danger = true): Promise<boolean> {
  return new Promise((resolve) => {
    const yes = h("button", { type: "submit", value: "yes", class: danger ? "danger" : "primary" }, confirmLabel);
    const no = h("button", { type: "submit", value: "no" }, "Keep it");
    const dialog = h(
      "dialog",
      { class: "confirm", "aria-label": "Confirm" },
      h("form", { method: "dialog" }, h("p", {}, message), h("div", { class: "row end" }, no, yes)),
    );
    dialog.addEventListener("close", () => {
      resolve(dialog.returnValue === "yes");
      dialog.remove();
    });
    document.body.append(dialog);
    dialog.showModal();
    no.focus();
  });
}

let toasts: HTMLElement | null = null;

/** A short message in the corner, read out by screen readers. */
export function toast(message: string, kind: "info" | "error" = "info", ms = 4000): void {
  if (!toasts) {
    toasts = h("div", { class: "toasts", role: "status", "aria-live": "polite" });
    document.body.append(toasts);
  }
  const item = h("div", { class: `toast ${kind}` }, message);
  toasts.append(item);
  window.setTimeout(() => item.remove(), ms);
}

export function download(name: string, data: Blob): void {
  const url = URL.createObjectURL(data);
  const a = h("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  window.setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

export function csvCell(v: unknown): string {
  if (v === null || v === undefined) return "";
  const s = String(v);
  return /[",\n]/.test(s) ? `"${s.replaceAll('"', '""')}"` : s;
}

/** A labelled <select> whose value is returned by ``.value``. */
export function select(
  label: string,
  options: readonly (readonly [string, string])[],
  value: string,
  onchange: (value: string) => void,
  id?: string,
): HTMLLabelElement {
  const el = h(
    "select",
    { id, onchange: (e: Event) => onchange((e.target as HTMLSelectElement).value) },
    ...options.map(([v, text]) => h("option", { value: v, selected: v === value }, text)),
  );
  el.value = value;
  return h("label", { class: "field inline" }, h("span", {}, label), el);
}
