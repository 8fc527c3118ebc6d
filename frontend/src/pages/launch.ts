/**
 * The launch form, generated from GET /api/schema: one input per config field with its default,
 * bounds and description; scenario presets (the paper's 3a2o, 5a5o, 7a5o, 10a5o); budget
 * presets; and "MADDPG vs CMD-MADDPG × N seeds", one experiment in one click. Bounds are
 * checked here as you type and again by the server, whose messages land at the field.
 */

import { ApiError, type RunCreate, api } from "../api/client.ts";
import { algoColor } from "../colors.ts";
import type { Context, Page } from "../context.ts";
import {
  type ConfigSchema,
  type FieldSchema,
  type Raw,
  collectConfig,
  parseField,
  sections,
  seedList,
  serverErrors,
} from "../form/validate.ts";
import { clear, fmt, h, toast } from "../ui/dom.ts";

type Mode = "comparison" | "single";
// The server's enums (the form offers what GET /api/schema lists, which are the same names).
type Algo = RunCreate["algo"];
type Scenario = NonNullable<RunCreate["scenario"]>;

const COMPARED = ["maddpg", "cmd-maddpg"];

/** Budgets a person picks before touching single fields. */
const BUDGETS: { id: string; label: string; help: string; config: Record<string, number> }[] = [
  { id: "paper", label: "Paper (Table 1)", help: "20,000 episodes, batch 1024, lr 0.01, γ 0.95: every default.", config: {} },
  {
    id: "quick",
    label: "Quick look",
    help: "300 episodes with small batches: curves within a couple of minutes on a laptop.",
    config: { episodes: 300, n_envs: 8, warmup_transitions: 500, batch_size: 128, buffer_size: 20000, checkpoint_every: 100 },
  },
];

interface FieldControl {
  name: string;
  schema: FieldSchema;
  input: HTMLInputElement | HTMLSelectElement;
  error: HTMLElement;
  section: string;
}

