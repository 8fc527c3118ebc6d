/**
 * The typed API client. Every path, parameter, body and response type comes from
 * ``schema.d.ts``, which openapi-typescript generates from the backend's committed OpenAPI
 * schema (``npm run gen:api``; tests/frontend/test_types.py fails when it is stale), so a
 * route or field the backend does not have is a compile error here.
 */

import type { ConfigSchema } from "../form/validate.ts";
import type { components, paths } from "./schema.d.ts";

export type Schemas = components["schemas"];
export type RunOut = Schemas["RunOut"];
export type RunDetail = Schemas["RunDetail"];
export type RunPage = Schemas["RunPage"];
export type RunStatus = Schemas["RunStatus"];
export type RunCreate = Schemas["RunCreate"];
export type ExperimentOut = Schemas["ExperimentOut"];
export type ExperimentCreate = Schemas["ExperimentCreate"];
export type MetricsOut = Schemas["MetricsOut"];
export type TrajectoriesOut = Schemas["TrajectoriesOut"];
export type ShareOut = Schemas["ShareOut"];
export type ShareLinkOut = Schemas["ShareLinkOut"];

/** GET /api/whoami (the route declares no response model, so its shape is declared here). */
export interface WhoAmI {
  kind: "user" | "share";
  experiment_id: number | null;
  can_write: boolean;
}

type Method = "get" | "post" | "delete" | "put";
type Operation<P extends keyof paths, M extends Method> = NonNullable<paths[P][M]>;
type JsonOf<R> = [R] extends [never] ? never : R extends { content: { "application/json": infer T } } ? T : undefined;
type Success<O> = O extends { responses: infer R }
  ? 200 extends keyof R
    ? JsonOf<R[200]>
    : 201 extends keyof R
      ? JsonOf<R[201]>
      : undefined
  : never;
type PathsWith<M extends Method> = {
  [P in keyof paths]: paths[P][M] extends undefined | never ? never : P;
}[keyof paths];

interface Params<O> {
  path?: O extends { parameters: { path: infer T } } ? T : never;
  query?: O extends { parameters: { query?: infer T } } ? T : never;
  body?: JsonOf<NonNullable<O extends { requestBody?: infer B } ? B : never>>;
}

export class ApiError extends Error {
  constructor(
    readonly status: number,
    readonly body: unknown,
    message: string,
  ) {
    super(message);
  }
}

/** Where the token comes from (set once by auth.ts); a 401 calls ``onUnauthorized``. */
export const session = {
  token: "",
  onUnauthorized: (_error: ApiError): void => {},
};

function url(path: string, params: { path?: object; query?: object }): string {
  let out = path.replace(/\{(\w+)\}/g, (_, name: string) =>
    encodeURIComponent(String((params.path as Record<string, unknown> | undefined)?.[name])),
  );
  const query = new URLSearchParams();
  for (const [k, v] of Object.entries(params.query ?? {})) {
    if (v !== undefined && v !== null && v !== "") query.set(k, String(v));
  }
  const qs = query.toString();
  if (qs) out += `?${qs}`;
  return out;
}

function describe(status: number, body: unknown): string {
  const detail = (body as { detail?: unknown } | null)?.detail;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail) && detail[0]?.msg) return String(detail[0].msg);
  return `HTTP ${status}`;
}

async function call<T>(method: string, path: string, params: Params<unknown> = {}): Promise<T> {
  const headers: Record<string, string> = { Authorization: `Bearer ${session.token}` };
  let body: string | undefined;
  if (params.body !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(params.body);
  }
  let response: Response;
  try {
    response = await fetch(url(path, params as { path?: object; query?: object }), {
      method: method.toUpperCase(),
      headers,
      body,
    });
  } catch (error) {
    throw new ApiError(0, null, `the server did not answer (${String(error)})`);
  }
  const text = await response.text();
  let parsed: unknown = null;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = text;
    }
  }
  if (!response.ok) {
    const error = new ApiError(response.status, parsed, describe(response.status, parsed));
    if (response.status === 401) session.onUnauthorized(error);
    throw error;
  }
  return parsed as T;
}

export const api = {
  get<P extends PathsWith<"get">>(path: P, params?: Params<Operation<P, "get">>) {
    return call<Success<Operation<P, "get">>>("get", path, params as Params<unknown>);
  },
  post<P extends PathsWith<"post">>(path: P, params?: Params<Operation<P, "post">>) {
    return call<Success<Operation<P, "post">>>("post", path, params as Params<unknown>);
  },
  delete<P extends PathsWith<"delete">>(path: P, params?: Params<Operation<P, "delete">>) {
    return call<Success<Operation<P, "delete">>>("delete", path, params as Params<unknown>);
  },
  whoami: () => call<WhoAmI>("get", "/api/whoami"),
  schema: () => call<ConfigSchema>("get", "/api/schema"),
  /** A file download that needs the bearer header (a plain link cannot send it). */
  async blob(path: string): Promise<Blob> {
    const response = await fetch(path, { headers: { Authorization: `Bearer ${session.token}` } });
    if (!response.ok) throw new ApiError(response.status, null, `HTTP ${response.status}`);
    return response.blob();
  },
};

/** Metric series the dashboard charts, with the two alternative x axes. */
export const CURVES = ["reward", "tec", "capture_rate", "uav_conflicts", "efficiency"] as const;
export const AXIS_SERIES = ["env_steps", "wall_s"] as const;

/** The paper's metrics, with the direction that is better, for the comparison table. */
export const TABLE_METRICS: readonly { name: string; label: string; better: "high" | "low" }[] = [
  { name: "reward", label: "global reward", better: "high" },
  { name: "tec", label: "TEC (threat-zone collisions)", better: "low" },
  { name: "zone_steps", label: "UAV-steps inside threat zones", better: "low" },
  { name: "uav_conflicts", label: "UAV–UAV conflicts", better: "low" },
  { name: "early_warnings", label: "early-warning intrusions", better: "low" },
  { name: "capture_rate", label: "capture rate", better: "high" },
  { name: "missed_by_zone", label: "targets missed beside a zone", better: "low" },
  { name: "capture_time", label: "time to capture (steps)", better: "low" },
  { name: "path_length", label: "path length", better: "low" },
  { name: "efficiency", label: "efficiency (eq. 7)", better: "high" },
];

export const METRIC_LABELS: Record<string, string> = {
  reward: "global reward",
  tec: "TEC",
  zone_steps: "threat-zone steps",
  capture_rate: "capture rate",
  missed_by_zone: "targets missed beside a zone",
  uav_conflicts: "UAV–UAV conflicts",
  efficiency: "efficiency",
  early_warnings: "early warnings",
  capture_time: "time to capture",
  path_length: "path length",
  critic_loss: "critic loss",
  actor_loss: "actor loss",
};
