/**
 * Share links of an experiment: create one (a read-only token in a /s/<token> URL), copy it,
 * open it, revoke it. The server lists every link of the experiment, so a link made in any
 * browser can be revoked from any other; it keeps only the tokens' hashes, though, so a
 * link's URL is shown only where it was made, remembered there in localStorage.
 */

import { type ExperimentOut, type ShareLinkOut, api } from "../api/client.ts";
import { clear, confirmDialog, fmtAgo, h, toast } from "../ui/dom.ts";

interface Kept {
  id: number;
  token: string;
  url: string;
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
    return Array.isArray(raw) ? raw.filter((k): k is Kept => typeof k?.id === "number" && typeof k?.url === "string") : [];
  } catch {
    return [];
  }
}

function writeKept(experimentId: number, links: Kept[]): void {
  try {
    localStorage.setItem(key(experimentId), JSON.stringify(links));
  } catch {
    // not kept: the link still works and is listed, only its URL is not shown here again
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
  const inactive = h("p", { class: "muted share-inactive" });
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
      inactive,
    ),
  );

  function row(link: ShareLinkOut, kept: Kept | undefined): HTMLElement {
    const when = [` made ${fmtAgo(link.created_at)}`, link.expires_at ? `, expires ${new Date(link.expires_at * 1000).toLocaleString()}` : ", until revoked"];
    const revokeButton = h("button", { type: "button", class: "danger share-revoke", onclick: () => void revoke(link) }, "Revoke");
    if (!kept) {
      return h("li", { "data-share": String(link.id) }, h("span", { class: "share-elsewhere" }, `Link #${link.id}, made in another browser (its URL is shown only there)`), revokeButton, h("span", { class: "muted" }, ...when));
    }
    const input = h("input", { type: "text", readonly: true, value: kept.url, class: "mono share-url", "aria-label": "Share link", onfocus: (e: Event) => (e.target as HTMLInputElement).select() });
    return h(
      "li",
      { "data-share": String(link.id), "data-token": kept.token },
      input,
      h("button", { type: "button", class: "share-copy", onclick: () => void copy(kept.url, input) }, "Copy"),
      h("a", { class: "button", href: kept.url, target: "_blank", rel: "noopener" }, "Open"),
      revokeButton,
      h("span", { class: "muted" }, ...when),
    );
  }

  async function render(): Promise<number> {
    let links: ShareLinkOut[];
    try {
      links = (await api.get("/api/experiments/{experiment_id}/shares", { path: { experiment_id: experiment.id } })).items;
    } catch (error) {
      clear(list, h("li", { class: "muted" }, `Could not list the share links: ${error instanceof Error ? error.message : String(error)}`));
      return 0;
    }
    const kept = new Map(readKept(experiment.id).map((k) => [k.id, k]));
    const active = links.filter((link) => link.active);
    // Forget the URLs of links that were revoked or expired, wherever that happened.
    writeKept(experiment.id, [...kept.values()].filter((k) => active.some((link) => link.id === k.id)));
    clear(list, ...active.map((link) => row(link, kept.get(link.id))));
    const gone = links.length - active.length;
    inactive.textContent = gone ? `${gone} revoked or expired link${gone === 1 ? "" : "s"} not shown.` : "";
    return active.length;
  }

  async function revoke(link: ShareLinkOut): Promise<void> {
    if (!(await confirmDialog("Revoke this link? Anyone who has it loses access at once.", "Revoke link"))) return;
    try {
      await api.delete("/api/experiments/{experiment_id}/shares/{share_id}", { path: { experiment_id: experiment.id, share_id: link.id } });
      toast("Link revoked");
    } catch (error) {
      const status = (error as { status?: number }).status;
      if (status !== 404) {
        toast(`Revoke failed: ${error instanceof Error ? error.message : String(error)}`, "error");
        return;
      }
    }
    await render();
  }

  create.addEventListener("click", async () => {
    create.disabled = true;
    try {
      const out = await api.post("/api/experiments/{experiment_id}/share", {
        path: { experiment_id: experiment.id },
        body: { expires_in_s: expiry.value ? Number(expiry.value) : null },
      });
      writeKept(experiment.id, [{ id: out.id, token: out.token, url: out.url }, ...readKept(experiment.id)]);
      await render();
      list.querySelector<HTMLInputElement>("input")?.focus();
      toast("Share link created");
    } catch (error) {
      toast(`Could not create a link: ${error instanceof Error ? error.message : String(error)}`, "error");
    } finally {
      create.disabled = false;
    }
  });
  void render().then((active) => {
    if (active) panel.open = true;
  });
  return panel;
}
