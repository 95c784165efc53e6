// End-to-end tests of the playground (/) and the reference (/docs) in headless Chromium
// (Debian's /usr/bin/chromium driven by playwright-core), against the real fovea binary.
//
//   FOVEA_BIN      server binary (default ${CARGO_TARGET_DIR:-target}/debug/fovea, which
//                  `cargo test` builds; else .../release/fovea)
//   CHROMIUM       browser (default /usr/bin/chromium)
//   ARTIFACTS      screenshots (default ${CARGO_TARGET_DIR:-target}/browser-artifacts)
//
// Every request the page makes is recorded: none may go to a host other than the server's.

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { chromium } from "playwright-core";
import { arrowTo, artifacts, canvasStats, checkDecoders, KEY, root, run, runEveryExample, shiftTabTo, startServer, tabTo } from "./harness.mjs";

let server;
let keyed;
let browser;
const foreign = [];
let seen = 0;
const pageErrors = [];

before(async () => {
  fs.mkdirSync(artifacts, { recursive: true });
  server = await startServer();
  const keyFile = path.join(fs.mkdtempSync(path.join(os.tmpdir(), "fovea-keys-")), "keys");
  fs.writeFileSync(keyFile, `browser ${KEY}\n`);
  keyed = await startServer(["--api-keys", keyFile]);
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "fovea-chromium-"));
  browser = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: [
      "--headless",
      "--no-sandbox",
      "--disable-gpu",
      "--disable-quic",
      "--no-first-run",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
    ],
    viewport: { width: 1400, height: 1000 },
  });
  browser.on("request", (r) => {
    seen += 1;
    const u = new URL(r.url());
    if (u.protocol === "data:" || u.protocol === "blob:") return;
    if (u.hostname !== "127.0.0.1" && u.hostname !== "localhost") foreign.push(r.url());
  });
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.stop();
  if (keyed) keyed.stop();
});

async function open(url) {
  const page = await browser.newPage();
  page.on("pageerror", (e) => pageErrors.push(`${url}: ${e.message}`));
  page.on("console", (m) => {
    // A failed request (the 4xx the tests provoke) is logged by Chromium as an error; scripts'
    // own errors are page errors.
    if (m.type() === "error" && !/Failed to load resource/.test(m.text())) pageErrors.push(`${url}: ${m.text()}`);
  });
  await page.goto(url);
  await page.waitForSelector("body[data-ready]", { timeout: 20000 });
  return page;
}

test("gaussian on a bundled sample shows the output image at the input's size", async () => {
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  await page.selectOption("#f-image-sample", "home:0");
  await page.waitForFunction(() => /home\.jpg \(256 × 192/.test(document.querySelector('[data-field="image"] .previews').textContent));
  await page.fill("#f-sigma", "2");
  await run(page);
  const out = await canvasStats(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([out.width, out.height], [256, 192]);
  assert.ok(out.colours > 50, `a blurred photo has many colours, got ${out.colours}`);
  const timing = await page.textContent("#timing");
  for (const k of ["queue", "decode", "kernel", "encode"]) assert.match(timing, new RegExp(k));
  assert.match(await page.textContent("#curl"), /^curl -sS -X POST [^]*'http:\/\/127\.0\.0\.1:\d+\/v1\/filter\/gaussian'/);
  assert.match(await page.textContent("#answer-json"), /"width": 256/);
  // "Save as PNG" gives the output at its own size.
  const [download] = await Promise.all([page.waitForEvent("download"), page.click('figure[data-output="image"] button.save')]);
  const png = fs.readFileSync(await download.path());
  assert.deepEqual([png.readUInt32BE(16), png.readUInt32BE(20)], [256, 192]);
  await page.screenshot({ path: path.join(artifacts, "gaussian.png"), fullPage: true });
  await page.close();
});

test("stereo disparity on the bundled pair shows the colour-mapped disparity", async () => {
  const page = await open(`${server.base}/?op=/v1/stereo/disparity`);
  await page.selectOption("#f-left-sample", "teddy:0");
  // Picking one view of a pair fills the other field with the other view.
  await page.waitForFunction(() => document.querySelector("#f-right-sample").value === "teddy:1");
  await page.waitForFunction(() => /teddy-right\.jpg/.test(document.querySelector('[data-field="right"] .previews').textContent));
  await page.fill("#f-max_disparity", "32");
  await run(page);
  const sel = 'figure[data-output="disparity"][data-kind="disparity"] canvas';
  const d = await canvasStats(page, sel);
  assert.deepEqual([d.width, d.height], [225, 187]);
  assert.ok(d.colours > 30, `turbo-mapped disparity has many colours, got ${d.colours}`);
  assert.ok(await page.$('figure[data-output="disparity"] .legend'), "a colour bar with the range");
  assert.ok(await page.$('figure[data-input="left"] canvas'), "the inputs are shown beside the outputs");
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(artifacts, "stereo.png") });
  await page.screenshot({ path: path.join(artifacts, "stereo-full.png"), fullPage: true });
  await page.close();
});

