import { describe, expect, it } from "vitest";
import { docHtml, fieldPaths, fieldsOf, FormError, type FormReader, initialText, limitText, namedFields, readValues, refusedFields } from "./jobform";

// GET /api/job-kinds' flatten schema, as the server sends it (pydantic, defaults filled in).
const FLATTEN = {
  $defs: {
    Fault: {
      additionalProperties: false, description: "A fault drill.", type: "object", title: "Fault", required: ["trial", "step"],
      properties: {
        trial: { maximum: 2147483647, minimum: 0, type: "integer" },
        step: { maximum: 2147483647, minimum: 0, type: "integer" },
        kind: { default: "nan", enum: ["nan", "unreachable"], type: "string" },
      },
    },
  },
  additionalProperties: false, type: "object", required: ["policy", "trials"],
  properties: {
    policy: { format: "policy", maxLength: 200, minLength: 1, pattern: "^[^\\x00]*$", type: "string" },
    trials: { maximum: 10000, minimum: 1, type: "integer" },
    fabric: { default: "I", enum: ["I", "II", "III", "IV"], type: "string" },
    max_ops: { default: 10, maximum: 100, minimum: 1, type: "integer" },
    fault: { anyOf: [{ $ref: "#/$defs/Fault" }, { type: "null" }], default: null },
  },
};

const TRAIN_BITS = {
  type: "object",
  properties: {
    sources: { items: { enum: ["human", "oracle"], type: "string" }, minItems: 1, type: "array", default: ["human", "oracle"] },
    pn_lr: { default: 0.001, exclusiveMinimum: 0, maximum: 1, type: "number" },
    crop_side: { anyOf: [{ maximum: 2048, minimum: 32, type: "integer" }, { type: "null" }], default: 160 },
    use_projection: { default: true, type: "boolean" },
    policies: { items: { format: "policy", type: "string" }, minItems: 1, maxItems: 16, type: "array" },
    extra: { type: "object", additionalProperties: true },
    collect_jobs: { items: { maximum: 2147483647, minimum: 1, type: "integer" }, minItems: 1, maxItems: 64, type: "array" },
  },
};

function reader(values: Record<string, string | boolean | string[]>): FormReader {
  return {
    text: (p) => (typeof values[p] === "string" ? (values[p] as string) : ""),
    checked: (p) => values[p] === true,
    all: (p) => (Array.isArray(values[p]) ? (values[p] as string[]) : []),
  };
}

describe("fieldsOf", () => {
  it("turns a kind's schema into fields with kinds, defaults and limits", () => {
    const f = fieldsOf(FLATTEN);
    expect(f.map((x) => [x.name, x.kind, x.required])).toEqual([
      ["policy", "policy", true], ["trials", "integer", true], ["fabric", "choice", false],
      ["max_ops", "integer", false], ["fault", "object", false],
    ]);
    expect(f[2].options).toEqual(["I", "II", "III", "IV"]);
    expect(f[3]).toMatchObject({ default: 10, min: 1, max: 100 });
    expect(f[4].nullable).toBe(true);
    expect(f[4].fields!.map((x) => x.name)).toEqual(["trial", "step", "kind"]);
    expect(fieldPaths(f)).toContain("fault.trial");
  });

  it("reads lists, exclusive bounds, nullable numbers, booleans and unknown shapes", () => {
    const f = Object.fromEntries(fieldsOf(TRAIN_BITS).map((x) => [x.name, x]));
    expect(f.sources).toMatchObject({ kind: "choices", options: ["human", "oracle"], minItems: 1 });
    expect(f.pn_lr).toMatchObject({ kind: "number", min: 0, exclusive: { min: true, max: false } });
    expect(f.crop_side).toMatchObject({ kind: "integer", nullable: true, min: 32, max: 2048, default: 160 });
    expect(f.use_projection.kind).toBe("boolean");
    expect(f.policies).toMatchObject({ kind: "policies", maxItems: 16 });
    expect(f.extra.kind).toBe("json");
    expect(f.collect_jobs).toMatchObject({ kind: "numbers", minItems: 1, maxItems: 64 });
    expect(limitText(f.pn_lr)).toBe("> 0, ≤ 1");
    expect(limitText(f.crop_side)).toBe("32–2048, empty: none");
    expect(limitText(f.policies)).toBe("1 to 16 of them");
    expect(initialText(f.sources)).toBe("human, oracle");
  });
});

describe("the cut piece and do no harm", () => {
  // flatten's shape and do_no_harm, as pydantic writes them (flatcell/jobs/params.py)
  const EPISODE_BITS = {
    type: "object",
    properties: {
      shape: { default: "square", description: "the cut piece", enum: ["square", "rectangle", "circle", "shirt-front"], title: "Shape", type: "string" },
      do_no_harm: { default: true, description: "stop a trial that keeps making the cloth worse", title: "Do No Harm", type: "boolean" },
    },
  };

  it("offers the shapes as a choice and do no harm as a checkbox, and sends both", () => {
    const f = fieldsOf(EPISODE_BITS);
    expect(f.map((x) => [x.name, x.kind, x.default])).toEqual([["shape", "choice", "square"], ["do_no_harm", "boolean", true]]);
    expect(f[0].options).toEqual(["square", "rectangle", "circle", "shirt-front"]);
    expect(readValues(f, reader({ shape: "circle", do_no_harm: false }))).toEqual({ shape: "circle", do_no_harm: false });
  });
});

