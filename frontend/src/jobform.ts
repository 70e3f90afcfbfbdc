// The "New job" form, generated from the JSON schemas of the job kinds' params
// (GET /api/job-kinds): the fields, their defaults and limits, and reading the values back.
// Kept free of the page so it can be unit-tested; the server validates every value.

export type FieldKind =
  | "integer" | "number" | "text" | "choice" | "boolean"
  | "choices" // an array of enum values: checkboxes
  | "policy" | "policies" // "format": "policy": offered from GET /api/policies
  | "texts" // an array of free strings, comma-separated
  | "numbers" // an array of numbers, comma-separated
  | "object" // nested fields
  | "json"; // anything else: raw JSON

export interface FieldSpec {
  name: string;
  kind: FieldKind;
  required: boolean;
  nullable: boolean;
  default: unknown;
  description: string;
  min?: number;
  max?: number;
  /** the bound itself is refused (exclusiveMinimum / exclusiveMaximum) */
  exclusive?: { min: boolean; max: boolean };
  options?: string[];
  minItems?: number;
  maxItems?: number;
  fields?: FieldSpec[];
}

type Schema = Record<string, unknown>;

function deref(s: Schema, root: Schema): Schema {
  const ref = s.$ref;
  if (typeof ref !== "string" || !ref.startsWith("#/$defs/")) return s;
  const defs = (root.$defs ?? {}) as Record<string, Schema>;
  return { ...(defs[ref.slice("#/$defs/".length)] ?? {}), ...s, $ref: undefined };
}

/** The non-null branch of an `anyOf` with null, and whether null is allowed. */
function unwrapNull(s: Schema, root: Schema): { schema: Schema; nullable: boolean } {
  const any = s.anyOf as Schema[] | undefined;
  if (Array.isArray(any)) {
    const rest = any.filter((x) => x.type !== "null");
    if (rest.length === 1) {
      const { anyOf: _a, ...outer } = s;
      return { schema: { ...deref(rest[0], root), ...outer }, nullable: rest.length < any.length };
    }
  }
  return { schema: deref(s, root), nullable: false };
}

function kindOf(s: Schema, root: Schema): FieldKind {
  const items = s.items ? deref(s.items as Schema, root) : null;
  if (s.type === "integer") return "integer";
  if (s.type === "number") return "number";
  if (s.type === "boolean") return "boolean";
  if (s.type === "string") return Array.isArray(s.enum) ? "choice" : s.format === "policy" ? "policy" : "text";
  if (s.type === "array" && items) {
    if (items.type === "string" && Array.isArray(items.enum)) return "choices";
    if (items.type === "string") return items.format === "policy" ? "policies" : "texts";
    if (items.type === "integer" || items.type === "number") return "numbers";
  }
  if (s.type === "object" && s.properties) return "object";
  return "json";
}

/** The form's fields for one kind's params schema, in the schema's order. */
export function fieldsOf(schema: Schema, root: Schema = schema): FieldSpec[] {
  const props = (schema.properties ?? {}) as Record<string, Schema>;
  const required = new Set((schema.required ?? []) as string[]);
  return Object.entries(props).map(([name, raw]) => {
    const { schema: s, nullable } = unwrapNull(raw, root);
    const kind = kindOf(s, root);
    const spec: FieldSpec = {
      name, kind, nullable, required: required.has(name),
      default: raw.default, description: typeof s.description === "string" ? s.description : "",
    };
    const num = (k: string) => (typeof s[k] === "number" ? (s[k] as number) : undefined);
    if (kind === "integer" || kind === "number") {
      spec.min = num("minimum") ?? num("exclusiveMinimum");
      spec.max = num("maximum") ?? num("exclusiveMaximum");
      spec.exclusive = { min: num("exclusiveMinimum") !== undefined, max: num("exclusiveMaximum") !== undefined };
    }
    if (kind === "choice") spec.options = (s.enum as unknown[]).map(String);
    if (kind === "choices") spec.options = ((deref(s.items as Schema, root).enum ?? []) as unknown[]).map(String);
    if (kind === "choices" || kind === "policies" || kind === "texts" || kind === "numbers") {
      spec.minItems = num("minItems");
      spec.maxItems = num("maxItems");
    }
    if (kind === "object") spec.fields = fieldsOf(s, root);
    return spec;
  });
}

/**
 * A docstring's text (a kind's or a field's description, written for Python's docs) as
 * HTML: escaped, its ``code`` and `code` as <code>, its line breaks and indents as spaces.
 */
