/**
 * Share links of an experiment: create one (a read-only token in a /s/<token> URL), copy it,
 * open it, revoke it. The server cannot list an experiment's links (it keeps only their
 * hashes), so the links made from this browser are remembered in localStorage to be revoked.
 */

import { type ExperimentOut, api } from "../api/client.ts";
import { clear, confirmDialog, fmtAgo, h, toast } from "../ui/dom.ts";

interface Kept {
  token: string;
  url: string;
  created: number;
  expires?: number | null;
}

const EXPIRIES: [string, string][] = [
  ["", "until revoked"],
  [String(86400), "for 1 day"],
  [String(7 * 86400), "for 7 days"],
  [String(30 * 86400), "for 30 days"],
];

function key(experimentId: number): string {
  return `swarmdeck.shares.${experimentId}`;
}

function readKept(experimentId: number): Kept[] {
  try {
    const raw = JSON.parse(localStorage.getItem(key(experimentId)) ?? "[]") as unknown;
    return Array.isArray(raw) ? raw.filter((k): k is Kept => typeof k?.token === "string" && typeof k?.url === "string") : [];
  } catch {
    return [];
  }
}

function writeKept(experimentId: number, links: Kept[]): void {
  try {
    localStorage.setItem(key(experimentId), JSON.stringify(links));
  } catch {
    // not kept: the link still works, it just cannot be revoked from here later
  }
}

async function copy(text: string, input: HTMLInputElement): Promise<void> {
  try {
    await navigator.clipboard.writeText(text);
    toast("Link copied");
  } catch {
    input.focus();
    input.select();
    toast("Press Ctrl+C to copy the selected link");
  }
}

export function sharePanel(experiment: ExperimentOut): HTMLElement {
  const list = h("ul", { class: "share-links", "aria-label": "Share links" });
  const create = h("button", { type: "button", class: "primary", id: "share-create" }, "Create share link");
  const expiry = h("select", { id: "share-expiry", "aria-label": "The link works" }, ...EXPIRIES.map(([v, t]) => h("option", { value: v }, t)));
  const panel = h(
    "details",
    { class: "share", id: "share-panel" },
    h("summary", { class: "button" }, "Share…"),
    h(
      "div",
      { class: "share-body" },
      h("p", { class: "muted" }, "A share link opens this comparison read-only: the data, no launch, cancel or share controls. Anyone with the link can read it until you revoke it."),
      h("div", { class: "row" }, create, h("label", { class: "field inline" }, h("span", {}, "works"), expiry)),
      list,
    ),
  );

  function render(): void {
    const links = readKept(experiment.id);
    clear(
      list,
      ...links.map((link) => {
        const input = h("input", { type: "text", readonly: true, value: link.url, class: "mono share-url", "aria-label": "Share link", onfocus: (e: Event) => (e.target as HTMLInputElement).select() });
        return h(
          "li",
          { "data-token": link.token },
          input,
          h("button", { type: "button", class: "share-copy", onclick: () => void copy(link.url, input) }, "Copy"),
          h("a", { class: "button", href: link.url, target: "_blank", rel: "noopener" }, "Open"),
          h("button", { type: "button", class: "danger share-revoke", onclick: () => void revoke(link) }, "Revoke"),
          h("span", { class: "muted" }, ` made ${fmtAgo(link.created)}`, link.expires ? `, expires ${new Date(link.expires * 1000).toLocaleString()}` : ", until revoked"),
        );
      }),
    );
  }

  async function revoke(link: Kept): Promise<void> {
    if (!(await confirmDialog("Revoke this link? Anyone who has it loses access at once.", "Revoke link"))) return;
    try {
      await api.delete("/api/experiments/{experiment_id}/share/{token}", { path: { experiment_id: experiment.id, token: link.token } });
      toast("Link revoked");
    } catch (error) {
      const status = (error as { status?: number }).status;
      if (status !== 404) {
        toast(`Revoke failed: ${error instanceof Error ? error.message : String(error)}`, "error");
        return;
      }
    }
    writeKept(experiment.id, readKept(experiment.id).filter((k) => k.token !== link.token));
    render();
  }

  create.addEventListener("click", async () => {
    create.disabled = true;
    try {
      const out = await api.post("/api/experiments/{experiment_id}/share", {
        path: { experiment_id: experiment.id },
        body: { expires_in_s: expiry.value ? Number(expiry.value) : null },
      });
      writeKept(experiment.id, [{ token: out.token, url: out.url, created: Date.now() / 1000, expires: out.expires_at }, ...readKept(experiment.id)]);
      render();
      list.querySelector<HTMLInputElement>("input")?.focus();
      toast("Share link created");
    } catch (error) {
      toast(`Could not create a link: ${error instanceof Error ? error.message : String(error)}`, "error");
    } finally {
      create.disabled = false;
    }
  });
  render();
  if (readKept(experiment.id).length) panel.open = true;
  return panel;
}
