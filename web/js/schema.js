// JSON Schema helpers shared by the playground and the docs page.
//
// The service's schemas (the served /openapi.json and /v1/ops) use: `$ref` into
// `#/components/schemas`, optional fields as `type: [T, "null"]` or `oneOf: [{type: null}, X]`,
// images as `oneOf: [{data}, {raw, width, height, channels}]`, variants as `oneOf`, and
// cross-field rules as a top-level `allOf` of `not: {required: [a, b]}` (at most one of a, b)
// or `oneOf: [{required: [a]}, {required: [b]}]` (exactly one of a, b). Nothing here knows
// the list of operations.

/** Follows `$ref` (JSON pointers into `root`), keeping sibling keys such as `description`. */
export function deref(schema, root, depth = 0) {
  if (!schema || typeof schema !== "object" || !schema.$ref || depth > 16) return schema || {};
  const ref = schema.$ref;
  let target = null;
  if (ref.startsWith("#/") && root) {
    target = ref
      .slice(2)
      .split("/")
      .reduce((o, k) => (o ? o[k.replace(/~1/g, "/").replace(/~0/g, "~")] : undefined), root);
  }
  const { $ref, ...rest } = schema;
  const resolved = deref(target || {}, root, depth + 1);
  return { ...resolved, ...rest, description: rest.description || resolved.description };
}

/** The component name a `$ref` points to, if any. */
export function refName(schema) {
  return schema && schema.$ref ? schema.$ref.split("/").pop() : null;
}

function isNullSchema(s) {
  return s && (s.type === "null" || (Array.isArray(s.type) && s.type.length === 1 && s.type[0] === "null"));
}

/**
 * Strips the "may be null" wrapper: returns `{schema, nullable}` with `schema` the non-null
 * form (dereferenced, the outer description kept).
 */
export function unwrap(schema, root) {
  let s = deref(schema, root);
  let nullable = false;
  for (let i = 0; i < 4; i++) {
    const alts = s.oneOf || s.anyOf;
    if (alts && alts.some(isNullSchema)) {
      const rest = alts.filter((a) => !isNullSchema(a));
      nullable = true;
      if (rest.length === 1) {
        const inner = deref(rest[0], root);
        s = { ...inner, description: s.description || inner.description };
        continue;
      }
      const { oneOf, anyOf, ...keep } = s;
      s = { ...keep, oneOf: rest };
      break;
    }
    if (Array.isArray(s.type) && s.type.includes("null")) {
      const t = s.type.filter((x) => x !== "null");
      nullable = true;
      s = { ...s, type: t.length === 1 ? t[0] : t };
    }
    break;
  }
  return { schema: s, nullable };
}

/** Whether a (dereferenced) schema is an input image object. */
export function isImage(schema, root) {
  const s = unwrap(schema, root).schema;
  if (/^ImageInput$/.test(refName(schema) || "")) return true;
  const alts = (s.oneOf || []).map((a) => deref(a, root));
  return (
    alts.some((a) => a.properties && a.properties.data && a.properties.data.contentEncoding === "base64") &&
    alts.some((a) => a.properties && a.properties.raw)
  );
}

/** Whether a schema is an output image object (`{width, height, channels, encoding, data}`). */
export function isOutputImage(schema, root) {
  const s = unwrap(schema, root).schema;
  const p = s.properties || {};
  return !!(p.width && p.height && p.channels && p.encoding && p.data);
}

/**
 * What kind of form control a field needs: `image`, `images` (a list of images), `enum`,
 * `boolean`, `integer`, `number`, `string`, or `json` (anything structured: typed as JSON).
 */
export function fieldKind(schema, root) {
  const { schema: s } = unwrap(schema, root);
  if (isImage(s, root)) return "image";
  if (s.enum) return "enum";
  const t = Array.isArray(s.type) ? null : s.type;
  if (t === "array" && s.items && isImage(s.items, root)) return "images";
  if (t === "boolean" || t === "integer" || t === "number") return t;
  if (t === "string") return "string";
  return "json";
}

/** Formats a number of a schema bound (the f32 just above 0 reads as 0, as the server says). */
export function fmtNum(v) {
  if (typeof v !== "number") return String(v);
  if (v !== 0 && Math.abs(v) < 1e-30) return "0";
  if (Number.isInteger(v)) return String(v);
  const s = v.toPrecision(6);
  return String(Number(s));
}

