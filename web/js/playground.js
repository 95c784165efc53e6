// The playground: pick an operation from /v1/ops, fill the form generated from its request
// schema, run it, see the inputs and the outputs side by side. Generic over /v1/ops: nothing
// here names an operation.

import * as S from "./schema.js";
import { decodeFile, decodeOutput, decodeRaw, fromBase64, toBase64 } from "./decode.js";
import { picture, canvasOf, legendBar, overlays, boundariesOver, drawLabelEdges, rgbaOf, fmt } from "./render.js";
import { getJson, postJson, parseServerTiming, curlCommand, abbreviate, prettyJson, bindKeyInput, apiKey } from "./api.js";
import { sampleOptions, sampleOf, sampleBytes } from "./samples.js";
import { $, h, short } from "./dom.js";

const state = {
  ops: [],
  doc: null,
  op: null,
  fields: [], // {name, kind, schema, required, get(), set(), error element, control}
  running: false,
  urls: [],
  // Bumped by every selectOp: work of an earlier pick that is still awaiting (decoding its
  // example images) stops instead of writing over the later one.
  generation: 0,
};

const FIELD_PREFIX = "f-";

function familyOf(path) {
  const parts = path.split("/").filter(Boolean);
  return parts.length > 2 ? parts[1] : parts[0] || "";
}

function opDoc(path) {
  const item = state.doc && state.doc.paths ? state.doc.paths[path] : null;
  return item ? item.post || null : null;
}

/** The 200 answer schema's properties from the document (for field descriptions). */
function answerProps(path) {
  const op = opDoc(path);
  try {
    const schema = op.responses["200"].content["application/json"].schema;
    return S.objectFields(schema, state.doc).properties;
  } catch (e) {
    return {};
  }
}

// ---------------------------------------------------------------- image inputs

async function imageValueFromBytes(bytes, type, label) {
  let img = null;
  try {
    img = await decodeFile(bytes, type);
  } catch (e) {
    img = null;
  }
  return { wire: { data: toBase64(bytes) }, img, label, bytes: bytes.length };
}

async function imageValueFromWire(wire, label) {
  let img = null;
  try {
    if (wire && typeof wire.data === "string") img = await decodeFile(fromBase64(wire.data), "");
    else if (wire && typeof wire.raw === "string") img = decodeRaw(fromBase64(wire.raw), wire.width, wire.height, wire.channels);
  } catch (e) {
    img = null;
  }
  return { wire, img, label, bytes: wire ? (wire.data || wire.raw || "").length : 0 };
}

async function imageValueFromSample(value) {
  const found = sampleOf(value);
  if (!found) return null;
  const url = found.sample.files[found.index];
  const { bytes, type } = await sampleBytes(url);
  const name = url.split("/").pop();
  return imageValueFromBytes(bytes, type, `sample ${name}`);
}

function previewOf(v) {
  if (!v) return h("p", { class: "muted", text: "no image" });
  const fig = h("figure", { class: "thumb" });
  if (v.img) {
    const c = canvasOf(rgbaOf(v.img), v.img.width, v.img.height, Math.max(1, Math.floor(96 / Math.max(v.img.width, v.img.height))));
    c.setAttribute("role", "img");
    c.setAttribute("aria-label", `preview of ${v.label}`);
    fig.append(c);
  }
  const size = v.img ? `${v.img.width} × ${v.img.height}, ${v.img.channels} ch` : "no preview";
  fig.append(h("figcaption", { text: `${v.label} (${size})` }));
  return fig;
}

