/**
 * A run's metric series in the browser: loaded from the REST API (downsampled by the server),
 * then grown by live points. Points are keyed by step, so a point that arrives twice (a
 * refetch racing the live stream, a worker's retried report) replaces itself.
 */

import { bisectRight, type Value } from "./transforms.ts";

export interface SeriesData {
  step: number[];
  value: Value[];
}

export interface LivePoint {
  step: number;
  values: Record<string, Value | undefined>;
}

export class SeriesStore {
  readonly series = new Map<string, SeriesData>();
  /** Series kept (null: every series a point carries). */
  readonly names: ReadonlySet<string> | null;

  constructor(names?: Iterable<string>) {
    this.names = names ? new Set(names) : null;
  }

  /** Replace everything with a fetched snapshot. */
  load(snapshot: Record<string, { step: number[]; value: Value[] }>): void {
    this.series.clear();
    for (const [name, data] of Object.entries(snapshot)) {
      if (this.names && !this.names.has(name)) continue;
      this.series.set(name, { step: data.step.slice(), value: data.value.slice() });
    }
  }

  /** Merge live points; returns how many (step, series) values were new. */
  append(points: readonly LivePoint[]): number {
    let added = 0;
    for (const point of points) {
      for (const [name, raw] of Object.entries(point.values)) {
        if (this.names && !this.names.has(name)) continue;
        const value = typeof raw === "number" && Number.isFinite(raw) ? raw : null;
        let data = this.series.get(name);
        if (!data) {
          data = { step: [], value: [] };
          this.series.set(name, data);
        }
        const n = data.step.length;
        if (n === 0 || point.step > (data.step[n - 1] as number)) {
          data.step.push(point.step);
          data.value.push(value);
          added++;
          continue;
        }
        const i = bisectRight(data.step, point.step);
        if (i >= 0 && data.step[i] === point.step) {
          data.value[i] = value;
        } else {
          data.step.splice(i + 1, 0, point.step);
          data.value.splice(i + 1, 0, value);
          added++;
        }
      }
    }
    return added;
  }

  get(name: string): SeriesData | undefined {
    return this.series.get(name);
  }

  /** The most points any series holds. */
  get size(): number {
    let most = 0;
    for (const data of this.series.values()) most = Math.max(most, data.step.length);
    return most;
  }
}
