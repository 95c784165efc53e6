// The reference page: the served /openapi.json rendered as readable text. Every operation of
// the document (and of /v1/ops, should one be missing from the document) gets a section with
// its parameters (types, ranges, defaults, enums, examples), its answer, its error codes.

import * as S from "./schema.js";
import { getJson, abbreviate, prettyJson } from "./api.js";
import { $, h, prose, short } from "./dom.js";

/** Rows of a parameters table for the properties of an object schema (recursive). */
function paramRows(schema, root, depth, prefix, rows) {
  const { properties, required } = S.objectFields(schema, root);
  for (const [name, prop] of Object.entries(properties)) {
    const { schema: s, nullable } = S.unwrap(prop, root);
    const full = prefix ? `${prefix}.${name}` : name;
    const kind = S.isImage(prop, root) ? "image" : S.isOutputImage(prop, root) ? "output image" : null;
    const range = S.rangeText(prop, root);
    const items = s.type === "array" ? S.itemsText(s) : "";
    const itemRange = s.type === "array" && s.items ? S.rangeText(s.items, root) : "";
    const dflt = S.defaultText(prop, root);
    const desc = S.describe(prop, root);
    const enumValues = s.enum || (s.type === "array" && s.items && S.unwrap(s.items, root).schema.enum) || null;
    const example = s.example !== undefined ? s.example : s.examples ? s.examples[0] : prop.example;
    const rangeCell = [range, itemRange ? `each in ${itemRange}` : "", items].filter(Boolean).join("; ");
    const row = h(
      "tr",
      { class: depth ? `nested depth-${depth}` : null, "data-param": full },
      h("td", { class: "name" }, h("code", { text: name })),
      h("td", { class: "type" }, kind === "image" ? h("a", { href: "#images", text: "image" }) : kind || S.typeText(prop, root), nullable ? " | null" : ""),
      h("td", { text: required.includes(name) ? "required" : "optional" }),
      h("td", { text: rangeCell || "—" }),
      h("td", {}, dflt ? h("code", { text: dflt }) : "—"),
      h(
        "td",
        {},
        short(desc),
        enumValues ? h("div", {}, "One of: ", enumValues.flatMap((v, i) => [i ? ", " : "", h("code", { text: JSON.stringify(v) })])) : "",
        example !== undefined ? h("div", {}, "Example: ", h("code", { text: JSON.stringify(example) })) : "",
      ),
    );
    rows.push(row);
    if (depth >= 3 || kind) continue;
    // Nested structure: objects, arrays of objects, variants.
    const nestedOf = (x) => {
      const u = S.unwrap(x, root).schema;
      if (u.properties && !S.isImage(u, root) && !S.isOutputImage(u, root)) return [u];
      if (u.type === "array" && u.items) return nestedOf(u.items);
      if (u.oneOf || u.anyOf) return (u.oneOf || u.anyOf).flatMap(nestedOf);
      return [];
    };
    for (const n of nestedOf(prop)) paramRows(n, root, depth + 1, full, rows);
  }
  return rows;
}

function paramTable(schema, root, caption) {
  const rows = paramRows(schema, root, 0, "", []);
  if (!rows.length) return h("p", { class: "muted", text: "No fields." });
  return h(
    "table",
    { class: "params" },
    h("caption", { class: "muted", text: caption }),
    h("thead", {}, h("tr", {}, ["name", "type", "", "range", "default", "description"].map((t) => h("th", { scope: "col", text: t })))),
    h("tbody", {}, rows),
  );
}

function errorTable(responses) {
  const rows = Object.entries(responses || {}).map(([code, r]) =>
    h(
      "tr",
      { "data-status": code },
      h("td", {}, h("code", { text: code })),
      h("td", {}, short(r.description || "")),
      h("td", { class: "type", text: Object.keys(r.content || {}).join(", ") || "—" }),
    ),
  );
  return h(
    "table",
    { class: "params" },
    h("thead", {}, h("tr", {}, ["status", "meaning", "media types"].map((t) => h("th", { scope: "col", text: t })))),
    h("tbody", {}, rows),
  );
}

