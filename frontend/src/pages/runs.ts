/**
 * The runs list: status, algorithm, scenario, seed, progress and headline metrics of each run;
 * filters (kept in the URL), sorting, selection for a comparison, cancel and retry.
 *
 * The rows are written as one HTML string (a 1,000-row table renders in tens of
 * milliseconds) and their buttons handled by delegation. The list refreshes every few seconds
 * while the tab is visible, redrawing only when a run changed.
 */

import { type ExperimentOut, type RunOut, type RunPage, type RunStatus, api } from "../api/client.ts";
import type { Context, Page } from "../context.ts";
import { type RunAction, runAction } from "../ui/actions.ts";
import { clear, fmt, fmtAgo, fmtTime, h, select } from "../ui/dom.ts";
import { ACTIVE, RETRYABLE, algoHtml, escapeHtml, statusHtml } from "../ui/status.ts";

const REFRESH_MS = 3000;
const ROW_PX = 37; // every row's height (style.css: .runs-page table.runs tbody tr)
const WINDOWED_ABOVE = 150; // longer lists keep only the rows near the view in the DOM
const WINDOW_MARGIN = 30;
const STATUSES: RunStatus[] = ["queued", "running", "succeeded", "failed", "cancelled"];
const PAGE_SIZES = ["50", "250", "1000"];

type SortKey = "id" | "status" | "algo" | "scenario" | "seed" | "experiment" | "progress" | "reward" | "capture_rate" | "tec" | "created";

const COLUMNS: [SortKey, string, boolean][] = [
  ["id", "Run", false],
  ["status", "Status", false],
  ["algo", "Algorithm", false],
  ["scenario", "Scenario", false],
  ["seed", "Seed", true],
  ["experiment", "Experiment", false],
  ["progress", "Progress", false],
  ["reward", "Reward", true],
  ["capture_rate", "Capture rate", true],
  ["tec", "TEC", true],
  ["created", "Created", false],
];

function latest(run: RunOut, name: string): number | null {
  const v = run.latest[name];
  return typeof v === "number" && Number.isFinite(v) ? v : null;
}

function sortValue(run: RunOut, key: SortKey): number | string {
  switch (key) {
    case "id":
      return run.id;
    case "status":
      return STATUSES.indexOf(run.status);
    case "algo":
      return run.algo;
    case "scenario":
      return run.scenario;
    case "seed":
      return run.seed;
    case "experiment":
      return run.experiment_id ?? -1;
    case "progress":
      return run.progress;
    case "created":
      return run.created_at;
    default:
      return latest(run, key) ?? -Infinity;
  }
}