test("dense flow on the bundled pair is drawn on the colour wheel", async () => {
  const page = await open(`${server.base}/?op=/v1/flow/dense`);
  await page.selectOption("#f-frame1-sample", "rubberwhale:0");
  await page.waitForFunction(() => document.querySelector("#f-frame2-sample").value === "rubberwhale:1");
  await page.waitForFunction(() => /rubberwhale-11\.jpg/.test(document.querySelector('[data-field="frame2"] .previews').textContent));
  await page.selectOption("#f-method", '"fast"');
  await run(page);
  const f = await canvasStats(page, 'figure[data-output="flow"][data-kind="flow"] canvas');
  assert.deepEqual([f.width, f.height], [292, 194]);
  await page.screenshot({ path: path.join(artifacts, "flow.png") });
  await page.close();
});

test("a picture of one's own: from the file picker, and dropped on the field", async () => {
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  // The file picker, with a file from disk (292 x 194, not the example's size).
  await page.setInputFiles("#f-image", path.join(root, "web/samples/rubberwhale-10.jpg"));
  await page.waitForFunction(() => /rubberwhale-10\.jpg \(292 × 194/.test(document.querySelector('[data-field="image"] .previews').textContent));
  await run(page);
  let out = await canvasStats(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([out.width, out.height], [292, 194]);
  assert.ok(JSON.parse(await page.textContent("#request-json")).image.data, "the file was sent as base64");
  // A drop: a 40 x 30 PNG made in the page, dropped on the field's drop zone.
  const dt = await page.evaluateHandle(async () => {
    const c = document.createElement("canvas");
    c.width = 40;
    c.height = 30;
    const g = c.getContext("2d");
    g.fillStyle = "#c33";
    g.fillRect(0, 0, 40, 30);
    g.fillStyle = "#3c3";
    g.fillRect(10, 5, 20, 20);
    const blob = await new Promise((r) => c.toBlob(r, "image/png"));
    const t = new DataTransfer();
    t.items.add(new File([blob], "dropped.png", { type: "image/png" }));
    return t;
  });
  await page.dispatchEvent('[data-field="image"] .drop', "drop", { dataTransfer: dt });
  await page.waitForFunction(() => /dropped\.png \(40 × 30/.test(document.querySelector('[data-field="image"] .previews').textContent));
  await run(page);
  out = await canvasStats(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([out.width, out.height], [40, 30]);
  await page.close();
});

test("switching operations quickly leaves the page on the last one picked", async () => {
  // Arrowing through the picker fires one change per option: an earlier operation whose example
  // images are still decoding (match: two images) must not announce itself after the last one.
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  await page.evaluate(() => {
    const s = document.querySelector("#op");
    for (const p of ["/v1/geometry/match", "/v1/geometry/fit"]) {
      s.value = p;
      s.dispatchEvent(new Event("change"));
    }
  });
  await page.waitForFunction(() => document.querySelector("#status").textContent.startsWith("/v1/geometry/fit ready"));
  await page.waitForTimeout(1500);
  assert.match(await page.textContent("#status"), /^\/v1\/geometry\/fit ready/);
  assert.equal(await page.inputValue("#op"), "/v1/geometry/fit");
  assert.equal(await page.$('[data-field="image_a"]'), null, "the form is fit's");
  await page.close();
});

test("an invalid parameter shows the server's problem+json message at the field", async () => {
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  await page.fill("#f-sigma", "1000");
  await run(page, "422");
  // The server's own words for this request.
  const example = (await (await fetch(`${server.base}/v1/ops`)).json()).operations.find((o) => o.path === "/v1/filter/gaussian").example;
  const direct = await (
    await fetch(`${server.base}/v1/filter/gaussian`, {
      method: "POST",
      headers: { "content-type": "application/json" },
      body: JSON.stringify({ ...example, sigma: 1000 }),
    })
  ).json();
  const message = direct.errors.find((e) => e.field === "sigma").message;
  assert.match(message, /\(0, 100\]/);
  const fieldError = await page.textContent("#f-sigma-err");
  assert.ok(fieldError.includes(message), `${fieldError} vs ${message}`);
  assert.equal(await page.getAttribute("#f-sigma", "aria-invalid"), "true");
  assert.ok(await page.isVisible("#error-summary"));
  assert.ok((await page.textContent("#error-summary")).includes(direct.detail));
  assert.equal(await page.evaluate(() => document.activeElement.id), "error-summary", "focus moves to the error summary");
  await page.screenshot({ path: path.join(artifacts, "invalid.png") });
  // Fixing it with the keyboard alone: Enter in the field submits the form.
  await page.fill("#f-sigma", "1.5");
  await page.focus("#f-sigma");
  await page.keyboard.press("Enter");
  await page.waitForSelector('#results[data-status="200"]:not([aria-busy])');
  assert.equal(await page.isVisible("#f-sigma-err"), false);
  await page.close();
});

test("every operation of /v1/ops runs its documented example from the form", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  assert.ok(ops.length > 10);
  const page = await open(`${server.base}/`);
  const paths = await page.$$eval("#op option", (os) => os.map((o) => o.value));
  assert.deepEqual([...paths].sort(), ops.map((o) => o.path).sort(), "the picker lists /v1/ops");
  await runEveryExample(page, ops, async (p) => {
    await page.selectOption("#op", p);
    await page.waitForFunction((p) => document.querySelector("#status").textContent.startsWith(`${p} ready`), p);
  });
  await page.close();
});

test("an operation new to /v1/ops gets its form, path parameters and outputs with no change to the page", async () => {
  const real = await (await fetch(`${server.base}/v1/ops`)).json();
  const gaussian = real.operations.find((o) => o.path === "/v1/filter/gaussian");
  const answer = await (
    await fetch(`${server.base}/v1/filter/gaussian`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ ...gaussian.example, encoding: "raw" }) })
  ).json();
  const fake = {
    path: "/v1/novel/{name}",
    summary: "An operation this page has never seen",
    binary_image: false,
    example: { count: 3, picture: gaussian.example.image },
    request: {
      type: "object",
      additionalProperties: false,
      required: ["count", "picture"],
      properties: {
        count: { type: "integer", minimum: 1, maximum: 9, description: "How many (default 2)." },
        mode: { oneOf: [{ type: "null" }, { type: "string", enum: ["near", "far"] }] },
        picture: gaussian.request.properties.image,
        pairs: { type: ["array", "null"], items: { type: "array", items: { type: "number" } } },
      },
    },
  };
  const page = await browser.newPage();
  page.on("pageerror", (e) => pageErrors.push(`novel: ${e.message}`));
  await page.route("**/v1/ops", (route) => route.fulfill({ json: { operations: [...real.operations, fake] } }));
  let sent = null;
  await page.route("**/v1/novel/**", (route) => {
    sent = { url: route.request().url(), body: JSON.parse(route.request().postData()) };
    route.fulfill({ json: { field: answer.image, points: [[1, 2], [3, 4]] }, headers: { "server-timing": "kernel;dur=1.5" } });
  });
  await page.goto(`${server.base}/?op=${encodeURIComponent(fake.path)}`);
  await page.waitForSelector("body[data-ready]");
  assert.equal(await page.getAttribute("#f-count", "min"), "1");
  assert.equal(await page.getAttribute("#f-count", "max"), "9");
  assert.equal(await page.inputValue("#f-count"), "3", "the example fills the form");
  assert.deepEqual(await page.$$eval("#f-mode option", (os) => os.map((o) => o.textContent)), ["(default)", "near", "far"]);
  assert.ok(await page.$('[data-field="picture"] input[type="file"]'), "an image field takes a file");
  await page.fill("#f-path-name", "a b");
  await page.selectOption("#f-mode", '"far"');
  await page.fill("#f-pairs", "[[0.5, 1]]");
  await run(page);
  assert.ok(sent.url.endsWith("/v1/novel/a%20b"), sent.url);
  assert.deepEqual({ ...sent.body, picture: null }, { count: 3, mode: "far", pairs: [[0.5, 1]], picture: null });
  assert.deepEqual(sent.body.picture, gaussian.example.image);
  const f = await canvasStats(page, 'figure[data-output="field"] canvas');
  assert.deepEqual([f.width, f.height], [16, 16]);
  assert.ok(await page.$('figure[data-overlay="points"]'), "points drawn over the input");
  assert.match(await page.textContent("#curl"), /\/v1\/novel\/a%20b/);
  await page.close();
});

