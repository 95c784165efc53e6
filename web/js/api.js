// Talking to the service that served this page (same origin: nothing else is contacted).

const KEY_STORE = "fovea.apiKey";

/** The API key entered on this tab (sessionStorage), or "". */
export function apiKey() {
  try {
    return sessionStorage.getItem(KEY_STORE) || "";
  } catch (e) {
    return "";
  }
}

/** Remembers the API key for this tab ("" forgets it). */
export function setApiKey(key) {
  try {
    if (key) sessionStorage.setItem(KEY_STORE, key);
    else sessionStorage.removeItem(KEY_STORE);
  } catch (e) {
    /* storage disabled: the key is still used from the field */
  }
}

/** Wires an API-key input (and its form) to the stored key. */
export function bindKeyInput(input) {
  input.value = apiKey();
  input.addEventListener("change", () => setApiKey(input.value.trim()));
  if (input.form) {
    input.form.addEventListener("submit", (e) => {
      e.preventDefault();
      setApiKey(input.value.trim());
    });
  }
}

/** GETs JSON from the service. */
export async function getJson(path) {
  const r = await fetch(path, { headers: { accept: "application/json" } });
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

/** Parses `Server-Timing` (`queue;dur=0.1, kernel;dur=11`) into `[{name, dur, desc}]`. */
export function parseServerTiming(header) {
  if (!header) return [];
  return header
    .split(",")
    .map((part) => {
      const [name, ...params] = part.trim().split(";");
      const entry = { name: name.trim(), dur: null, desc: "" };
      for (const p of params) {
        const [k, v] = p.trim().split("=");
        if (k === "dur") entry.dur = Number(v);
        if (k === "desc") entry.desc = (v || "").replace(/^"|"$/g, "");
      }
      return entry;
    })
    .filter((e) => e.name);
}

/**
 * POSTs a JSON body to an operation. Returns `{status, ok, headers, json, text, ms}`; the body
 * is parsed as JSON when it is JSON (answers and problem+json errors alike).
 */
export async function postJson(path, body) {
  const headers = { "content-type": "application/json", accept: "application/json" };
  const key = apiKey();
  if (key) headers.authorization = `Bearer ${key}`;
  const t0 = performance.now();
  const r = await fetch(path, { method: "POST", headers, body: JSON.stringify(body) });
  const text = await r.text();
  const ms = performance.now() - t0;
  let json = null;
  const type = r.headers.get("content-type") || "";
  if (/json/.test(type)) {
    try {
      json = JSON.parse(text);
    } catch (e) {
      json = null;
    }
  }
  return { status: r.status, ok: r.ok, headers: r.headers, json, text, ms, type };
}

/** Single-quotes a string for a POSIX shell. */
export function shQuote(s) {
  return `'${String(s).replace(/'/g, `'\\''`)}'`;
}

/**
 * The `curl` command that sends what the page sent: the body is saved as `request.json` (the
 * page offers it for download) unless it is short enough to inline.
 */
export function curlCommand(path, body, inlineLimit = 600) {
  const url = new URL(path, location.href).href;
  const text = JSON.stringify(body);
  const parts = ["curl -sS -X POST", shQuote(url), "-H 'Content-Type: application/json'"];
  if (apiKey()) parts.push(`-H "Authorization: Bearer $FOVEA_API_KEY"`);
  parts.push(text.length <= inlineLimit ? `--data ${shQuote(text)}` : "--data @request.json");
  return { command: parts.join(" \\\n  "), inline: text.length <= inlineLimit };
}

/** A copy of a JSON value with long base64 strings shortened, for display. */
export function abbreviate(value, limit = 80) {
  if (typeof value === "string") {
    return value.length > limit ? `${value.slice(0, 24)}… (${value.length} characters of base64)` : value;
  }
  if (Array.isArray(value)) {
    const items = value.slice(0, 200).map((v) => abbreviate(v, limit));
    if (value.length > 200) items.push(`… ${value.length - 200} more`);
    return items;
  }
  if (value && typeof value === "object") {
    const out = {};
    for (const [k, v] of Object.entries(value)) out[k] = abbreviate(v, limit);
    return out;
  }
  return value;
}

/** Pretty JSON whose innermost arrays of numbers stay on one line. */
export function prettyJson(value) {
  const text = JSON.stringify(value, null, 2);
  return text.replace(/\[\s+([-\d.eE+,\s]*?)\s+\]/g, (m, inner) => `[${inner.split(/,\s*/).join(", ")}]`);
}