export function runsPage(ctx: Context, _params: Record<string, string>, query: URLSearchParams): Page {
  const canWrite = ctx.who.can_write;
  const filters = {
    status: query.get("status") ?? "",
    algo: query.get("algo") ?? "",
    scenario: query.get("scenario") ?? "",
    experiment: query.get("experiment") ?? "",
    per: PAGE_SIZES.includes(query.get("per") ?? "") ? (query.get("per") as string) : "250",
    offset: Math.max(Number(query.get("offset") ?? 0) || 0, 0),
  };
  let sort: SortKey = (query.get("sort")?.replace(/^-/, "") as SortKey) || "created";
  let descending = query.get("sort") ? query.get("sort")?.startsWith("-") ?? false : true;
  let page: RunPage | null = null;
  let sorted: RunOut[] = [];
  let shown: [number, number] = [-1, -1];
  let signature = "";
  let timer = 0;
  let disposed = false;
  const selected = new Set<number>();
  const experiments = new Map<number, ExperimentOut>();

  const status = h("p", { class: "muted", role: "status", "aria-live": "polite" });
  const tbody = h("tbody");
  const headRow = h("tr");
  const table = h("table", { class: "runs", "aria-label": "Runs" }, h("thead", {}, headRow), tbody);
  const compareButton = h("button", { type: "button", class: "primary", disabled: true, onclick: () => compare() }, "Compare selected");
  const clearButton = h("button", { type: "button", disabled: true, onclick: () => { selected.clear(); render(true); } }, "Clear selection");
  const pager = h("div", { class: "row pager" });
  const body = h("div", { class: "table-wrap" }, table);
  const experimentFilter = h("span");

  function saveQuery(): void {
    const q = new URLSearchParams();
    for (const key of ["status", "algo", "scenario", "experiment"] as const) if (filters[key]) q.set(key, filters[key]);
    if (filters.per !== "250") q.set("per", filters.per);
    if (filters.offset) q.set("offset", String(filters.offset));
    if (sort !== "created" || !descending) q.set("sort", `${descending ? "-" : ""}${sort}`);
    ctx.setQuery(q);
  }

  function setFilter(key: "status" | "algo" | "scenario" | "experiment" | "per", value: string): void {
    filters[key] = value;
    filters.offset = 0;
    saveQuery();
    void load(true);
  }

  function header(): void {
    const cells: HTMLElement[] = [];
    const all = h("input", {
      type: "checkbox",
      "aria-label": "Select every run on this page",
      onchange: (e: Event) => {
        const on = (e.target as HTMLInputElement).checked;
        for (const run of page?.items ?? []) {
          if (on) selected.add(run.id);
          else selected.delete(run.id);
        }
        render(true);
      },
    });
    cells.push(h("th", { scope: "col", class: "select" }, all));
    for (const [key, label, numeric] of COLUMNS) {
      const active = key === sort;
      cells.push(
        h(
          "th",
          { scope: "col", class: numeric ? "num" : "", "aria-sort": active ? (descending ? "descending" : "ascending") : "none" },
          h(
            "button",
            {
              type: "button",
              class: "sort",
              onclick: () => {
                if (sort === key) descending = !descending;
                else [sort, descending] = [key, key === "created" || numeric];
                saveQuery();
                header();
                render(true);
              },
            },
            label,
            h("span", { class: "arrow", "aria-hidden": "true" }, active ? (descending ? " ▼" : " ▲") : ""),
          ),
        ),
      );
    }
    if (canWrite) cells.push(h("th", { scope: "col" }, "Actions"));
    clear(headRow, ...cells);
  }

  function rowHtml(run: RunOut): string {
    const exp = run.experiment_id ? experiments.get(run.experiment_id) : undefined;
    const expCell = run.experiment_id
      ? `<a href="${ctx.href(`/experiments/${run.experiment_id}`)}" data-link>${escapeHtml(exp?.name ?? `#${run.experiment_id}`)}</a>`
      : '<span class="muted">–</span>';
    const pct = Math.round(run.progress * 100);
    let actions = "";
    if (canWrite) {
      const buttons: string[] = [];
      if (ACTIVE.includes(run.status)) buttons.push(`<button type="button" class="small" data-action="cancel" data-id="${run.id}">Cancel</button>`);
      if (RETRYABLE.includes(run.status)) buttons.push(`<button type="button" class="small" data-action="retry" data-id="${run.id}">Retry</button>`);
      if (run.status !== "running") buttons.push(`<button type="button" class="small ghost" data-action="delete" data-id="${run.id}" aria-label="Delete run ${run.id}">Delete</button>`);
      actions = `<td class="actions">${buttons.join("")}</td>`;
    }
    const reason = run.status === "failed" && run.reason ? ` title="${escapeHtml(run.reason)}"` : "";
    return (
      `<tr data-id="${run.id}"${selected.has(run.id) ? ' class="selected"' : ""}>` +
      `<td class="select"><input type="checkbox" data-select="${run.id}" aria-label="Select run ${run.id}"${selected.has(run.id) ? " checked" : ""}></td>` +
      `<td><a href="${ctx.href(`/runs/${run.id}`)}" data-link>#${run.id}</a></td>` +
      `<td${reason}>${statusHtml(run.status)}</td>` +
      `<td>${algoHtml(run.algo)}</td>` +
      `<td>${escapeHtml(run.scenario)}</td>` +
      `<td class="num">${run.seed}</td>` +
      `<td>${expCell}</td>` +
      `<td><span class="progress" role="progressbar" aria-valuenow="${pct}" aria-valuemin="0" aria-valuemax="100" aria-label="Progress of run ${run.id}"><span style="width:${pct}%"></span></span> <span class="muted mono">${run.episodes_done}/${run.total_episodes}</span></td>` +
      `<td class="num mono">${fmt(latest(run, "reward"))}</td>` +
      `<td class="num mono">${fmt(latest(run, "capture_rate"), 3)}</td>` +
      `<td class="num mono">${fmt(latest(run, "tec"))}</td>` +
      `<td title="${fmtTime(run.created_at)}">${fmtAgo(run.created_at)}</td>` +
      actions +
      "</tr>"
    );
  }

  /**
   * The rows in view, and WINDOW_MARGIN more on each side, are in the DOM; spacer rows of the
   * right height stand for the rest, so a 1,000-run page costs the browser a screenful of rows
   * (every row has the same height: see .runs-page in style.css). Scrolling moves the window.
   */
  function drawWindow(): void {
    const n = sorted.length;
    let start = 0;
    let end = n;
    if (n > WINDOWED_ABOVE) {
      const top = table.getBoundingClientRect().top + window.scrollY;
      const first = Math.floor((window.scrollY - top) / ROW_PX);
      start = Math.min(Math.max(first - WINDOW_MARGIN, 0), Math.max(n - 1, 0));
      end = Math.min(n, Math.max(first, 0) + Math.ceil(window.innerHeight / ROW_PX) + WINDOW_MARGIN);
    }
    if (start === shown[0] && end === shown[1]) return;
    shown = [start, end];
    const columns = COLUMNS.length + (canWrite ? 2 : 1);
    const spacer = (rows: number): string =>
      rows > 0 ? `<tr class="spacer" aria-hidden="true"><td colspan="${columns}" style="height:${rows * ROW_PX}px"></td></tr>` : "";
    tbody.innerHTML = spacer(start) + sorted.slice(start, end).map(rowHtml).join("") + spacer(n - end);
    table.dataset.rows = String(n);
  }

  let scrollPending = false;
  const onScroll = (): void => {
    if (scrollPending) return;
    scrollPending = true;
    requestAnimationFrame(() => {
      scrollPending = false;
      if (!disposed && sorted.length > WINDOWED_ABOVE) drawWindow();
    });
  };
  window.addEventListener("scroll", onScroll, { passive: true });
  window.addEventListener("resize", onScroll, { passive: true });

  function render(force = false): void {
    if (!page) return;
    const runs = [...page.items];
    const sign = descending ? -1 : 1;
    runs.sort((a, b) => {
      const x = sortValue(a, sort);
      const y = sortValue(b, sort);
      const c = typeof x === "string" || typeof y === "string" ? String(x).localeCompare(String(y)) : x - y;
      return sign * c || b.id - a.id;
    });
    const sig = runs.map((r) => `${r.id}:${r.updated_at}`).join(",");
    const wrote = force || sig !== signature;
    if (wrote) {
      signature = sig;
      sorted = runs;
      shown = [-1, -1];
      drawWindow();
    }
    const n = selected.size;
    compareButton.disabled = n === 0;
    compareButton.textContent = n ? `Compare selected (${n})` : "Compare selected";
    clearButton.disabled = n === 0;
    const filtered = Boolean(filters.status || filters.algo || filters.scenario || filters.experiment);
    if (page.total === 0) {
      body.replaceChildren(
        h(
          "div",
          { class: "empty" },
          h("h2", {}, filtered ? "No runs match these filters" : "No runs yet"),
          filtered
            ? h("button", { type: "button", onclick: () => { filters.status = filters.algo = filters.scenario = filters.experiment = ""; saveQuery(); void load(true); } }, "Clear the filters")
            : canWrite
              ? h("p", {}, h("a", { href: ctx.href("/launch"), "data-link": true, class: "button primary" }, "Launch a run or a comparison"))
              : h("p", {}, "Nothing has been shared here yet."),
        ),
      );
    } else if (body.firstChild !== table) {
      body.replaceChildren(table);
    }
    const first = page.total ? page.offset + 1 : 0;
    const last = page.offset + page.items.length;
    status.textContent = `${first}–${last} of ${page.total} runs${page.total > page.items.length ? " (sorting applies to this page)" : ""}`;
    const per = Number(filters.per);
    clear(
      pager,
      h("button", { type: "button", disabled: page.offset === 0, onclick: () => { filters.offset = Math.max(page ? page.offset - per : 0, 0); saveQuery(); void load(true); } }, "← Newer"),
      h("button", { type: "button", disabled: last >= page.total, onclick: () => { filters.offset = page ? page.offset + per : 0; saveQuery(); void load(true); } }, "Older →"),
    );
    if (wrote) {
      performance.mark("swarmdeck:runs-rendered");
      window.dispatchEvent(
        new CustomEvent("swarmdeck:runs-rendered", { detail: { rows: runs.length, inDom: shown[1] - shown[0] } }),
      );
    }
  }

  async function load(force = false): Promise<void> {
    window.clearTimeout(timer);
    try {
      const next = await api.get("/api/runs", {
        query: {
          status: (filters.status || undefined) as RunStatus | undefined,
          algo: filters.algo || undefined,
          scenario: filters.scenario || undefined,
          experiment_id: filters.experiment ? Number(filters.experiment) : undefined,
          limit: Number(filters.per),
          offset: filters.offset,
        },
      });
      if (disposed) return;
      page = next;
      for (const id of selected) if (!next.items.some((r) => r.id === id) && force) selected.delete(id);
      render(force);
    } catch (error) {
      if (disposed) return;
      body.replaceChildren(
        h(
          "div",
          { class: "empty error", role: "alert" },
          h("h2", {}, "Could not load the runs"),
          h("p", {}, error instanceof Error ? error.message : String(error)),
          h("button", { type: "button", onclick: () => void load(true) }, "Try again"),
        ),
      );
    }
    if (!disposed) {
      timer = window.setTimeout(function tick() {
        if (document.visibilityState === "visible") void load();
        else timer = window.setTimeout(tick, REFRESH_MS);
      }, REFRESH_MS);
    }
  }

  function compare(): void {
    ctx.navigate(`/compare?runs=${[...selected].sort((a, b) => a - b).join(",")}`);
  }

  tbody.addEventListener("change", (e) => {
    const box = e.target as HTMLInputElement;
    const id = Number(box.dataset.select);
    if (!id) return;
    if (box.checked) selected.add(id);
    else selected.delete(id);
    box.closest("tr")?.classList.toggle("selected", box.checked);
    render();
  });
  tbody.addEventListener("click", (e) => {
    const button = (e.target as Element).closest<HTMLButtonElement>("button[data-action]");
    if (!button) return;
    const run = page?.items.find((r) => r.id === Number(button.dataset.id));
    if (!run) return;
    void runAction(button.dataset.action as RunAction, run).then(async (done) => {
      if (done) await load(true);
    });
  });

  const el = h(
    "section",
    { class: "page runs-page" },
    h("div", { class: "row head" }, h("h1", {}, "Runs"), h("span", { class: "spacer" }), canWrite ? h("a", { class: "button primary", href: ctx.href("/launch"), "data-link": true }, "Launch…") : null),
    h(
      "div",
      { class: "row filters", role: "search", "aria-label": "Filter runs" },
      select("Status", [["", "any"], ...STATUSES.map((s) => [s, s] as const)], filters.status, (v) => setFilter("status", v)),
      select("Algorithm", [["", "any"], ["maddpg", "maddpg"], ["cmd-maddpg", "cmd-maddpg"]], filters.algo, (v) => setFilter("algo", v)),
      select("Scenario", [["", "any"], ...["3a2o", "5a5o", "7a5o", "10a5o"].map((s) => [s, s] as const)], filters.scenario, (v) => setFilter("scenario", v)),
      experimentFilter,
      select("Per page", PAGE_SIZES.map((s) => [s, s] as const), filters.per, (v) => setFilter("per", v)),
    ),
    h("div", { class: "row toolbar" }, compareButton, clearButton, h("span", { class: "spacer" }), status),
    body,
    pager,
  );
  header();
  body.replaceChildren(h("p", { class: "muted" }, "Loading runs…"));
  // Experiment names for the filter and the table. GET /api/experiments carries every run of
  // every experiment, so it waits until the runs are on screen.
  const loadExperiments = (): void => {
    if (ctx.auth.shared) return;
    void api.get("/api/experiments", { query: { limit: 500 } }).then((list) => {
      for (const e of list.items) experiments.set(e.id, e);
      experimentFilter.replaceChildren(
        select(
          "Experiment",
          [["", "any"], ...list.items.map((e) => [String(e.id), `${e.name} (#${e.id})`] as const)],
          filters.experiment,
          (v) => setFilter("experiment", v),
        ),
      );
      if (disposed) return;
      render(true);
    }).catch(() => undefined);
  };
  window.addEventListener("swarmdeck:runs-rendered", () => window.setTimeout(loadExperiments, 0), { once: true });
  void load(true);
  return {
    title: "runs",
    el,
    dispose() {
      disposed = true;
      window.clearTimeout(timer);
      window.removeEventListener("scroll", onScroll);
      window.removeEventListener("resize", onScroll);
    },
  };
}