function opSection(path, method, op, doc, opsEntry) {
  const id = S.anchorOf(path);
  const sec = h("section", { class: "op", id, "aria-labelledby": `${id}-title`, "data-path": path });
  sec.append(
    h("h3", { id: `${id}-title` }, h("span", { class: "method", text: method.toUpperCase() }), h("code", { text: path })),
    h("p", { class: "summary", text: op.summary || (opsEntry && opsEntry.summary) || "" }),
  );
  if (op.description) sec.append(prose(op.description));
  if (method === "post") sec.append(h("p", {}, h("a", { href: `/?op=${encodeURIComponent(path)}`, text: "Try it in the playground" })));
  const params = (op.parameters || []).map((p) => S.deref(p, doc));
  if (params.length) {
    sec.append(
      h("h4", { text: "Parameters" }),
      h(
        "table",
        { class: "params" },
        h("thead", {}, h("tr", {}, ["name", "in", "type", "", "range", "description"].map((t) => h("th", { scope: "col", text: t })))),
        h(
          "tbody",
          {},
          params.map((p) =>
            h(
              "tr",
              { "data-param": `${p.in}:${p.name}` },
              h("td", { class: "name" }, h("code", { text: p.name })),
              h("td", { text: p.in || "" }),
              h("td", { class: "type", text: p.schema ? S.typeText(p.schema, doc) : "" }),
              h("td", { text: p.required ? "required" : "optional" }),
              h("td", { text: p.schema ? S.rangeText(p.schema, doc) || "—" : "—" }),
              h("td", {}, short(p.description || "")),
            ),
          ),
        ),
      ),
    );
  }
  const body = op.requestBody && op.requestBody.content ? op.requestBody.content["application/json"] : null;
  const reqSchema = body ? body.schema : opsEntry ? opsEntry.request : null;
  if (reqSchema) {
    sec.append(h("h4", { text: "Request body (application/json)" }), paramTable(reqSchema, doc, S.refName(reqSchema) || ""));
    const rules = S.crossRules(reqSchema, doc);
    if (rules.length) {
      sec.append(h("ul", { class: "rules" }, rules.map((r) => h("li", {}, `Give ${r.kind}: `, r.fields.flatMap((f, i) => [i ? ", " : "", h("code", { text: f })])))));
    }
    const other = op.requestBody ? Object.keys(op.requestBody.content).filter((t) => t !== "application/json") : [];
    if (other.length) sec.append(h("p", {}, "Also accepted: ", other.flatMap((t, i) => [i ? ", " : "", h("code", { text: t })])));
  }
  const example = (body && body.example) || (opsEntry && opsEntry.example);
  if (example) {
    sec.append(h("details", {}, h("summary", { text: "Example request (runs as written; base64 shortened here)" }), h("pre", { class: "json", tabindex: "0", text: prettyJson(abbreviate(example)) })));
  }
  const ok = op.responses && op.responses["200"];
  if (ok) {
    const types = Object.keys(ok.content || {});
    sec.append(h("h4", { text: "Answer (200)" }));
    if (types.length) sec.append(h("p", {}, "Media types: ", types.flatMap((t, i) => [i ? ", " : "", h("code", { text: t })])));
    const json = ok.content && ok.content["application/json"];
    if (json && json.schema && S.objectFields(json.schema, doc).properties && Object.keys(S.objectFields(json.schema, doc).properties).length) {
      sec.append(paramTable(json.schema, doc, S.refName(json.schema) || ""));
    }
    const heads = Object.entries(ok.headers || {}).map(([n, v]) => h("li", {}, h("code", { text: n }), ": ", short(S.deref(v, doc).description || "")));
    if (heads.length) sec.append(h("p", { text: "Headers:" }), h("ul", {}, heads));
  }
  const errs = Object.fromEntries(Object.entries(op.responses || {}).filter(([c]) => c !== "200"));
  if (Object.keys(errs).length) sec.append(h("h4", { text: "Errors" }), errorTable(errs));
  return sec;
}