/** The numeric range in interval notation, e.g. `(0, 100]`, or "" when unbounded. */
export function rangeText(schema, root) {
  const { schema: s } = unwrap(schema, root);
  const lo = s.exclusiveMinimum !== undefined ? ["(", s.exclusiveMinimum] : s.minimum !== undefined ? ["[", s.minimum] : null;
  const hi = s.exclusiveMaximum !== undefined ? [s.exclusiveMaximum, ")"] : s.maximum !== undefined ? [s.maximum, "]"] : null;
  if (!lo && !hi) return "";
  return `${lo ? lo[0] + fmtNum(lo[1]) : "(-∞"}, ${hi ? fmtNum(hi[0]) + hi[1] : "∞)"}`;
}

/** Item-count bounds of an array schema, as text (`2 to 16 items`), or "". */
export function itemsText(s) {
  if (s.minItems === undefined && s.maxItems === undefined) return "";
  if (s.minItems === s.maxItems) return `${s.minItems} items`;
  if (s.maxItems === undefined) return `at least ${s.minItems} items`;
  if (s.minItems === undefined) return `at most ${s.maxItems} items`;
  return `${s.minItems} to ${s.maxItems} items`;
}

/** The description of a field, looking into a `oneOf` wrapper when the outer one has none. */
export function describe(schema, root) {
  const s = deref(schema, root);
  if (s.description) return s.description;
  const u = unwrap(s, root).schema;
  if (u.description) return u.description;
  for (const a of s.oneOf || s.anyOf || []) {
    const d = deref(a, root).description;
    if (d) return d;
  }
  return "";
}

/**
 * The default of a field: the schema's `default` keyword, else the phrase after "default" in
 * its description (the service states defaults in prose: "default 3", "default `png16`").
 * Returns text, or "" when none is stated.
 */
export function defaultText(schema, root) {
  const s = deref(schema, root);
  const u = unwrap(s, root).schema;
  for (const x of [s, u]) if (x.default !== undefined && x.default !== null) return JSON.stringify(x.default);
  const desc = describe(s, root).replace(/\s+/g, " ");
  const marked = /`([^`]+)` \(default\)/.exec(desc);
  if (marked) return marked[1];
  const m = /(?:^|[(;,.]\s*|\s)(?<!its |the )default(?:s)?(?: is)?:?\s+(`[^`]+`|[^,;)]+?)(?=[,;)]|\.(?:\s|$)|$)/i.exec(desc);
  if (!m) return "";
  const text = m[1].trim();
  if (/^(png for images|the request|value)/i.test(text)) return "";
  return text.replace(/`/g, "");
}

/** A short type name for humans: `number`, `integer`, `image`, `[[number]]`, `enum`, ... */
export function typeText(schema, root, depth = 0) {
  const { schema: s } = unwrap(schema, root);
  if (depth > 6) return "…";
  if (isImage(s, root)) return "image";
  if (isOutputImage(s, root)) return "image";
  if (s.enum) return s.enum.map((v) => JSON.stringify(v)).join(" | ");
  const t = s.type;
  if (Array.isArray(t)) return t.join(" | ");
  if (t === "array") return `[${s.items ? typeText(s.items, root, depth + 1) : "any"}]`;
  if (t === "object" || s.properties) {
    const props = Object.keys(s.properties || {});
    return props.length ? `{${props.join(", ")}}` : "object";
  }
  if (s.oneOf || s.anyOf) return (s.oneOf || s.anyOf).map((a) => typeText(a, root, depth + 1)).join(" or ");
  if (t === "number" && s.format) return `number (${s.format})`;
  return t || "any";
}

/**
 * The cross-field rules of an object schema, as sentences: "at most one of `a`, `b`" from
 * `allOf: [{not: {required: [a, b]}}]`, "exactly one of `a`, `b`" from
 * `allOf: [{oneOf: [{required: [a]}, {required: [b]}]}]`.
 */
export function crossRules(schema, root) {
  const s = deref(schema, root);
  const rules = [];
  for (const part of s.allOf || []) {
    const p = deref(part, root);
    if (p.not && Array.isArray(p.not.required)) {
      rules.push({ kind: "at most one of", fields: p.not.required });
    } else if (p.oneOf && p.oneOf.every((a) => Array.isArray(a.required))) {
      rules.push({ kind: "exactly one of", fields: p.oneOf.flatMap((a) => a.required) });
    } else if (p.anyOf && p.anyOf.every((a) => Array.isArray(a.required))) {
      rules.push({ kind: "at least one of", fields: p.anyOf.flatMap((a) => a.required) });
    }
  }
  return rules;
}

/** The properties and required list of an object schema. */
export function objectFields(schema, root) {
  const s = unwrap(schema, root).schema;
  return { properties: s.properties || {}, required: s.required || [] };
}

/** The docs page's anchor of an operation path (`/v1/filter/gaussian` -> `op-v1-filter-gaussian`). */
export function anchorOf(path) {
  return "op-" + path.replace(/^\//, "").replace(/[^A-Za-z0-9]+/g, "-");
}
