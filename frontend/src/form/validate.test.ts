import assert from "node:assert/strict";
import { describe, test } from "node:test";

import {
  type ConfigSchema,
  type FieldSchema,
  collectConfig,
  parseField,
  sections,
  seedList,
  serverErrors,
} from "./validate.ts";

const integer: FieldSchema = { type: "integer", default: 3, minimum: 1, maximum: 64 };
const number: FieldSchema = { type: "number", default: 0.05, minimum: 0, maximum: 1 };
const choice: FieldSchema = { type: "string", default: "cpu", enum: ["cpu", "cuda"] };
const flag: FieldSchema = { type: "boolean", default: false };

describe("parseField", () => {
  test("empty means the default", () => {
    assert.deepEqual(parseField(integer, " "), { ok: true, value: undefined });
  });

  test("integers: whole numbers within bounds", () => {
    assert.deepEqual(parseField(integer, "7"), { ok: true, value: 7 });
    assert.deepEqual(parseField(integer, "2.5"), { ok: false, error: "expected a whole number" });
    assert.deepEqual(parseField(integer, "0"), { ok: false, error: "must be at least 1" });
    assert.deepEqual(parseField(integer, "65"), { ok: false, error: "must be at most 64" });
    assert.deepEqual(parseField(integer, "1e3"), { ok: false, error: "expected a whole number" });
  });

  test("numbers: decimal and exponent forms, bounds", () => {
    assert.deepEqual(parseField(number, "0.5"), { ok: true, value: 0.5 });
    assert.deepEqual(parseField(number, "5e-2"), { ok: true, value: 0.05 });
    assert.deepEqual(parseField(number, ".25"), { ok: true, value: 0.25 });
    assert.deepEqual(parseField(number, "abc"), { ok: false, error: "expected a number" });
    assert.deepEqual(parseField(number, "Infinity"), { ok: false, error: "expected a number" });
    assert.deepEqual(parseField(number, "1.5"), { ok: false, error: "must be at most 1" });
    assert.deepEqual(parseField({ type: "number", minimum: 1e-6 }, "0"), {
      ok: false,
      error: "must be at least 0.000001",
    });
  });

  test("choices and booleans", () => {
    assert.deepEqual(parseField(choice, "cuda"), { ok: true, value: "cuda" });
    assert.deepEqual(parseField(choice, "tpu"), { ok: false, error: "expected one of cpu, cuda" });
    assert.deepEqual(parseField(flag, true), { ok: true, value: true });
    assert.deepEqual(parseField(flag, "false"), { ok: true, value: false });
  });
});

describe("collectConfig", () => {
  const fields = { n_uavs: integer, warning_margin: number, device: choice, target_evasive: flag };

  test("sends only what differs from the default; reports every bad field", () => {
    const { config, errors } = collectConfig(fields, {
      n_uavs: "5",
      warning_margin: "0.05",
      device: "cpu",
      target_evasive: true,
    });
    assert.deepEqual(config, { n_uavs: 5, target_evasive: true });
    assert.deepEqual(errors, {});
    const bad = collectConfig(fields, { n_uavs: "100", warning_margin: "x" });
    assert.deepEqual(bad.errors, { n_uavs: "must be at most 64", warning_margin: "expected a number" });
    assert.deepEqual(bad.config, {});
  });

  test("a scenario's sizes are the defaults its fields are compared with", () => {
    const { config } = collectConfig(fields, { n_uavs: "5" }, { n_uavs: 5 });
    assert.deepEqual(config, {});
    assert.deepEqual(collectConfig(fields, { n_uavs: "3" }, { n_uavs: 5 }).config, { n_uavs: 3 });
  });
});

describe("serverErrors", () => {
  test("maps FastAPI's loc onto form keys", () => {
    const out = serverErrors({
      detail: [
        { loc: ["body", "config", "n_uavs"], msg: "n_uavs: expected <= 64", type: "value_error" },
        { loc: ["body", "seeds", 0], msg: "too small", type: "greater_than_equal" },
        { loc: ["body"], msg: "bad body", type: "x" },
      ],
    });
    assert.deepEqual(out.fields, { "config.n_uavs": "n_uavs: expected <= 64", seeds: "too small" });
    assert.deepEqual(out.general, ["bad body"]);
  });

  test("a string detail or an odd body is a general message", () => {
    assert.deepEqual(serverErrors({ detail: "a share link is read-only" }).general, [
      "a share link is read-only",
    ]);
    assert.equal(serverErrors(null).general.length, 1);
  });
});

describe("sections", () => {
  const schema: ConfigSchema = {
    algos: {
      maddpg: { properties: { episodes: integer } },
      "cmd-maddpg": { properties: { episodes: integer, memory_size: integer } },
    },
    env: { properties: { n_uavs: integer } },
    scenarios: { "3a2o": { n_uavs: 3, n_targets: 3, n_threats: 2 } },
  };

  test("shared training fields, the environment, then each algorithm's own", () => {
    const both = sections(schema, ["maddpg", "cmd-maddpg"]);
    assert.deepEqual(
      both.map((s) => [s.id, Object.keys(s.fields), Boolean(s.disabled)]),
      [
        ["training", ["episodes"], false],
        ["environment", ["n_uavs"], false],
        ["algo-cmd-maddpg", ["memory_size"], true],
      ],
    );
    const single = sections(schema, ["cmd-maddpg"]);
    assert.equal(single[2]?.disabled, undefined);
    assert.equal(sections(schema, ["maddpg"])[2]?.disabled, "only for cmd-maddpg");
  });

  test("seed lists", () => {
    assert.deepEqual(seedList(3, 4), [3, 4, 5, 6]);
  });
});