function imageControl(field, id, multiple) {
  const { name } = field;
  let values = [];
  // Loads finish out of order (arrowing through the sample list fires one change per option):
  // only the newest load of a single-image control may set its value.
  let generation = 0;
  const preview = h("div", { class: "previews", "aria-live": "polite" });
  const render = () => {
    preview.replaceChildren(...(values.length ? values.map(previewOf) : [previewOf(null)]));
  };
  const setValues = (vs) => {
    values = vs.filter(Boolean);
    render();
  };
  const file = h("input", {
    type: "file",
    id,
    accept: "image/png,image/jpeg,.png,.jpg,.jpeg,.pgm,.ppm,.pnm,.pfm",
    multiple: multiple || null,
    "aria-describedby": `${id}-hint ${id}-err`,
  });
  const readFiles = async (files) => {
    const mine = multiple ? generation : ++generation;
    const vs = [];
    for (const f of files) vs.push(await imageValueFromBytes(new Uint8Array(await f.arrayBuffer()), f.type, f.name));
    if (mine !== generation) return;
    setValues(multiple ? values.filter((v) => !v.example).concat(vs) : vs.slice(0, 1));
    sample.value = "";
  };
  file.addEventListener("change", () => readFiles([...file.files]));
  const sample = h(
    "select",
    { id: `${id}-sample`, "aria-describedby": `${id}-hint` },
    h("option", { value: "", text: multiple ? "add a bundled sample…" : "choose a bundled sample…" }),
    sampleOptions().map((o) => h("option", { value: o.value, text: o.text })),
  );
  sample.addEventListener("change", async () => {
    if (!sample.value) return;
    const found = sampleOf(sample.value);
    if (multiple) {
      const vs = [];
      for (let i = 0; i < found.sample.files.length; i++) vs.push(await imageValueFromSample(`${found.sample.id}:${i}`));
      setValues(values.concat(vs));
      sample.value = "";
    } else {
      const mine = ++generation;
      const v = await imageValueFromSample(sample.value);
      if (mine !== generation) return;
      setValues([v]);
      pairPartner(field, found);
    }
  });
  const drop = h(
    "div",
    { class: "drop" },
    h("span", { text: multiple ? "Drop image files here, or " : "Drop an image file here, or " }),
    h("label", { for: id, class: "linklike", text: multiple ? "choose files" : "choose a file" }),
    file,
  );
  for (const ev of ["dragenter", "dragover"]) {
    drop.addEventListener(ev, (e) => {
      e.preventDefault();
      drop.classList.add("over");
    });
  }
  for (const ev of ["dragleave", "drop"]) drop.addEventListener(ev, () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault();
    const files = [...(e.dataTransfer ? e.dataTransfer.files : [])];
    if (files.length) readFiles(files);
  });
  const clear = h("button", { type: "button", class: "small", text: "Clear" });
  clear.addEventListener("click", () => {
    generation += 1;
    setValues([]);
  });
  render();
  field.get = () => (multiple ? (values.length ? values.map((v) => v.wire) : undefined) : values[0] ? values[0].wire : undefined);
  field.set = async (v) => {
    if (v === undefined || v === null) {
      generation += 1;
      return setValues([]);
    }
    if (multiple && Array.isArray(v)) {
      const vs = [];
      for (let i = 0; i < v.length; i++) vs.push(await imageValueFromWire(v[i], `documented example ${i + 1}`));
      vs.forEach((x) => (x.example = true));
      return setValues(vs);
    }
    const mine = ++generation;
    const x = await imageValueFromWire(v, "documented example");
    if (mine !== generation) return;
    x.example = true;
    setValues([x]);
  };
  field.setSample = async (value) => {
    sample.value = value;
    const mine = ++generation;
    const v = await imageValueFromSample(value);
    if (mine !== generation) return;
    setValues([v]);
  };
  field.images = () => values.filter((v) => v.img).map((v, i) => ({ name: multiple ? `${name}[${i}]` : name, img: v.img }));
  field.control = file;
  return h("div", { class: "image-input" }, drop, h("label", { class: "sample-label", for: `${id}-sample`, text: "Sample" }), sample, clear, preview);
}

/** Picking one view of a pair fills the neighbouring image field with the other view. */
function pairPartner(field, found) {
  const files = found.sample.files;
  if (files.length !== 2) return;
  const images = state.fields.filter((f) => f.kind === "image");
  const i = images.indexOf(field);
  if (i < 0) return; // the operation changed while the sample was loading
  const other = found.index === 0 ? images[i + 1] : images[i - 1];
  if (other && other.setSample) other.setSample(`${found.sample.id}:${1 - found.index}`);
}

// ---------------------------------------------------------------- other controls

