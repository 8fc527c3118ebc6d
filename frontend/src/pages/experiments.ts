/** Experiments: each with its runs' states, linking to its comparison. */

import { type ExperimentOut, api } from "../api/client.ts";
import type { Context, Page } from "../context.ts";
import { groupByAlgo } from "../data/transforms.ts";
import { clear, fmtAgo, h } from "../ui/dom.ts";
import { algoBadge } from "../ui/status.ts";

export function experimentsPage(ctx: Context): Page {
  const body = h("div", {}, h("p", { class: "muted" }, "Loading experiments…"));
  const el = h(
    "section",
    { class: "page" },
    h("div", { class: "row head" }, h("h1", {}, "Experiments"), h("span", { class: "spacer" }), ctx.who.can_write ? h("a", { class: "button primary", href: ctx.href("/launch"), "data-link": true }, "New comparison…") : null),
    body,
  );

  function row(e: ExperimentOut): HTMLElement {
    const counts = new Map<string, number>();
    for (const r of e.runs) counts.set(r.status, (counts.get(r.status) ?? 0) + 1);
    const done = e.runs.reduce((a, r) => a + r.episodes_done, 0);
    const total = e.runs.reduce((a, r) => a + r.total_episodes, 0);
    const pct = total ? Math.round((100 * done) / total) : 0;
    return h(
      "tr",
      {},
      h("td", {}, h("a", { href: ctx.href(`/experiments/${e.id}`), "data-link": true }, e.name)),
      h("td", {}, e.scenario),
      h("td", {}, ...groupByAlgo(e.runs).flatMap((g) => [algoBadge(g.algo), ` × ${g.runs.length} `])),
      h("td", {}, [...counts.entries()].map(([s, n]) => `${n} ${s}`).join(", ")),
      h("td", {}, h("span", { class: "progress", role: "progressbar", "aria-valuenow": pct, "aria-valuemin": 0, "aria-valuemax": 100, "aria-label": `Progress of ${e.name}` }, h("span", { style: `width:${pct}%` })), ` ${pct} %`),
      h("td", {}, fmtAgo(e.created_at)),
    );
  }

  void api
    .get("/api/experiments", { query: { limit: 200 } })
    .then((page) => {
      if (!page.items.length) {
        clear(body, h("div", { class: "empty" }, h("h2", {}, "No experiments yet"), ctx.who.can_write ? h("a", { class: "button primary", href: ctx.href("/launch"), "data-link": true }, "Launch MADDPG vs CMD-MADDPG") : ""));
        return;
      }
      clear(
        body,
        h(
          "div",
          { class: "table-wrap" },
          h(
            "table",
            { class: "runs" },
            h("thead", {}, h("tr", {}, ...["Name", "Scenario", "Runs", "States", "Progress", "Created"].map((t) => h("th", { scope: "col" }, t)))),
            h("tbody", {}, ...page.items.map(row)),
          ),
        ),
      );
    })
    .catch((error: unknown) => {
      clear(body, h("div", { class: "empty error", role: "alert" }, h("h2", {}, "Could not load the experiments"), h("p", {}, String(error))));
    });
  return { title: "experiments", el };
}