export function launchPage(ctx: Context, _params: Record<string, string>, query: URLSearchParams): Page {
  let schema: ConfigSchema | null = null;
  let mode: Mode = query.get("mode") === "single" ? "single" : "comparison";
  let scenario = query.get("scenario") ?? "3a2o";
  let algo = query.get("algo") === "maddpg" ? "maddpg" : "cmd-maddpg";
  const controls = new Map<string, FieldControl>();
  const topErrors = new Map<string, HTMLElement>();

  const general = h("div", { class: "form-errors", role: "alert", hidden: true });
  const submit = h("button", { type: "submit", class: "primary big", id: "launch-submit" }, "Launch");
  const form = h("form", { class: "launch", novalidate: true, onsubmit: (e: Event) => { e.preventDefault(); void send(); } });
  const el = h("section", { class: "page launch-page" }, h("h1", {}, "Launch"), h("p", { class: "muted" }, "Loading the config schema…"));

  function errorSlot(key: string): HTMLElement {
    const slot = h("span", { class: "field-error", id: `err-${key.replace(/\W/g, "-")}`, "aria-live": "polite" });
    topErrors.set(key, slot);
    return slot;
  }

  function scenarioDefaults(): Record<string, unknown> {
    const sizes = schema?.scenarios[scenario];
    return sizes ? { ...sizes } : {};
  }

  /** The chosen algorithms' defaults of a field, when they differ (reward_mode does). */
  function algoDefaults(name: string): Map<string, unknown> | null {
    const algos = mode === "comparison" ? COMPARED : [algo];
    const found = new Map<string, unknown>();
    for (const a of algos) {
      const field = schema?.algos[a]?.properties[name];
      if (field) found.set(a, field.default);
    }
    return new Set(found.values()).size > 1 ? found : null;
  }

  function defaultOf(name: string, field: FieldSchema): unknown {
    const d = scenarioDefaults();
    if (name in d) return d[name];
    if (mode === "single") return schema?.algos[algo]?.properties[name]?.default ?? field.default;
    return field.default;
  }

  function defaultText(name: string, field: FieldSchema): string {
    const differ = algoDefaults(name);
    if (differ) return `default ${[...differ].map(([a, v]) => `${String(v)} (${a})`).join(", ")}`;
    const value = defaultOf(name, field);
    return `default ${field.type === "boolean" || field.enum ? String(value) : fmt(value as number, 6)}`;
  }

  /** Defaults the form compares with; a field whose defaults differ by algorithm has none. */
  function comparisonDefaults(): Record<string, unknown> {
    const out: Record<string, unknown> = { ...scenarioDefaults() };
    for (const control of controls.values()) {
      if (algoDefaults(control.name)) out[control.name] = Symbol("per algorithm");
      else if (!(control.name in out)) out[control.name] = defaultOf(control.name, control.schema);
    }
    return out;
  }

  function setError(control: FieldControl, message: string): void {
    control.error.textContent = message;
    control.input.setAttribute("aria-invalid", message ? "true" : "false");
    control.input.closest(".field")?.classList.toggle("invalid", Boolean(message));
  }

  function validate(control: FieldControl): boolean {
    const raw = rawValue(control);
    const parsed = parseField(control.schema, raw);
    setError(control, parsed.ok ? "" : parsed.error);
    return parsed.ok;
  }

  function rawValue(control: FieldControl): Raw {
    return control.input instanceof HTMLInputElement && control.input.type === "checkbox" ? control.input.checked : control.input.value;
  }

  function fieldControl(name: string, field: FieldSchema, section: string): HTMLElement {
    const id = `f-${name}`;
    const help = `h-${name}`;
    let input: HTMLInputElement | HTMLSelectElement;
    const fallback = defaultOf(name, field);
    if (field.type === "boolean") {
      input = h("input", { type: "checkbox", id, name: `config.${name}`, checked: fallback === true, "aria-describedby": help });
    } else if (field.enum) {
      input = h(
        "select",
        { id, name: `config.${name}`, "aria-describedby": help },
        h("option", { value: "" }, algoDefaults(name) ? "(each algorithm's default)" : `(default: ${String(fallback)})`),
        ...field.enum.map((v) => h("option", { value: String(v) }, String(v))),
      );
      input.value = "";
    } else {
      input = h("input", {
        type: "text",
        inputmode: field.type === "integer" ? "numeric" : "decimal",
        id,
        name: `config.${name}`,
        placeholder: fmt(fallback as number, 6),
        "aria-describedby": help,
        autocomplete: "off",
      });
    }
    const bounds = [
      field.minimum !== undefined ? `≥ ${fmt(field.minimum, 6)}` : "",
      field.maximum !== undefined ? `≤ ${fmt(field.maximum, 6)}` : "",
    ].filter(Boolean).join(", ");
    const error = h("span", { class: "field-error", id: `e-${name}`, "aria-live": "polite" });
    const control: FieldControl = { name, schema: field, input, error, section };
    controls.set(name, control);
    input.addEventListener(field.type === "boolean" || field.enum ? "change" : "input", () => validate(control));
    input.setAttribute("aria-errormessage", `e-${name}`);
    const defaultNote = h("span", { class: "default mono", "data-default": name }, defaultText(name, field));
    return h(
      "div",
      { class: `field ${field.type === "boolean" ? "check" : ""}`, "data-field": name },
      h("label", { for: id }, name),
      input,
      h("span", { class: "hint", id: help }, defaultNote, bounds ? ` · ${bounds}` : "", field.description ? ` · ${field.description}` : ""),
      error,
    );
  }

  function applyBudget(config: Record<string, number>): void {
    for (const control of controls.values()) {
      if (control.section !== "training") continue;
      const value = config[control.name];
      if (control.input instanceof HTMLInputElement && control.input.type !== "checkbox") control.input.value = value === undefined ? "" : String(value);
      validate(control);
    }
    toast(Object.keys(config).length ? "Budget set: quick look" : "Budget set: the paper's defaults");
  }

  function render(): void {
    if (!schema) return;
    const s = schema;
    // Keep what was typed across a re-render (another mode, scenario or algorithm).
    const kept = new Map<string, Raw>();
    for (const control of controls.values()) kept.set(control.name, rawValue(control));
    const keptTop = new Map<string, string>();
    for (const id of ["exp-seeds", "exp-first-seed", "run-seed"]) {
      const input = form.querySelector<HTMLInputElement>(`#${id}`);
      if (input) keptTop.set(id, input.value);
    }
    const nameInput = form.querySelector<HTMLInputElement>("#exp-name");
    if (nameInput && nameInput.value !== nameInput.defaultValue) keptTop.set("exp-name", nameInput.value);
    controls.clear();
    topErrors.clear();
    const algos = mode === "comparison" ? COMPARED : [algo];
    const modeGroup = h(
      "fieldset",
      { class: "modes" },
      h("legend", {}, "What to launch"),
      ...(
        [
          ["comparison", "MADDPG vs CMD-MADDPG × N seeds", "one experiment: both algorithms on the same seeds, compared and shared as one"],
          ["single", "A single run", "one algorithm, one seed"],
        ] as const
      ).map(([value, label, help]) =>
        h(
          "label",
          { class: `choice ${mode === value ? "on" : ""}` },
          h("input", { type: "radio", name: "mode", value, checked: mode === value, onchange: () => { mode = value; render(); } }),
          h("span", {}, h("strong", {}, label), h("br"), h("span", { class: "muted" }, help)),
        ),
      ),
    );
    const scenarioGroup = h(
      "fieldset",
      { class: "presets" },
      h("legend", {}, "Scenario (the paper's presets: targets/UAVs and obstacles)"),
      ...Object.entries(s.scenarios).map(([name, sizes]) =>
        h(
          "label",
          { class: `choice ${scenario === name ? "on" : ""}` },
          h("input", { type: "radio", name: "scenario", value: name, checked: scenario === name, onchange: () => { scenario = name; render(); } }),
          h("span", {}, h("strong", {}, name), h("br"), h("span", { class: "muted" }, `${sizes.n_uavs} UAVs, ${sizes.n_targets} targets, ${sizes.n_threats} threat zones`)),
        ),
      ),
      errorSlot("scenario"),
    );
    const budgetGroup = h(
      "fieldset",
      { class: "budgets" },
      h("legend", {}, "Budget"),
      ...BUDGETS.map((b) => h("button", { type: "button", "data-budget": b.id, onclick: () => applyBudget(b.config), title: b.help }, b.label)),
      h("span", { class: "muted" }, " sets the training fields below"),
    );
    let who: HTMLElement;
    if (mode === "comparison") {
      who = h(
        "fieldset",
        { class: "grid3" },
        h("legend", {}, "Experiment"),
        h("div", { class: "field" }, h("label", { for: "exp-name" }, "Name"), h("input", { id: "exp-name", type: "text", name: "name", value: `MADDPG vs CMD-MADDPG on ${scenario}`, autocomplete: "off", "aria-errormessage": "err-name" }), errorSlot("name")),
        h("div", { class: "field" }, h("label", { for: "exp-seeds" }, "Seeds (N)"), h("input", { id: "exp-seeds", name: "seeds", type: "text", inputmode: "numeric", value: "3", "aria-describedby": "exp-seeds-help", "aria-errormessage": "err-seeds" }), h("span", { class: "hint", id: "exp-seeds-help" }, "1 to 100; each algorithm runs once per seed"), errorSlot("seeds")),
        h("div", { class: "field" }, h("label", { for: "exp-first-seed" }, "First seed"), h("input", { id: "exp-first-seed", type: "text", inputmode: "numeric", value: "0" }), errorSlot("first_seed")),
      );
    } else {
      who = h(
        "fieldset",
        { class: "grid3" },
        h("legend", {}, "Run"),
        h(
          "div",
          { class: "field" },
          h("label", { for: "run-algo" }, "Algorithm"),
          h("select", { id: "run-algo", name: "algo", onchange: (e: Event) => { algo = (e.target as HTMLSelectElement).value; render(); } }, ...Object.keys(s.algos).map((a) => h("option", { value: a, selected: a === algo }, a))),
          errorSlot("algo"),
        ),
        h("div", { class: "field" }, h("label", { for: "run-seed" }, "Seed"), h("input", { id: "run-seed", name: "seed", type: "text", inputmode: "numeric", value: "0" }), errorSlot("seed")),
      );
    }
    const configSections = sections(s, algos)
      .filter((sec) => !(sec.disabled?.startsWith("only for")))
      .map((sec) =>
        h(
          "details",
          { class: "section", open: sec.id === "training", "data-section": sec.id },
          h("summary", {}, `${sec.title} `, h("span", { class: "muted" }, `(${Object.keys(sec.fields).length} fields)`)),
          sec.disabled ? h("p", { class: "note" }, `Disabled: ${sec.disabled}. Launch single runs to change them.`) : null,
          h("div", { class: "fields" }, ...Object.entries(sec.fields).map(([name, field]) => {
            const node = fieldControl(name, field, sec.id);
            if (sec.disabled) for (const input of node.querySelectorAll("input, select")) (input as HTMLInputElement).disabled = true;
            return node;
          })),
        ),
      );
    submit.textContent = mode === "comparison" ? "Launch comparison" : "Launch run";
    const swatches = h("p", { class: "row" }, ...algos.map((a) => h("span", { class: "algo", style: `--c: ${algoColor(a)}` }, a)));
    clear(form, modeGroup, scenarioGroup, who, swatches, budgetGroup, ...configSections, general, h("div", { class: "row end" }, submit));
    clear(el, h("h1", {}, "Launch"), form);
    for (const [name, value] of kept) {
      const control = controls.get(name);
      if (!control || control.input.disabled) continue;
      if (control.input instanceof HTMLInputElement && control.input.type === "checkbox") control.input.checked = value === true;
      else if (typeof value === "string" && (value !== "" || control.input instanceof HTMLInputElement)) control.input.value = value;
      if (rawValue(control) !== "") validate(control);
    }
    for (const [id, value] of keptTop) {
      const input = form.querySelector<HTMLInputElement>(`#${id}`);
      if (input) input.value = value;
    }
    const q = new URLSearchParams();
    if (mode !== "comparison") q.set("mode", mode);
    if (scenario !== "3a2o") q.set("scenario", scenario);
    if (mode === "single" && algo !== "cmd-maddpg") q.set("algo", algo);
    ctx.setQuery(q);
  }

  function intField(id: string, key: string, min: number, max: number, label: string): number | null {
    const input = form.querySelector<HTMLInputElement>(`#${id}`);
    const slot = topErrors.get(key);
    const parsed = parseField({ type: "integer", minimum: min, maximum: max }, input?.value ?? "");
    const message = !parsed.ok ? parsed.error : parsed.value === undefined ? `${label} is required` : "";
    if (slot) slot.textContent = message;
    input?.setAttribute("aria-invalid", message ? "true" : "false");
    return message || !parsed.ok ? null : (parsed.value as number);
  }

  function clearServerErrors(): void {
    general.hidden = true;
    general.replaceChildren();
    for (const slot of topErrors.values()) slot.textContent = "";
  }

  async function send(): Promise<void> {
    if (!schema) return;
    clearServerErrors();
    const raw: Record<string, Raw> = {};
    const fields: Record<string, FieldSchema> = {};
    let firstBad: HTMLElement | null = null;
    for (const control of controls.values()) {
      if (control.input.disabled) continue;
      fields[control.name] = control.schema;
      raw[control.name] = rawValue(control);
      if (!validate(control)) firstBad ??= control.input;
    }
    const { config } = collectConfig(fields, raw, comparisonDefaults());
    let body: { kind: "experiment"; name: string; seeds: number[] } | { kind: "run"; seed: number } | null = null;
    if (mode === "comparison") {
      const count = intField("exp-seeds", "seeds", 1, 100, "Seeds");
      const first = intField("exp-first-seed", "first_seed", 0, 2 ** 31 - 101, "First seed");
      const name = form.querySelector<HTMLInputElement>("#exp-name")?.value.trim() ?? "";
      const nameSlot = topErrors.get("name");
      const nameOk = /^[A-Za-z0-9][A-Za-z0-9 _:+()\-]{0,199}$/.test(name);
      if (nameSlot) nameSlot.textContent = nameOk ? "" : "letters, digits, spaces and _ : + ( ) - only, starting with a letter or digit";
      if (count === null) firstBad ??= form.querySelector("#exp-seeds");
      if (first === null) firstBad ??= form.querySelector("#exp-first-seed");
      if (!nameOk) firstBad ??= form.querySelector("#exp-name");
      if (count !== null && first !== null && nameOk) body = { kind: "experiment", name, seeds: seedList(first, count) };
    } else {
      const seed = intField("run-seed", "seed", 0, 2 ** 31 - 1, "Seed");
      if (seed === null) firstBad ??= form.querySelector("#run-seed");
      else body = { kind: "run", seed };
    }
    if (firstBad || !body) {
      openSectionOf(firstBad);
      firstBad?.focus();
      return;
    }
    submit.disabled = true;
    submit.textContent = "Launching…";
    try {
      if (body.kind === "experiment") {
        const experiment = await api.post("/api/experiments", {
          body: { name: body.name, scenario: scenario as Scenario, algos: COMPARED as Algo[], seeds: body.seeds, config },
        });
        toast(`Experiment #${experiment.id}: ${experiment.runs.length} runs queued`);
        ctx.navigate(`/experiments/${experiment.id}`);
      } else {
        const run = await api.post("/api/runs", { body: { algo: algo as Algo, scenario: scenario as Scenario, seed: body.seed, config } });
        toast(`Run #${run.id} queued`);
        ctx.navigate(`/runs/${run.id}`);
      }
    } catch (error) {
      submit.disabled = false;
      submit.textContent = mode === "comparison" ? "Launch comparison" : "Launch run";
      showServerErrors(error);
    }
  }

  function openSectionOf(node: Element | null): void {
    const details = node?.closest("details");
    if (details) details.open = true;
  }

  function showServerErrors(error: unknown): void {
    const messages = error instanceof ApiError && error.status === 422 ? serverErrors(error.body) : { fields: {}, general: [error instanceof Error ? error.message : String(error)] };
    let first: HTMLElement | null = null;
    for (const [key, message] of Object.entries(messages.fields)) {
      const name = key.startsWith("config.") ? key.slice(7) : null;
      const control = name ? controls.get(name) : undefined;
      if (control) {
        setError(control, message);
        openSectionOf(control.input);
        first ??= control.input;
        continue;
      }
      const slot = topErrors.get(key);
      if (slot) {
        slot.textContent = message;
        first ??= slot.previousElementSibling as HTMLElement | null;
      } else {
        messages.general.push(`${key}: ${message}`);
      }
    }
    if (messages.general.length) {
      general.hidden = false;
      general.replaceChildren(h("strong", {}, "The server refused the launch: "), ...messages.general.map((m) => h("div", {}, m)));
    }
    (first ?? general).focus?.();
    first?.scrollIntoView({ block: "center" });
  }

  ctx.schema().then((s) => {
    schema = s;
    if (!(scenario in s.scenarios)) scenario = Object.keys(s.scenarios)[0] ?? "3a2o";
    render();
  }).catch((error: unknown) => {
    clear(el, h("h1", {}, "Launch"), h("div", { class: "empty error", role: "alert" }, h("h2", {}, "Could not load the config schema"), h("p", {}, String(error))));
  });

  return { title: "launch", el };
}
