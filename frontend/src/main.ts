/**
 * The dashboard's entry: find the token, ask the server what it may do, then route.
 *
 * Pages (under "/s/<token>" on a share link, which opens its experiment's comparison):
 *   /                 runs list          /runs/:id         one run, live
 *   /launch           launch form        /experiments      experiments
 *   /experiments/:id  comparison, share  /compare?runs=..  comparison of chosen runs
 */

import "./style.css";

import { ApiError, api, session, type WhoAmI } from "./api/client.ts";
import { type Auth, forgetToken, initAuth, saveToken } from "./auth.ts";
import type { Context, Page, PageFactory } from "./context.ts";
import type { ConfigSchema } from "./form/validate.ts";
import type { ConnectionState } from "./live.ts";
import { comparePage } from "./pages/compare.ts";
import { experimentsPage } from "./pages/experiments.ts";
import { launchPage } from "./pages/launch.ts";
import { runPage } from "./pages/run.ts";
import { runsPage } from "./pages/runs.ts";
import { applyTheme, setTheme, themeChoice } from "./theme.ts";
import { h } from "./ui/dom.ts";

applyTheme();

const ROUTES: [RegExp, PageFactory, "user" | "any"][] = [
  [/^\/$/, runsPage, "any"],
  [/^\/runs\/(?<id>\d+)$/, runPage, "any"],
  [/^\/launch$/, launchPage, "user"],
  [/^\/experiments$/, experimentsPage, "any"],
  [/^\/experiments\/(?<id>\d+)$/, comparePage, "any"],
  [/^\/compare$/, comparePage, "any"],
];

const root = document.getElementById("app") as HTMLElement;
let current: Page | null = null;
let schemaPromise: Promise<ConfigSchema> | null = null;

const connection = h("span", { class: "conn", role: "status", "aria-live": "polite", hidden: true });

function signIn(message: string): void {
  document.title = "swarmdeck — sign in";
  const input = h("input", { type: "password", id: "token", autocomplete: "off", required: true, "aria-describedby": "token-help" });
  const form = h(
    "form",
    {
      class: "panel signin",
      onsubmit: (e: Event) => {
        e.preventDefault();
        saveToken(input.value.trim());
        location.replace("/");
      },
    },
    h("h1", {}, "swarmdeck"),
    h("p", { class: "error", role: "alert" }, message),
    h("label", { for: "token" }, "API token"),
    input,
    h("p", { id: "token-help", class: "muted" }, "swarmdeck serve prints a link with the token; opening it signs you in. The token is also in data/tokens.json."),
    h("button", { class: "primary", type: "submit" }, "Sign in"),
  );
  root.replaceChildren(h("main", { id: "main" }, form));
  input.focus();
}

function header(ctx: Context): HTMLElement {
  const link = (path: string, text: string): HTMLAnchorElement =>
    h("a", { href: ctx.href(path), "data-link": true, "data-nav": path }, text);
  const themeButton = h("button", { type: "button", class: "ghost", id: "theme", "aria-label": "Theme" });
  const labels = { auto: "◐ auto", light: "☀ light", dark: "☾ dark" } as const;
  const showTheme = (): void => {
    themeButton.textContent = labels[themeChoice()];
    themeButton.title = `Theme: ${themeChoice()} (click to change)`;
  };
  themeButton.addEventListener("click", () => {
    const order = ["auto", "light", "dark"] as const;
    setTheme(order[(order.indexOf(themeChoice()) + 1) % order.length] ?? "auto");
    showTheme();
  });
  showTheme();
  const nav = ctx.auth.shared
    ? [link("/", "Comparison"), link("/runs", "Runs")]
    : [link("/", "Runs"), link("/experiments", "Experiments"), link("/launch", "Launch")];
  return h(
    "header",
    { class: "top" },
    h("a", { class: "skip", href: "#main" }, "Skip to content"),
    h("a", { class: "brand", href: ctx.href("/"), "data-link": true }, "swarmdeck"),
    h("nav", { "aria-label": "Main" }, ...nav),
    ctx.auth.shared ? h("span", { class: "badge readonly", title: "Opened through a share link" }, "shared · read-only") : null,
    h("span", { class: "spacer" }),
    connection,
    themeButton,
  );
}

