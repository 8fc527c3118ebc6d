/** Small pieces shared by the pages: status pills, algorithm badges, escaping. */

import type { RunStatus } from "../api/client.ts";
import { algoColor } from "../colors.ts";
import { h } from "./dom.ts";

const STATUS_ICONS: Record<RunStatus, string> = {
  queued: "◷",
  running: "▶",
  succeeded: "✓",
  failed: "✕",
  cancelled: "■",
};

export function statusPill(status: RunStatus): HTMLElement {
  return h("span", { class: `status s-${status}` }, `${STATUS_ICONS[status] ?? ""} ${status}`);
}

export function statusHtml(status: RunStatus): string {
  return `<span class="status s-${status}">${STATUS_ICONS[status] ?? ""} ${status}</span>`;
}

export function algoBadge(algo: string): HTMLElement {
  return h("span", { class: "algo", style: `--c: ${algoColor(algo)}` }, algo);
}

export function algoHtml(algo: string): string {
  return `<span class="algo" style="--c: ${algoColor(algo)}">${escapeHtml(algo)}</span>`;
}

export function escapeHtml(text: string): string {
  return text.replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

export const ACTIVE: readonly RunStatus[] = ["queued", "running"];
export const RETRYABLE: readonly RunStatus[] = ["failed", "cancelled"];