async function main() {
  const status = $("#status");
  let doc;
  let ops = [];
  try {
    [doc, ops] = await Promise.all([getJson("/openapi.json"), getJson("/v1/ops").then((o) => o.operations || []).catch(() => [])]);
  } catch (e) {
    status.textContent = `Could not load /openapi.json: ${e.message}`;
    return;
  }
  const info = doc.info || {};
  document.title = `${info.title || "API"} reference`;
  $("#title").textContent = `${info.title || "API"} ${info.version || ""} reference`;
  const intro = $("#intro");
  intro.append(prose(info.description || ""));
  const schemes = doc.components && doc.components.securitySchemes ? doc.components.securitySchemes : {};
  for (const [name, s] of Object.entries(schemes)) {
    $("#auth").append(h("p", {}, h("code", { text: name }), ` (${s.type}${s.scheme ? ` ${s.scheme}` : ""}): `, short(s.description || ""), ". Send ", h("code", { text: "Authorization: Bearer <key>" }), " when the server was started with API keys; the playground has a field for it."));
  }
  const imageSchema = doc.components && doc.components.schemas ? doc.components.schemas.ImageInput : null;
  if (imageSchema) $("#images-in").append(paramTable({ type: "object", properties: Object.fromEntries((imageSchema.oneOf || []).map((v, i) => [S.deref(v, doc).title || `form ${i + 1}`, v])) }, doc, "ImageInput: one of"));
  const outSchema = doc.components && doc.components.schemas ? doc.components.schemas.ImageOutput : null;
  if (outSchema) $("#images-out").append(paramTable(outSchema, doc, "ImageOutput"));
  const problem = doc.components && doc.components.schemas ? doc.components.schemas.Problem : null;
  if (problem) $("#problem").append(paramTable(problem, doc, "Problem (application/problem+json)"));

  const byFamily = new Map();
  const sections = [];
  const gets = [];
  const seen = new Set();
  for (const [path, item] of Object.entries(doc.paths || {})) {
    for (const [method, op] of Object.entries(item)) {
      if (!op || typeof op !== "object" || !op.responses) continue;
      const entry = ops.find((o) => o.path === path);
      const sec = opSection(path, method, op, doc, entry);
      seen.add(path);
      if (method === "post") {
        const fam = path.split("/").filter(Boolean)[1] || "";
        if (!byFamily.has(fam)) byFamily.set(fam, []);
        byFamily.get(fam).push({ path, sec, summary: op.summary });
      } else gets.push({ path, sec, summary: op.summary });
    }
  }
  for (const o of ops) {
    if (seen.has(o.path)) continue;
    const fam = o.path.split("/").filter(Boolean)[1] || "";
    if (!byFamily.has(fam)) byFamily.set(fam, []);
    byFamily.get(fam).push({ path: o.path, sec: opSection(o.path, "post", { summary: o.summary }, doc, o), summary: o.summary });
  }
  const toc = $("#toc-ops");
  const body = $("#operations");
  for (const [fam, list] of [...byFamily.entries()].sort((a, b) => a[0].localeCompare(b[0]))) {
    list.sort((a, b) => a.path.localeCompare(b.path));
    const famId = `family-${fam}`;
    body.append(h("h2", { id: famId, text: fam }));
    toc.append(h("li", {}, h("a", { href: `#${famId}`, text: fam }), h("ul", {}, list.map((x) => h("li", {}, h("a", { href: `#${S.anchorOf(x.path)}`, title: x.summary || "", text: x.path.split("/").slice(3).join("/") || x.path }))))));
    for (const x of list) body.append(x.sec);
  }
  const other = $("#other-routes");
  for (const g of gets.sort((a, b) => a.path.localeCompare(b.path))) other.append(g.sec);
  $("#toc-other").append(...gets.map((g) => h("li", {}, h("a", { href: `#${S.anchorOf(g.path)}`, text: g.path }))));
  status.textContent = `${[...byFamily.values()].reduce((n, l) => n + l.length, 0)} operations, ${gets.length} other routes.`;
  document.body.dataset.ready = "true";
  if (location.hash) {
    const target = document.getElementById(location.hash.slice(1));
    if (target) target.scrollIntoView();
  }
}

main();
