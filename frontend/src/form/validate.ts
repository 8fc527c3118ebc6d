/**
 * The launch form's rules, generated from the config JSON schemas the server publishes
 * (GET /api/schema): each field's type, bounds and choices. The server checks everything again
 * (including rules between fields); its 422 errors are mapped back onto the fields here.
 */

export interface FieldSchema {
  type: "integer" | "number" | "boolean" | "string";
  default?: unknown;
  description?: string;
  minimum?: number;
  maximum?: number;
  enum?: unknown[];
}

export interface ObjectSchema {
  title?: string;
  properties: Record<string, FieldSchema>;
}

export interface ScenarioSizes {
  n_uavs: number;
  n_targets: number;
  n_threats: number;
}

/** GET /api/schema (the route has no response model, so this shape is declared here). */
export interface ConfigSchema {
  algos: Record<string, ObjectSchema>;
  env: ObjectSchema;
  scenarios: Record<string, ScenarioSizes>;
}

export type Raw = string | boolean;

export type Parsed = { ok: true; value: unknown } | { ok: false; error: string };

function formatNumber(x: number): string {
  return Number.isInteger(x) ? String(x) : String(Number(x.toPrecision(6)));
}

/**
 * Parse one field's input. An empty text box means "the default" (value undefined, nothing is
 * sent); anything else must have the field's type and lie within its bounds.
 */
export function parseField(schema: FieldSchema, raw: Raw): Parsed {
  if (schema.type === "boolean") {
    if (typeof raw === "boolean") return { ok: true, value: raw };
    if (raw === "true" || raw === "false") return { ok: true, value: raw === "true" };
    return { ok: false, error: "expected true or false" };
  }
  const text = typeof raw === "boolean" ? String(raw) : raw.trim();
  if (text === "") return { ok: true, value: undefined };
  if (schema.type === "string") {
    if (schema.enum && !schema.enum.includes(text)) {
      return { ok: false, error: `expected one of ${schema.enum.join(", ")}` };
    }
    return { ok: true, value: text };
  }
  let value: number;
  if (schema.type === "integer") {
    if (!/^[+-]?\d+$/.test(text)) return { ok: false, error: "expected a whole number" };
    value = Number(text);
    if (!Number.isSafeInteger(value)) return { ok: false, error: "number too large" };
  } else {
    value = Number(text);
    if (!/^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/.test(text) || !Number.isFinite(value)) {
      return { ok: false, error: "expected a number" };
    }
  }
  if (schema.minimum !== undefined && value < schema.minimum) {
    return { ok: false, error: `must be at least ${formatNumber(schema.minimum)}` };
  }
  if (schema.maximum !== undefined && value > schema.maximum) {
    return { ok: false, error: `must be at most ${formatNumber(schema.maximum)}` };
  }
  if (schema.enum && !schema.enum.includes(value)) {
    return { ok: false, error: `expected one of ${schema.enum.join(", ")}` };
  }
  return { ok: true, value };
}

export interface Collected {
  /** The overrides to send: only fields set to something other than their default. */
  config: Record<string, unknown>;
  /** Field name -> message, for every field whose input is invalid. */
  errors: Record<string, string>;
}

/** Parse every field; ``defaults`` overrides the schema's defaults (a scenario's sizes). */
export function collectConfig(
  fields: Record<string, FieldSchema>,
  raw: Record<string, Raw | undefined>,
  defaults: Record<string, unknown> = {},
): Collected {
  const config: Record<string, unknown> = {};
  const errors: Record<string, string> = {};
  for (const [name, schema] of Object.entries(fields)) {
    const input = raw[name];
    if (input === undefined) continue;
    const parsed = parseField(schema, input);
    if (!parsed.ok) {
      errors[name] = parsed.error;
      continue;
    }
    const fallback = name in defaults ? defaults[name] : schema.default;
    if (parsed.value !== undefined && parsed.value !== fallback) config[name] = parsed.value;
  }
  return { config, errors };
}

export interface ServerErrors {
  /** Form key ("config.n_uavs", "name", "seeds") -> the server's message. */
  fields: Record<string, string>;
  /** Messages that belong to no field. */
  general: string[];
}

/**
 * FastAPI's 422 body, ``{detail: [{loc: ["body", "config", "n_uavs"], msg}]}``, as messages per
 * form key. ``loc`` is cut after the field's name (list indices of ``seeds`` point at the
 * seeds field). A ``detail`` that is a plain string is a general message.
 */
export function serverErrors(body: unknown): ServerErrors {
  const out: ServerErrors = { fields: {}, general: [] };
  const detail = (body as { detail?: unknown } | null)?.detail;
  if (typeof detail === "string") {
    out.general.push(detail);
    return out;
  }
  if (!Array.isArray(detail)) {
    out.general.push("the server refused the request");
    return out;
  }
  for (const item of detail) {
    const loc = Array.isArray(item?.loc) ? (item.loc as unknown[]) : [];
    const msg = typeof item?.msg === "string" ? item.msg : "invalid";
    const path = loc[0] === "body" ? loc.slice(1) : loc;
    const names = path.filter((p): p is string => typeof p === "string");
    let key: string | undefined;
    if (names[0] === "config" && names[1]) key = `config.${names[1]}`;
    else if (names[0] && names[0] !== "config") key = names[0];
    if (key && !(key in out.fields)) out.fields[key] = msg;
    else out.general.push(key ? `${key}: ${msg}` : msg);
  }
  return out;
}

/** The config fields of the form, in sections: environment, shared training, one algorithm's own. */
export interface Section {
  id: string;
  title: string;
  fields: Record<string, FieldSchema>;
  /** Why the section is disabled, if it is. */
  disabled?: string;
}

export function sections(schema: ConfigSchema, algos: readonly string[]): Section[] {
  const perAlgo = algos.map((a) => schema.algos[a]?.properties ?? {});
  const shared: Record<string, FieldSchema> = {};
  const first = perAlgo[0] ?? {};
  for (const [name, field] of Object.entries(first)) {
    if (perAlgo.every((p) => name in p)) shared[name] = field;
  }
  const out: Section[] = [
    { id: "training", title: "Training", fields: shared },
    { id: "environment", title: "Environment", fields: schema.env.properties },
  ];
  for (const [algo, object] of Object.entries(schema.algos)) {
    const own: Record<string, FieldSchema> = {};
    for (const [name, field] of Object.entries(object.properties)) {
      if (!(name in shared)) own[name] = field;
    }
    if (!Object.keys(own).length) continue;
    const chosen = algos.includes(algo);
    const disabled = !chosen
      ? `only for ${algo}`
      : algos.length > 1
        ? `an experiment sends one config to every algorithm, so ${algo}'s own fields stay at their defaults`
        : undefined;
    out.push({ id: `algo-${algo}`, title: `${algo} only`, fields: own, disabled });
  }
  return out;
}

/** Seeds of a comparison: ``count`` consecutive seeds from ``first``. */
export function seedList(first: number, count: number): number[] {
  return Array.from({ length: count }, (_, i) => first + i);
}