function scalarControl(field, id, describedBy) {
  const { kind, schema, required } = field;
  const s = S.unwrap(schema).schema;
  const dflt = S.defaultText(schema);
  let control;
  if (kind === "enum" || kind === "boolean") {
    const values = kind === "enum" ? s.enum : [true, false];
    control = h(
      "select",
      { id, "aria-describedby": describedBy },
      !required || kind === "boolean" ? h("option", { value: "", text: required ? "choose…" : dflt ? `(default: ${dflt})` : "(default)" }) : null,
      values.map((v) => h("option", { value: JSON.stringify(v), text: String(v) })),
    );
    field.get = () => (control.value === "" ? undefined : JSON.parse(control.value));
    field.set = (v) => {
      control.value = v === undefined || v === null ? "" : JSON.stringify(v);
    };
  } else if (kind === "integer" || kind === "number") {
    control = h("input", {
      id,
      type: "number",
      inputmode: kind === "integer" ? "numeric" : "decimal",
      step: kind === "integer" ? "1" : "any",
      min: s.minimum !== undefined ? String(s.minimum) : null,
      max: s.maximum !== undefined ? String(s.maximum) : null,
      placeholder: dflt ? `default ${dflt}` : required ? "" : "default",
      "aria-describedby": describedBy,
    });
    field.get = () => {
      const t = control.value.trim();
      if (t === "") return undefined;
      const n = Number(t);
      if (!Number.isFinite(n)) throw new Error("not a number");
      return n;
    };
    field.set = (v) => {
      control.value = v === undefined || v === null ? "" : String(v);
    };
  } else if (kind === "string") {
    control = h("input", { id, type: "text", placeholder: dflt ? `default ${dflt}` : "", "aria-describedby": describedBy });
    field.get = () => (control.value === "" ? undefined : control.value);
    field.set = (v) => {
      control.value = v === undefined || v === null ? "" : String(v);
    };
  } else {
    control = h("textarea", {
      id,
      rows: "3",
      spellcheck: "false",
      placeholder: `JSON: ${S.typeText(schema)}${dflt ? ` (default ${dflt})` : ""}`,
      "aria-describedby": describedBy,
    });
    field.get = () => {
      const t = control.value.trim();
      if (t === "") return undefined;
      try {
        return JSON.parse(t);
      } catch (e) {
        throw new Error(`not valid JSON (${e.message})`);
      }
    };
    field.set = (v) => {
      control.value = v === undefined || v === null ? "" : prettyJson(v);
      control.rows = String(Math.min(10, Math.max(2, control.value.split("\n").length)));
    };
  }
  field.control = control;
  return control;
}

function fieldHint(field) {
  const { kind, schema } = field;
  const s = S.unwrap(schema).schema;
  const parts = [];
  parts.push(kind === "image" ? "image file" : kind === "images" ? "list of image files" : S.typeText(schema));
  const range = S.rangeText(schema);
  if (range) parts.push(`range ${range}`);
  if (s.type === "array") {
    const it = S.itemsText(s);
    if (it) parts.push(it);
  }
  const dflt = S.defaultText(schema);
  if (dflt && !field.required) parts.push(`default ${dflt}`);
  return parts.join(" · ");
}

