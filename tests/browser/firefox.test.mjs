// The same pages in headless Firefox (Debian's firefox-esr, driven over WebDriver BiDi by
// puppeteer-core, which speaks it to a stock Firefox): a gaussian and a stereo run on the
// bundled samples, a 422 at its field, every documented example from its form, a stereo run from
// the keyboard alone, the decoders against the server's pictures, the reference listing every
// operation, no foreign request.
//
//   FIREFOX        browser (default /usr/bin/firefox-esr)

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import puppeteer from "puppeteer-core";
import { artifacts, root, startServer } from "./harness.mjs";

let server;
let browser;
const foreign = [];
let seen = 0;
const pageErrors = [];

before(async () => {
  fs.mkdirSync(artifacts, { recursive: true });
  server = await startServer();
  browser = await puppeteer.launch({
    browser: "firefox",
    executablePath: process.env.FIREFOX || "/usr/bin/firefox-esr",
    headless: true,
    defaultViewport: { width: 1400, height: 1000 },
    extraPrefsFirefox: {
      // No update, telemetry, captive-portal or safe-browsing traffic from the browser itself.
      "app.update.enabled": false,
      "network.captive-portal-service.enabled": false,
      "network.connectivity-service.enabled": false,
      "browser.safebrowsing.malware.enabled": false,
      "browser.safebrowsing.phishing.enabled": false,
      "datareporting.policy.dataSubmissionEnabled": false,
      "toolkit.telemetry.enabled": false,
    },
  });
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.stop();
});

async function open(url) {
  const page = await browser.newPage();
  page.on("pageerror", (e) => pageErrors.push(`${url}: ${e.message}`));
  page.on("request", (r) => {
    seen += 1;
    const u = new URL(r.url());
    if (u.protocol !== "data:" && u.protocol !== "blob:" && u.hostname !== "127.0.0.1") foreign.push(r.url());
  });
  await page.goto(url);
  await page.waitForSelector("body[data-ready]", { timeout: 30000 });
  return page;
}

async function run(page, status = "200") {
  await page.click("#run");
  await page.waitForSelector(`#results[data-status="${status}"]:not([aria-busy])`, { timeout: 60000 });
}

const text = (page, sel) => page.$eval(sel, (e) => e.textContent);

async function canvasSize(page, selector) {
  return page.$eval(selector, (c) => {
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return [Number(c.dataset.width), Number(c.dataset.height), colours.size];
  });
}

async function fill(page, sel, value) {
  await page.$eval(sel, (e) => (e.value = ""));
  await page.type(sel, value);
}

test("firefox: gaussian and stereo on the bundled samples", async () => {
  let page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  await page.select("#f-image-sample", "home:0");
  await page.waitForFunction(() => /home\.jpg \(256 × 192/.test(document.querySelector('[data-field="image"] .previews').textContent));
  await fill(page, "#f-sigma", "2");
  await run(page);
  const [w, h, colours] = await canvasSize(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([w, h], [256, 192]);
  assert.ok(colours > 50, `${colours}`);
  await page.close();
  page = await open(`${server.base}/?op=/v1/stereo/disparity`);
  await page.select("#f-left-sample", "teddy:0");
  await page.waitForFunction(() => /teddy-right\.jpg/.test(document.querySelector('[data-field="right"] .previews').textContent));
  await fill(page, "#f-max_disparity", "32");
  await run(page);
  const d = await canvasSize(page, 'figure[data-output="disparity"][data-kind="disparity"] canvas');
  assert.deepEqual(d.slice(0, 2), [225, 187]);
  assert.ok(d[2] > 30, `${d[2]}`);
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(artifacts, "firefox-stereo.png") });
  await page.close();
});