test("with API keys the pages open, operations need the key entered", async () => {
  const page = await open(`${keyed.base}/?op=/v1/filter/gaussian`);
  await run(page, "401");
  assert.match(await page.textContent("#error-summary"), /API key/);
  await page.fill("#api-key", KEY);
  await page.dispatchEvent("#api-key", "change");
  await run(page, "200");
  assert.match(await page.textContent("#curl"), /Authorization: Bearer \$FOVEA_API_KEY/);
  await page.close();
});

test("the reference lists every operation with its parameters, ranges and errors", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  const page = await open(`${server.base}/docs`);
  const missing = [];
  for (const op of ops) {
    const props = Object.keys(op.request.properties || {});
    const found = await page.$eval(
      `section.op[data-path="${op.path}"]`,
      (sec, props) => ({
        params: props.filter((p) => sec.querySelector(`tr[data-param="${p}"]`)),
        has422: !!sec.querySelector('tr[data-status="422"]'),
        summary: sec.querySelector(".summary").textContent,
      }),
      props,
    ).catch(() => null);
    if (!found) missing.push(`${op.path}: no section`);
    else {
      if (found.params.length !== props.length) missing.push(`${op.path}: parameters ${props.filter((p) => !found.params.includes(p))}`);
      if (!found.has422) missing.push(`${op.path}: no 422 row`);
      if (found.summary !== op.summary) missing.push(`${op.path}: summary`);
    }
  }
  assert.deepEqual(missing, []);
  // Ranges and defaults are shown: gaussian's sigma is (0, 100].
  const sigma = await page.textContent('section.op[data-path="/v1/filter/gaussian"] tr[data-param="sigma"]');
  assert.match(sigma, /\(0, 100\]/);
  await page.screenshot({ path: path.join(artifacts, "docs.png") });
  await page.close();
});