function buildForm(op) {
  const form = $("#fields");
  form.replaceChildren();
  state.fields = [];
  for (const param of pathParams(op.path)) {
    const field = { name: param.name, kind: "path", schema: param.schema, required: true, example: param.example };
    const id = `${FIELD_PREFIX}path-${param.name}`;
    const err = h("p", { class: "field-error", id: `${id}-err`, hidden: true });
    field.error = err;
    const s = S.unwrap(param.schema, state.doc).schema;
    const control = s.enum
      ? h("select", { id, "aria-describedby": `${id}-hint ${id}-err` }, s.enum.map((v) => h("option", { value: String(v), text: String(v) })))
      : h("input", { id, type: "text", spellcheck: "false", "aria-describedby": `${id}-hint ${id}-err` });
    field.control = control;
    field.get = () => (control.value === "" ? undefined : control.value);
    field.set = (v) => {
      control.value = v === undefined || v === null ? "" : String(v);
    };
    const hint = h("p", { class: "hint", id: `${id}-hint` }, h("span", { class: "type", text: `path parameter · ${S.typeText(param.schema, state.doc)}` }), param.description ? [" — ", short(param.description)] : "");
    field.wrap = h("div", { class: "field", "data-field": `path:${param.name}` }, h("label", { for: id }, h("code", { text: `{${param.name}}` }), " ", h("span", { class: "req", text: "in the path" })), control, hint, err);
    state.fields.push(field);
    form.append(field.wrap);
  }
  const { properties, required } = S.objectFields(op.request);
  const names = Object.keys(properties);
  // Required first, images first within each group, then the rest in the schema's order.
  const order = (n) => (required.includes(n) ? 0 : 2) + (["image", "images"].includes(S.fieldKind(properties[n])) ? 0 : 1);
  names.sort((a, b) => order(a) - order(b));
  const optional = [];
  for (const name of names) {
    const schema = properties[name];
    const kind = S.fieldKind(schema);
    const field = { name, kind, schema, required: required.includes(name) };
    const id = FIELD_PREFIX + name;
    const desc = S.describe(schema);
    const err = h("p", { class: "field-error", id: `${id}-err`, hidden: true });
    field.error = err;
    const hint = h("p", { class: "hint", id: `${id}-hint` }, h("span", { class: "type", text: fieldHint(field) }), desc ? [" — ", short(desc)] : "");
    const badge = field.required ? h("span", { class: "req", text: "required" }) : h("span", { class: "opt", text: "optional" });
    let wrap;
    if (kind === "image" || kind === "images") {
      const control = imageControl(field, id, kind === "images");
      wrap = h("fieldset", { class: "field image-field", "data-field": name }, h("legend", {}, h("code", { text: name }), " ", badge), hint, control, err);
    } else {
      const control = scalarControl(field, id, `${id}-hint ${id}-err`);
      wrap = h("div", { class: "field", "data-field": name }, h("label", { for: id }, h("code", { text: name }), " ", badge), control, hint, err);
    }
    field.wrap = wrap;
    state.fields.push(field);
    if (field.required) form.append(wrap);
    else optional.push(wrap);
  }
  if (optional.length) {
    const setByExample = state.fields.some((f) => !f.required && op.example && op.example[f.name] !== undefined);
    form.append(
      h(
        "details",
        { class: "optional", open: setByExample || optional.length <= 4 ? true : null },
        h("summary", { text: `Optional parameters (${optional.length}); left empty, each takes its default` }),
        optional,
      ),
    );
  }
  const rules = S.crossRules(op.request);
  $("#rules").replaceChildren(...rules.map((r) => h("li", {}, `Give ${r.kind}: `, ...r.fields.flatMap((f, i) => [i ? ", " : "", h("code", { text: f })]))));
  $("#rules-box").hidden = rules.length === 0;
}

async function fillExample(op, generation = state.generation) {
  for (const f of state.fields) {
    const v = f.kind === "path" ? f.example : op.example ? op.example[f.name] : undefined;
    await f.set(v);
    if (generation !== state.generation) return false;
  }
  clearErrors();
  return true;
}

function clearErrors() {
  for (const f of state.fields) {
    f.error.hidden = true;
    f.error.textContent = "";
    if (f.control) f.control.removeAttribute("aria-invalid");
    f.wrap.classList.remove("invalid");
  }
  const box = $("#error-summary");
  box.hidden = true;
  box.replaceChildren();
}

function fieldError(name, message) {
  const top = String(name || "").split(/[.[]/)[0];
  const f = state.fields.find((x) => x.name === top);
  if (!f) return false;
  f.error.hidden = false;
  f.error.textContent = f.error.textContent ? `${f.error.textContent}; ${message}` : `${name}: ${message}`;
  if (f.control) f.control.setAttribute("aria-invalid", "true");
  f.wrap.classList.add("invalid");
  const details = f.wrap.closest("details");
  if (details) details.open = true;
  return true;
}

function showProblem(status, problem, fallbackText) {
  const box = $("#error-summary");
  const title = problem && problem.title ? `${status} ${problem.title}` : `HTTP ${status}`;
  const detail = problem && problem.detail ? problem.detail : fallbackText || "";
  const items = [];
  const errors = problem && Array.isArray(problem.errors) ? problem.errors : [];
  for (const e of errors) {
    const placed = fieldError(e.field, e.message);
    const link = placed ? h("a", { href: `#${FIELD_PREFIX}${String(e.field).split(/[.[]/)[0]}`, text: e.field }) : h("code", { text: e.field || "request" });
    items.push(h("li", {}, link, `: ${e.message}`));
  }
  const extra = [];
  if (status === 401) extra.push(h("p", { text: "This server needs an API key: enter it in the API key field at the top." }));
  if (problem && problem.request_id) extra.push(h("p", { class: "muted", text: `request id ${problem.request_id}` }));
  box.replaceChildren(h("h3", { text: title }), h("p", { class: "detail", text: detail }), items.length ? h("ul", {}, items) : "", ...extra);
  box.hidden = false;
  box.focus();
}

// ---------------------------------------------------------------- running

function collectBody() {
  const body = {};
  const params = {};
  const problems = [];
  for (const f of state.fields) {
    try {
      const v = f.get();
      if (f.kind === "path") {
        if (v === undefined) problems.push([f.name, "the path needs a value"]);
        else params[f.name] = v;
      } else if (v !== undefined) body[f.name] = v;
      else if (f.required && (f.kind === "image" || f.kind === "images")) problems.push([f.name, "pick an image (a file, a drop or a sample)"]);
    } catch (e) {
      problems.push([f.name, e.message]);
    }
  }
  const path = state.op.path.replace(/\{([^}]+)\}/g, (m, n) => encodeURIComponent(params[n] ?? m));
  return { body, problems, path };
}