test("firefox: a picture of one's own from the file picker", async () => {
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  const input = await page.$("#f-image");
  await input.uploadFile(path.join(root, "web/samples/rubberwhale-10.jpg"));
  await page.waitForFunction(() => /rubberwhale-10\.jpg \(292 × 194/.test(document.querySelector('[data-field="image"] .previews').textContent));
  await run(page);
  const [w, h] = await canvasSize(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([w, h], [292, 194]);
  await page.close();
});

test("firefox: an invalid parameter shows the server's message at the field", async () => {
  const page = await open(`${server.base}/?op=/v1/filter/gaussian`);
  await fill(page, "#f-sigma", "1000");
  await run(page, "422");
  assert.match(await text(page, "#f-sigma-err"), /sigma: must be in \(0, 100\], got 1000/);
  assert.equal(await page.$eval("#f-sigma", (e) => e.getAttribute("aria-invalid")), "true");
  assert.equal(await page.evaluate(() => document.activeElement.id), "error-summary");
  await page.close();
});

test("firefox: every operation of /v1/ops runs its documented example from the form", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  const page = await open(`${server.base}/`);
  const failed = [];
  const skipped = [];
  for (const op of ops) {
    await page.select("#op", op.path);
    await page.waitForFunction((p) => document.querySelector("#status").textContent.startsWith(`${p} ready`), {}, op.path);
    // A path parameter with no example in the document (a model name, say) cannot be guessed.
    const unnamed = await page.$$eval('[data-field^="path:"] input, [data-field^="path:"] select', (es) => es.filter((e) => !e.value).length);
    if (unnamed) {
      skipped.push(op.path);
      continue;
    }
    await page.click("#run");
    await page.waitForSelector("#results[data-status]:not([aria-busy])", { timeout: 60000 });
    const status = await page.$eval("#results", (e) => e.dataset.status);
    if (status !== "200") failed.push(`${op.path}: ${status} ${await text(page, "#error-summary")}`);
  }
  if (skipped.length) console.log(`not run (a path parameter without an example): ${skipped.join(", ")}`);
  assert.ok(skipped.length < ops.length / 2, `skipped ${skipped}`);
  assert.deepEqual(failed, []);
  await page.close();
});

test("firefox: decoders and colour maps agree with the server's pictures", async () => {
  const page = await open(`${server.base}/`);
  const r = await page.evaluate(async () => {
    const D = await import("/web/js/decode.js");
    const R = await import("/web/js/render.js");
    const ops = (await (await fetch("/v1/ops")).json()).operations;
    const post = async (p, body) => (await fetch(p, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) })).json();
    const ex = (p) => ops.find((o) => o.path === p).example;
    const raw = await D.decodeOutput((await post("/v1/filter/grayscale", { ...ex("/v1/filter/grayscale"), encoding: "raw" })).image);
    const p16 = await D.decodeOutput((await post("/v1/filter/grayscale", { ...ex("/v1/filter/grayscale"), encoding: "png16" })).image);
    let e16 = 0;
    for (let i = 0; i < raw.values.length; i++) e16 = Math.max(e16, Math.abs(raw.values[i] - p16.values[i]));
    const a = await post("/v1/flow/dense", { ...ex("/v1/flow/dense"), visualize: true });
    const pic = await D.decodeOutput(a.picture);
    const mine = R.picture(await D.decodeOutput(a.flow), "flow").rgba;
    let d = 0;
    for (let i = 0; i < pic.width * pic.height; i++) for (let c = 0; c < 3; c++) d = Math.max(d, Math.abs(mine[4 * i + c] - Math.round(pic.values[3 * i + c] * 255)));
    return { e16, d };
  });
  assert.ok(r.e16 <= 0.5 / 65535 + 1e-7, `${r.e16}`);
  assert.ok(r.d <= 2, `${r.d}`);
  await page.close();
});

test("firefox: the reference lists every operation", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  const page = await open(`${server.base}/docs`);
  const listed = await page.$$eval("section.op[data-path]", (s) => s.map((x) => x.dataset.path));
  for (const op of ops) assert.ok(listed.includes(op.path), op.path);
  await page.close();
});

async function tabTo(page, selector, max = 80) {
  for (let i = 0; i < max; i++) {
    if (await page.evaluate((s) => !!document.activeElement && document.activeElement.matches(s), selector)) return;
    await page.keyboard.press("Tab");
  }
  throw new Error(`${selector} not reached in ${max} Tab presses`);
}

/** Shift+Tab (at most `max` times) until the focused element matches `selector`. */
async function shiftTabTo(page, selector, max = 40) {
  for (let i = 0; i < max; i++) {
    if (await page.evaluate((s) => !!document.activeElement && document.activeElement.matches(s), selector)) return;
    await page.keyboard.down("Shift");
    await page.keyboard.press("Tab");
    await page.keyboard.up("Shift");
  }
  throw new Error(`${selector} not reached in ${max} Shift+Tab presses`);
}

async function arrowTo(page, value, max = 80) {
  for (let i = 0; i < max; i++) {
    if ((await page.evaluate(() => document.activeElement.value)) === value) return;
    await page.keyboard.press("ArrowDown");
  }
  throw new Error(`option ${value} not reached with the arrow keys`);
}

test("firefox: keyboard alone: pick stereo and the sample pair, set a parameter, run", async () => {
  const page = await open(`${server.base}/`);
  await tabTo(page, "#op");
  await arrowTo(page, "/v1/stereo/disparity");
  await page.waitForFunction(() => document.querySelector("#status").textContent.startsWith("/v1/stereo/disparity ready"));
  await tabTo(page, "#f-left-sample");
  await arrowTo(page, "teddy:0");
  await page.waitForFunction(() => /teddy-right\.jpg/.test(document.querySelector('[data-field="right"] .previews').textContent));
  await tabTo(page, "#f-max_disparity");
  await page.keyboard.down("Control");
  await page.keyboard.press("a");
  await page.keyboard.up("Control");
  await page.keyboard.type("32");
  // Ctrl+Enter from a select, where the browser itself submits nothing (Firefox submits a form
  // on Ctrl+Enter in a text field): the page's own shortcut.
  await shiftTabTo(page, "#f-right-sample");
  await page.keyboard.down("Control");
  await page.keyboard.press("Enter");
  await page.keyboard.up("Control");
  await page.waitForSelector('#results[data-status="200"]:not([aria-busy])', { timeout: 60000 });
  const d = await canvasSize(page, 'figure[data-output="disparity"][data-kind="disparity"] canvas');
  assert.deepEqual(d.slice(0, 2), [225, 187]);
  assert.equal(JSON.parse(await text(page, "#request-json")).max_disparity, 32, "the typed value was sent");
  await page.close();
});

test("firefox: no request to another host, no script error", () => {
  assert.ok(seen > 20, `the request listener saw ${seen} requests`);
  assert.deepEqual(foreign, []);
  assert.deepEqual(pageErrors, []);
});