export function docHtml(text: string): string {
  const safe = text.replace(/\s+/g, " ").trim().replace(/[&<>"']/g, (ch) => `&#${ch.charCodeAt(0)};`);
  return safe.replace(/``([^`]+)``/g, "<code>$1</code>").replace(/`([^`]+)`/g, "<code>$1</code>");
}

/** A field's limits in words: "1–100", "> 0, ≤ 1", "1 to 16 of them". */
export function limitText(f: FieldSpec): string {
  const parts: string[] = [];
  if (f.kind === "integer" || f.kind === "number") {
    const lo = f.min, hi = f.max;
    if (lo !== undefined && hi !== undefined && !f.exclusive?.min && !f.exclusive?.max) parts.push(`${lo}–${hi}`);
    else {
      if (lo !== undefined) parts.push(`${f.exclusive?.min ? ">" : "≥"} ${lo}`);
      if (hi !== undefined) parts.push(`${f.exclusive?.max ? "<" : "≤"} ${hi}`);
    }
  }
  if (f.minItems !== undefined || f.maxItems !== undefined) {
    const lo = f.minItems ?? 0;
    parts.push(f.maxItems !== undefined ? `${lo} to ${f.maxItems} of them` : `at least ${lo}`);
  }
  if (f.nullable) parts.push("empty: none");
  return parts.join(", ");
}

/** What the form reads from the page, by field path ("fault.trial"); see readValues. */
export interface FormReader {
  text(path: string): string; // inputs and selects
  checked(path: string): boolean; // checkboxes (boolean fields, an object's "include")
  all(path: string): string[]; // the checked values of a checkbox group
}

/** Thrown for input the page itself cannot turn into JSON (a json field); the server checks the rest. */
export class FormError extends Error {}

function numberOrText(v: string): number | string {
  const n = Number(v);
  return v.trim() !== "" && Number.isFinite(n) ? n : v; // text goes to the server, which names the fault
}

/**
 * The params to send: an empty optional field is left out (the server's default applies) or
 * null where null is allowed; an empty required one is left out too, and the server says so.
 */
export function readValues(fields: FieldSpec[], form: FormReader, prefix = ""): Record<string, unknown> {
  const out: Record<string, unknown> = {};
  for (const f of fields) {
    const path = prefix + f.name;
    const empty = () => {
      if (f.nullable && !f.required) out[f.name] = null;
    };
    switch (f.kind) {
      case "integer":
      case "number":
      case "text":
      case "choice":
      case "policy": {
        const v = form.text(path);
        if (v.trim() === "") empty();
        else out[f.name] = f.kind === "integer" || f.kind === "number" ? numberOrText(v) : v;
        break;
      }
      case "boolean":
        out[f.name] = form.checked(path);
        break;
      case "choices":
      case "policies":
        out[f.name] = form.all(path);
        break;
      case "texts":
      case "numbers": {
        const v = form.text(path).split(",").map((x) => x.trim()).filter(Boolean);
        if (v.length || f.required) out[f.name] = f.kind === "numbers" ? v.map(numberOrText) : v;
        else empty();
        break;
      }
      case "object":
        if (f.nullable && !form.checked(`${path}.$include`)) empty();
        else out[f.name] = readValues(f.fields ?? [], form, `${path}.`);
        break;
      case "json": {
        const v = form.text(path);
        if (v.trim() === "") {
          empty();
          break;
        }
        try {
          out[f.name] = JSON.parse(v);
        } catch {
          throw new FormError(`${path}: not valid JSON`);
        }
        break;
      }
    }
  }
  return out;
}

/** The text an input starts with: the default, lists comma-separated, null as empty. */
export function initialText(f: FieldSpec): string {
  const d = f.default;
  if (d === null || d === undefined) return "";
  if (f.kind === "json") return JSON.stringify(d);
  if (Array.isArray(d)) return d.map(String).join(", ");
  return String(d);
}

/**
 * The field paths a 422 message names ("invalid evaluate params: seeds: Input should be …;
 * fault.trial: …"), so the form can mark them.
 */
export function namedFields(message: string, paths: string[]): string[] {
  const body = message.replace(/^invalid [\w-]+ params: /, "");
  const named = new Set(body.split("; ").map((part) => part.split(":")[0].trim()));
  return paths.filter((p) => [...named].some((n) => n === p || n.startsWith(`${p}.`)));
}

/**
 * The fields a refusal of the job (any 4xx) is about: the ones its message names as
 * "path: problem" (a 422 of the params' schema), the count over a quota ("trials 6000 is
 * over the limit of 5000 trials per job"; an evaluation's policies × fabrics × seeds), an
 * unknown seed list, and the fields holding a policy the message calls unknown or unfit.
 */
export function refusedFields(message: string, fields: FieldSpec[], params: Record<string, unknown>): string[] {
  const paths = fieldPaths(fields);
  const out = new Set(namedFields(message, paths));
  const has = (p: string) => paths.includes(p);
  const quota = /^(trials|count) \d+ is over the limit/.exec(message);
  if (quota && has(quota[1])) out.add(quota[1]);
  if (/^\d+ policies × \d+ fabrics × \d+ seeds = \d+ trials is over the limit/.test(message)) {
    for (const p of ["seeds", "policies", "fabrics"]) if (has(p)) out.add(p);
  }
  if (/^unknown seed list /.test(message) && has("seed_list")) out.add("seed_list");
  const named = [...message.matchAll(/'([^']+)'/g)].map((m) => m[1]);
  if (/\bpolic(y|ies)\b|decision=/.test(message)) {
    for (const f of fields) {
      if (f.kind !== "policy" && f.kind !== "policies") continue;
      const v = params[f.name];
      const values = Array.isArray(v) ? v.map(String) : typeof v === "string" ? [v] : [];
      if (values.some((x) => named.includes(x))) out.add(f.name);
    }
  }
  return paths.filter((p) => out.has(p));
}

/** Every field's path, nested ones included ("fault", "fault.trial"). */
export function fieldPaths(fields: FieldSpec[], prefix = ""): string[] {
  return fields.flatMap((f) => [prefix + f.name, ...fieldPaths(f.fields ?? [], `${prefix}${f.name}.`)]);
}