/**
 * The path parameters of an operation (`/v1/infer/{model}`): from the document's `parameters`
 * (`in: path`) where it has them, else from the braces of the path.
 */
function pathParams(path) {
  const names = [...path.matchAll(/\{([^}]+)\}/g)].map((m) => m[1]);
  const declared = ((opDoc(path) || {}).parameters || []).map((p) => S.deref(p, state.doc)).filter((p) => p.in === "path");
  return names.map((name) => {
    const p = declared.find((d) => d.name === name) || {};
    const schema = p.schema || { type: "string" };
    const u = S.unwrap(schema, state.doc).schema;
    const named = p.examples ? Object.values(p.examples).map((e) => S.deref(e, state.doc).value)[0] : undefined;
    const example = p.example ?? named ?? u.example ?? (u.examples ? u.examples[0] : undefined) ?? u.default ?? (u.enum ? u.enum[0] : undefined);
    return { name, schema, description: p.description || "", example };
  });
}

function findImages(value, prefix, out, depth = 0) {
  if (!value || typeof value !== "object" || depth > 3) return out;
  if (!Array.isArray(value) && typeof value.encoding === "string" && typeof value.data === "string" && value.width) {
    out.push({ name: prefix, obj: value });
    return out;
  }
  if (Array.isArray(value)) value.forEach((v, i) => findImages(v, `${prefix}[${i}]`, out, depth + 1));
  else for (const [k, v] of Object.entries(value)) findImages(v, prefix ? `${prefix}.${k}` : k, out, depth + 1);
  return out;
}

function revoke() {
  for (const u of state.urls) URL.revokeObjectURL(u);
  state.urls = [];
}

function download(text, name, label) {
  const url = URL.createObjectURL(new Blob([text], { type: "application/json" }));
  state.urls.push(url);
  return h("a", { href: url, download: name, class: "download", text: label });
}

function figure(title, canvas, notes, kind) {
  canvas.setAttribute("role", "img");
  canvas.setAttribute("aria-label", title);
  const readout = h("span", { class: "readout muted" });
  const save = h("button", { type: "button", class: "small save", text: "Save as PNG", "aria-label": `save ${title} as PNG` });
  save.addEventListener("click", () => {
    // Images at their own size; overlays as drawn.
    let src = canvas;
    const scale = Number(canvas.dataset.scale) || 1;
    if (kind !== "overlay" && scale > 1) {
      src = document.createElement("canvas");
      src.width = Number(canvas.dataset.width);
      src.height = Number(canvas.dataset.height);
      const ctx = src.getContext("2d");
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(canvas, 0, 0, src.width, src.height);
    }
    src.toBlob((blob) => {
      if (!blob) return;
      const url = URL.createObjectURL(blob);
      const a = h("a", { href: url, download: `${title.replace(/[^A-Za-z0-9_.-]+/g, "_")}.png` });
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    }, "image/png");
  });
  return { fig: h("figure", { class: `result ${kind || ""}` }, canvas, h("figcaption", {}, h("strong", { text: title }), notes, h("div", { class: "tools" }, save, readout))), readout };
}