describe("readValues", () => {
  const fields = fieldsOf(FLATTEN);

  it("sends numbers as numbers and leaves empty optional fields to the server's default", () => {
    const v = readValues(fields, reader({ policy: "random", trials: "3", fabric: "II", max_ops: "" }));
    expect(v).toEqual({ policy: "random", trials: 3, fabric: "II", fault: null });
  });

  it("sends what is not a number as typed, for the server to refuse by name", () => {
    expect(readValues(fields, reader({ policy: "random", trials: "3x" })).trials).toBe("3x");
  });

  it("includes a nested object only when asked", () => {
    const v = readValues(fields, reader({ policy: "random", trials: "1", "fault.$include": true, "fault.trial": "0", "fault.step": "1", "fault.kind": "unreachable" }));
    expect(v.fault).toEqual({ trial: 0, step: 1, kind: "unreachable" });
  });

  it("reads checkbox groups, booleans, a nullable number left empty and JSON", () => {
    const f = fieldsOf(TRAIN_BITS);
    const v = readValues(f, reader({ sources: ["oracle"], pn_lr: "0.01", crop_side: "", use_projection: false, policies: ["random", "learned/il@1"], extra: '{"a": 1}' }));
    expect(v).toEqual({ sources: ["oracle"], pn_lr: 0.01, crop_side: null, use_projection: false, policies: ["random", "learned/il@1"], extra: { a: 1 } });
    expect(() => readValues(f, reader({ extra: "{" }))).toThrow(FormError);
    expect(readValues(f, reader({ collect_jobs: "4, 5,x" })).collect_jobs).toEqual([4, 5, "x"]);
  });
});

describe("namedFields", () => {
  it("finds the fields a 422 message names", () => {
    const paths = fieldPaths(fieldsOf(FLATTEN));
    const msg = "invalid flatten params: trials: Input should be less than or equal to 10000; fault.trial: Field required";
    expect(namedFields(msg, paths)).toEqual(["trials", "fault", "fault.trial"]);
    expect(namedFields("invalid evaluate params: policies.0: unknown policy 'x'", ["policies", "seeds"])).toEqual(["policies"]);
    expect(namedFields("unknown seed list 'nope': add it first", paths)).toEqual([]);
  });
});

describe("refusedFields", () => {
  const flatten = fieldsOf(FLATTEN);
  const evaluate = fieldsOf({
    type: "object",
    properties: {
      policies: { items: { format: "policy", type: "string" }, minItems: 1, type: "array" },
      fabrics: { items: { enum: ["I", "II"], type: "string" }, type: "array" },
      seed_list: { default: "table2", type: "string" },
      seeds: { anyOf: [{ maximum: 5000, minimum: 1, type: "integer" }, { type: "null" }], default: null },
    },
  });

  it("marks the count a quota refuses", () => {
    const msg = "trials 6000 is over the limit of 5000 trials per job (FLATCELL_MAX_JOB_TRIALS): queue several smaller jobs, or ask the operator to raise the limit";
    expect(refusedFields(msg, flatten, { policy: "random", trials: 6000 })).toEqual(["trials"]);
    const product = "2 policies × 1 fabrics × 3000 seeds = 6000 trials is over the limit of 5000 trials per job (FLATCELL_MAX_JOB_TRIALS): …";
    expect(refusedFields(product, evaluate, {})).toEqual(["policies", "fabrics", "seeds"]);
  });

  it("marks the field holding a policy the server does not know, and an unknown seed list", () => {
    const msg = "unknown policy 'learned/gone@3': no trained checkpoint of that name and version";
    expect(refusedFields(msg, flatten, { policy: "learned/gone@3", trials: 1 })).toEqual(["policy"]);
    expect(refusedFields(msg, evaluate, { policies: ["random", "learned/gone@3"] })).toEqual(["policies"]);
    expect(refusedFields(msg, flatten, { policy: "random", trials: 1 })).toEqual([]);
    expect(refusedFields("unknown seed list 'nope': add it first", evaluate, {})).toEqual(["seed_list"]);
  });

  it("still marks what a 422 of the schema names", () => {
    const msg = "invalid flatten params: trials: Input should be less than or equal to 5000";
    expect(refusedFields(msg, flatten, { trials: 6000 })).toEqual(["trials"]);
  });
});

describe("docHtml", () => {
  it("shows a docstring's code as code, not as backticks, and escapes the rest", () => {
    expect(docHtml("Run a policy on `trials` seeded\n    starts")).toBe("Run a policy on <code>trials</code> seeded starts");
    expect(docHtml("``nan``: a <NaN> velocity")).toBe("<code>nan</code>: a &#60;NaN&#62; velocity");
    expect(docHtml("")).toBe("");
  });
});