test("the page's decoders and colour maps agree with the server's", async () => {
  const page = await open(`${server.base}/`);
  await checkDecoders(page);
  await page.close();
});

test("every control of every operation's form has an accessible name (Chromium's accessibility tree)", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  const page = await open(`${server.base}/`);
  const cdp = await browser.newCDPSession(page);
  const controls = new Set(["textbox", "combobox", "spinbutton", "button", "checkbox", "radio", "slider", "searchbox", "link"]);
  const unnamed = [];
  let checked = 0;
  for (const op of ops) {
    await page.selectOption("#op", op.path);
    await page.waitForFunction((p) => document.querySelector("#status").textContent.startsWith(`${p} ready`), op.path);
    // Open every <details> so the controls inside are in the tree too.
    await page.evaluate(() => document.querySelectorAll("details").forEach((d) => (d.open = true)));
    const { nodes } = await cdp.send("Accessibility.getFullAXTree");
    for (const n of nodes) {
      if (n.ignored || !n.role || !controls.has(n.role.value)) continue;
      checked += 1;
      const name = n.name && typeof n.name.value === "string" ? n.name.value.trim() : "";
      if (!name) unnamed.push(`${op.path}: a ${n.role.value} (backend node ${n.backendDOMNodeId})`);
    }
  }
  // Every aria-describedby names elements that exist.
  const dangling = await page.$$eval("[aria-describedby]", (es) =>
    es.flatMap((e) => e.getAttribute("aria-describedby").split(/\s+/).filter((id) => !document.getElementById(id)).map((id) => `${e.id}: ${id}`)),
  );
  console.log(`accessible names: ${checked} controls over ${ops.length} operations' forms, ${unnamed.length} without a name`);
  assert.ok(checked > 10 * ops.length, `only ${checked} controls seen`);
  assert.deepEqual(unnamed, []);
  assert.deepEqual(dangling, []);
  await page.close();
});