function attachReadout(canvas, img, readout, field) {
  canvas.addEventListener("mousemove", (e) => {
    const r = canvas.getBoundingClientRect();
    const x = Math.floor(((e.clientX - r.left) / r.width) * img.width);
    const y = Math.floor(((e.clientY - r.top) / r.height) * img.height);
    if (x < 0 || y < 0 || x >= img.width || y >= img.height) return;
    const i = y * img.width + x;
    let v;
    if (field) v = [field[i]];
    else if (img.ints && img.encoding === "png16") v = Array.from(img.ints.subarray(i * img.channels, (i + 1) * img.channels));
    else v = Array.from(img.values.subarray(i * img.channels, (i + 1) * img.channels));
    readout.textContent = ` (${x}, ${y}) = ${v.map(fmt).join(", ")}`;
  });
  canvas.addEventListener("mouseleave", () => (readout.textContent = ""));
}

async function showAnswer(op, body, res) {
  const out = $("#outputs");
  const figs = [];
  const inputs = state.fields.flatMap((f) => (f.images ? f.images() : []));
  for (const inp of inputs) {
    const { fig, readout } = figure(`input ${inp.name}`, canvasOf(rgbaOf(inp.img), inp.img.width, inp.img.height), h("span", { class: "muted", text: ` ${inp.img.width} × ${inp.img.height}, ${inp.img.channels} ch` }), "input");
    attachReadout(fig.querySelector("canvas"), inp.img, readout);
    fig.dataset.input = inp.name;
    figs.push(fig);
  }
  const props = answerProps(op.path);
  const images = findImages(res.json, "", []);
  for (const { name, obj } of images) {
    const top = name.split(/[.[]/)[0];
    const desc = props[top] ? S.describe(props[top], state.doc) : "";
    let img;
    try {
      img = await decodeOutput(obj);
    } catch (e) {
      figs.push(h("p", { class: "muted", text: `${name}: could not decode (${e.message})` }));
      continue;
    }
    const pic = picture(img, top, desc);
    const canvas = canvasOf(pic.rgba, img.width, img.height);
    if (pic.edges) drawLabelEdges(canvas, pic.labels, img.width, img.height, pic.edges);
    const notes = h("span", { class: "muted", text: ` ${img.width} × ${img.height}, ${img.channels} ch, ${obj.encoding}: ${pic.note}` });
    const { fig, readout } = figure(`output ${name}`, canvas, notes, "output");
    fig.dataset.output = name;
    fig.dataset.kind = pic.kind;
    if (pic.legend) fig.querySelector("figcaption").append(legendBar(pic.legend));
    attachReadout(canvas, img, readout, pic.field);
    figs.push(fig);
    if (pic.labels) {
      const same = inputs.find((i) => i.img.width === img.width && i.img.height === img.height);
      if (same) {
        const { fig: f2 } = figure(`${name} boundaries over ${same.name}`, boundariesOver(pic.labels, same), "", "overlay");
        f2.dataset.output = `${name}:boundaries`;
        figs.push(f2);
      }
    }
  }
  for (const o of overlays(inputs, body, res.json)) {
    const { fig } = figure(o.title, o.canvas, "", "overlay");
    fig.dataset.overlay = o.kind;
    figs.push(fig);
  }
  out.replaceChildren(...figs);
  const json = abbreviate(res.json);
  $("#answer-json").textContent = prettyJson(json);
  $("#answer-download").replaceChildren(download(JSON.stringify(res.json, null, 2), "answer.json", "Download the whole answer (answer.json)"));
  return images.length;
}

function showTiming(res) {
  const header = res.headers.get("server-timing");
  const entries = parseServerTiming(header);
  const table = $("#timing");
  table.replaceChildren(
    h("caption", { text: "Server-Timing (milliseconds)" }),
    h("tr", {}, entries.map((e) => h("th", { scope: "col", text: e.name }))),
    h("tr", {}, entries.map((e) => h("td", { text: e.dur === null ? "" : fmt(e.dur) }))),
  );
  $("#timing-raw").textContent = header ? `Server-Timing: ${header}` : "no Server-Timing header";
  table.hidden = entries.length === 0;
}

function showCurl(path, body) {
  const { command, inline } = curlCommand(path, body);
  $("#curl").textContent = command;
  const links = $("#curl-links");
  links.replaceChildren(inline ? "" : download(JSON.stringify(body), "request.json", "Download request.json (the body the command sends)"));
  $("#request-json").textContent = prettyJson(abbreviate(body));
}

async function run(e) {
  if (e) e.preventDefault();
  if (state.running || !state.op) return;
  const op = state.op;
  clearErrors();
  const { body, problems, path } = collectBody();
  const status = $("#status");
  if (problems.length) {
    showProblem("not sent", { title: "the form has errors", detail: "Nothing was sent; fix these first.", errors: problems.map(([field, message]) => ({ field, message })) });
    status.textContent = "Not sent: the form has errors.";
    return;
  }
  state.running = true;
  $("#run").disabled = true;
  $("#results").setAttribute("aria-busy", "true");
  status.textContent = `Running ${path}…`;
  revoke();
  showCurl(path, body);
  try {
    const res = await postJson(path, body);
    showTiming(res);
    $("#results").dataset.status = String(res.status);
    if (!res.ok) {
      $("#outputs").replaceChildren();
      $("#answer-json").textContent = res.json ? prettyJson(res.json) : res.text;
      $("#answer-download").replaceChildren();
      showProblem(res.status, res.json, res.text);
      status.textContent = `Error ${res.status}: ${res.json && res.json.detail ? res.json.detail : res.text}`;
    } else {
      const n = await showAnswer(op, body, res);
      status.textContent = `Done: ${res.status} in ${fmt(res.ms)} ms, ${n} output image${n === 1 ? "" : "s"}.`;
    }
  } catch (err) {
    showProblem("network", { title: "request failed", detail: String(err.message || err), errors: [] });
    status.textContent = `Request failed: ${err.message || err}`;
  } finally {
    state.running = false;
    $("#run").disabled = false;
    $("#results").removeAttribute("aria-busy");
  }
}

// ---------------------------------------------------------------- picking an operation

async function selectOp(path, { fill = true } = {}) {
  const op = state.ops.find((o) => o.path === path) || state.ops[0];
  if (!op) return;
  const generation = ++state.generation;
  state.op = op;
  $("#op").value = op.path;
  const url = new URL(location.href);
  url.searchParams.set("op", op.path);
  history.replaceState(null, "", url);
  const d = opDoc(op.path);
  $("#op-summary").textContent = op.summary;
  $("#op-description").replaceChildren(short(d && d.description ? d.description.split("\n\n")[0] : ""));
  $("#op-docs").href = `/docs#${S.anchorOf(op.path)}`;
  buildForm(op);
  if (fill && !(await fillExample(op, generation))) return;
  $("#outputs").replaceChildren();
  $("#answer-json").textContent = "";
  $("#answer-download").replaceChildren();
  $("#curl").textContent = "";
  $("#curl-links").replaceChildren();
  $("#timing").hidden = true;
  $("#timing-raw").textContent = "";
  $("#status").textContent = `${op.path} ready: the form holds its documented example.`;
  delete $("#results").dataset.status;
}

async function main() {
  bindKeyInput($("#api-key"));
  const status = $("#status");
  try {
    const [ops, doc] = await Promise.all([getJson("/v1/ops"), getJson("/openapi.json").catch(() => null)]);
    state.ops = ops.operations || [];
    state.doc = doc;
  } catch (e) {
    status.textContent = `Could not load /v1/ops: ${e.message}`;
    return;
  }
  const select = $("#op");
  const groups = new Map();
  for (const op of state.ops) {
    const fam = familyOf(op.path);
    if (!groups.has(fam)) groups.set(fam, h("optgroup", { label: fam }));
    groups.get(fam).append(h("option", { value: op.path, text: `${op.path} — ${op.summary}` }));
  }
  select.replaceChildren(...groups.values());
  select.addEventListener("change", () => selectOp(select.value));
  $("#example").addEventListener("click", () => fillExample(state.op));
  $("#form").addEventListener("submit", run);
  $("#form").addEventListener("keydown", (e) => {
    if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) run(e);
  });
  $("#copy-curl").addEventListener("click", async () => {
    try {
      await navigator.clipboard.writeText($("#curl").textContent);
      $("#status").textContent = "curl command copied.";
    } catch (e) {
      $("#status").textContent = "Could not copy: select the command and copy it by hand.";
    }
  });
  const wanted = new URL(location.href).searchParams.get("op");
  await selectOp(wanted && state.ops.some((o) => o.path === wanted) ? wanted : state.ops[0].path);
  document.body.dataset.ready = "true";
  if (apiKey()) $("#api-key-note").textContent = "A key is set for this tab.";
}

main();
