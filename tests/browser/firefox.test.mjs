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
import { arrowTo, artifacts, canvasStats, checkDecoders, root, run, runEveryExample, shiftTabTo, startServer, tabTo } from "./harness.mjs";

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

const text = (page, sel) => page.$eval(sel, (e) => e.textContent);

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
  const g = await canvasStats(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([g.width, g.height], [256, 192]);
  assert.ok(g.colours > 50, `${g.colours}`);
  await page.close();
  page = await open(`${server.base}/?op=/v1/stereo/disparity`);
  await page.select("#f-left-sample", "teddy:0");
  await page.waitForFunction(() => /teddy-right\.jpg/.test(document.querySelector('[data-field="right"] .previews').textContent));
  await fill(page, "#f-max_disparity", "32");
  await run(page);
  const d = await canvasStats(page, 'figure[data-output="disparity"][data-kind="disparity"] canvas');
  assert.deepEqual([d.width, d.height], [225, 187]);
  assert.ok(d.colours > 30, `${d.colours}`);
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
  const g = await canvasStats(page, 'figure[data-output="image"] canvas');
  assert.deepEqual([g.width, g.height], [292, 194]);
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
  await runEveryExample(page, ops, async (p) => {
    await page.select("#op", p);
    await page.waitForFunction((p) => document.querySelector("#status").textContent.startsWith(`${p} ready`), {}, p);
  });
  await page.close();
});

test("firefox: decoders and colour maps agree with the server's pictures", async () => {
  const page = await open(`${server.base}/`);
  await checkDecoders(page);
  await page.close();
});

test("firefox: the reference lists every operation", async () => {
  const ops = (await (await fetch(`${server.base}/v1/ops`)).json()).operations;
  const page = await open(`${server.base}/docs`);
  const listed = await page.$$eval("section.op[data-path]", (s) => s.map((x) => x.dataset.path));
  for (const op of ops) assert.ok(listed.includes(op.path), op.path);
  await page.close();
});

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
  const d = await canvasStats(page, 'figure[data-output="disparity"][data-kind="disparity"] canvas');
  assert.deepEqual([d.width, d.height], [225, 187]);
  assert.equal(JSON.parse(await text(page, "#request-json")).max_disparity, 32, "the typed value was sent");
  await page.close();
});

test("firefox: no request to another host, no script error", () => {
  assert.ok(seen > 20, `the request listener saw ${seen} requests`);
  assert.deepEqual(foreign, []);
  assert.deepEqual(pageErrors, []);
});