function route(ctx: Context): void {
  const path = location.pathname.slice(ctx.auth.base.length) || "/";
  const query = new URLSearchParams(location.search);
  current?.dispose?.();
  current = null;
  ctx.connection(null);
  const main = document.getElementById("main") as HTMLElement;
  let factory: PageFactory | null = null;
  let params: Record<string, string> = {};
  // On a share link the home page is the shared experiment's comparison, and "/runs" its runs.
  if (ctx.auth.shared && path === "/") {
    factory = comparePage;
    params = { id: String(ctx.who.experiment_id ?? "") };
  } else if (ctx.auth.shared && path === "/runs") {
    factory = runsPage;
  } else {
    for (const [pattern, page, who] of ROUTES) {
      const match = pattern.exec(path);
      if (match && (who === "any" || ctx.who.can_write)) {
        factory = page;
        params = { ...match.groups };
        break;
      }
    }
  }
  for (const a of document.querySelectorAll<HTMLAnchorElement>("nav a")) {
    const target = a.dataset.nav ?? "";
    const here = target === "/" ? path === "/" : path.startsWith(target);
    if (here) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  if (!factory) {
    main.replaceChildren(h("section", { class: "panel empty" }, h("h1", {}, "Not found"), h("p", {}, "No page at this address."), h("a", { href: ctx.href("/"), "data-link": true }, "Back to the start")));
    document.title = "swarmdeck — not found";
    return;
  }
  current = factory(ctx, params, query);
  document.title = `swarmdeck — ${current.title}`;
  main.replaceChildren(current.el);
}

async function start(): Promise<void> {
  const auth: Auth | null = initAuth();
  if (!auth) {
    signIn("Open the link swarmdeck serve printed, or paste the API token.");
    return;
  }
  session.token = auth.token;
  let who: WhoAmI;
  try {
    who = await api.whoami();
  } catch (error) {
    const status = error instanceof ApiError ? error.status : 0;
    if (auth.shared) {
      root.replaceChildren(h("main", { id: "main" }, h("section", { class: "panel empty" }, h("h1", {}, "This share link does not work"), h("p", { role: "alert" }, status === 401 ? "It was revoked, or it is not a swarmdeck link." : `The server did not answer (${String(error)}).`))));
      return;
    }
    if (status === 401) forgetToken();
    signIn(status === 401 ? "That token is unknown or revoked." : `The server did not answer: ${String(error)}`);
    return;
  }
  session.onUnauthorized = () => {
    if (!auth.shared) forgetToken();
    location.reload();
  };
  const ctx: Context = {
    auth,
    who,
    href: (path) => auth.base + (path === "/" && auth.base ? "" : path),
    navigate: (path, replace = false) => {
      const target = ctx.href(path);
      if (replace) history.replaceState(null, "", target);
      else history.pushState(null, "", target);
      route(ctx);
      window.scrollTo(0, 0);
    },
    setQuery(params) {
      const qs = params.toString();
      history.replaceState(history.state, "", location.pathname + (qs ? `?${qs}` : ""));
    },
    connection(state: ConnectionState | null, detail = "") {
      connection.hidden = state === null;
      if (state === null) return;
      const words: Record<ConnectionState, string> = {
        connecting: "connecting…",
        live: "live",
        reconnecting: "reconnecting…",
        offline: "offline",
        closed: "not live",
      };
      connection.dataset.state = state;
      connection.textContent = words[state];
      connection.title = detail || `live updates: ${words[state]}`;
    },
    schema() {
      schemaPromise ??= api.schema();
      return schemaPromise;
    },
  };
  root.replaceChildren(header(ctx), h("main", { id: "main", tabindex: -1 }));
  document.addEventListener("click", (e) => {
    const a = (e.target as Element | null)?.closest?.("a[data-link]") as HTMLAnchorElement | null;
    if (!a || e.defaultPrevented || e.button !== 0 || e.metaKey || e.ctrlKey || e.shiftKey || e.altKey) return;
    const target = new URL(a.href);
    if (target.origin !== location.origin) return;
    e.preventDefault();
    history.pushState(null, "", target.pathname + target.search);
    route(ctx);
    window.scrollTo(0, 0);
    (document.getElementById("main") as HTMLElement | null)?.focus({ preventScroll: true });
  });
  window.addEventListener("popstate", () => route(ctx));
  route(ctx);
}

void start();