test("keyboard alone: pick stereo and the sample pair, set a parameter, run, save the picture", async () => {
  const page = await open(`${server.base}/`);
  await tabTo(page, "#op");
  await arrowTo(page, "/v1/stereo/disparity");
  await page.waitForFunction(() => document.querySelector("#status").textContent.startsWith("/v1/stereo/disparity ready"));
  await tabTo(page, "#f-left-sample");
  await arrowTo(page, "teddy:0");
  await page.waitForFunction(() => document.querySelector("#f-right-sample").value === "teddy:1");
  await page.waitForFunction(() => /teddy-right\.jpg/.test(document.querySelector('[data-field="right"] .previews').textContent));
  await tabTo(page, "#f-max_disparity");
  await page.keyboard.press("ControlOrMeta+a");
  await page.keyboard.type("32");
  // Ctrl+Enter runs from anywhere in the form: here from a select, where the browser itself
  // submits nothing.
  await shiftTabTo(page, "#f-right-sample");
  await page.keyboard.press("Control+Enter");
  await page.waitForSelector("#results[data-status]:not([aria-busy])", { timeout: 60000 });
  assert.equal(await page.getAttribute("#results", "data-status"), "200", await page.textContent("#status"));
  const d = await canvasStats(page, 'figure[data-output="disparity"][data-kind="disparity"] canvas');
  assert.deepEqual([d.width, d.height], [225, 187]);
  const sent = JSON.parse(await page.textContent("#request-json"));
  assert.equal(sent.max_disparity, 32, "the typed value was sent");
  // The Save button of the disparity figure is reachable and works with Enter.
  await tabTo(page, 'figure[data-output="disparity"] button.save', 120);
  const [download] = await Promise.all([page.waitForEvent("download"), page.keyboard.press("Enter")]);
  const png = fs.readFileSync(await download.path());
  assert.deepEqual([png.readUInt32BE(16), png.readUInt32BE(20)], [225, 187]);
  await page.close();
});

test("no page made a request to another host, and no script failed", () => {
  assert.ok(seen > 20, `the request listener saw ${seen} requests`);
  assert.deepEqual(foreign, []);
  assert.deepEqual(pageErrors, []);
});
