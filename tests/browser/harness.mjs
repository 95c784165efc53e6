// Shared by the browser tests: the fovea binary on a free loopback port, where artifacts go.
//
//   FOVEA_BIN      server binary (default ${CARGO_TARGET_DIR:-target}/debug/fovea, which
//                  `cargo test` builds; else .../release/fovea)
//   ARTIFACTS      screenshots (default ${CARGO_TARGET_DIR:-target}/browser-artifacts)
//   FOVEA_URL      a running server to test instead of starting FOVEA_BIN (the servers with
//                  other flags, such as API keys, are still started from FOVEA_BIN)

import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import fs from "node:fs";
import net from "node:net";
import path from "node:path";
import { fileURLToPath } from "node:url";

export const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "../..");
export const target = process.env.CARGO_TARGET_DIR || path.join(root, "target");
export const bin =
  process.env.FOVEA_BIN ||
  [path.join(target, "debug/fovea"), path.join(target, "release/fovea")].find((p) => fs.existsSync(p));
export const artifacts = process.env.ARTIFACTS || path.join(target, "browser-artifacts");
export const KEY = "browser-test-key-0123456789";

async function freePort() {
  return new Promise((resolve, reject) => {
    const srv = net.createServer();
    srv.listen(0, "127.0.0.1", () => {
      const { port } = srv.address();
      srv.close(() => resolve(port));
    });
    srv.on("error", reject);
  });
}

export async function startServer(extra = []) {
  if (process.env.FOVEA_URL && extra.length === 0) {
    return { base: process.env.FOVEA_URL.replace(/\/$/, ""), stop: () => {} };
  }
  assert.ok(bin && fs.existsSync(bin), `no fovea binary (set FOVEA_BIN or run cargo build): ${bin}`);
  const port = await freePort();
  const proc = spawn(bin, ["serve", "--addr", `127.0.0.1:${port}`, "--workers", "2", "--drain-delay", "0", ...extra], {
    stdio: ["ignore", "ignore", "pipe"],
    env: { ...process.env, RUST_LOG: "warn" },
  });
  let log = "";
  proc.stderr.on("data", (d) => (log += d));
  const base = `http://127.0.0.1:${port}`;
  const t0 = Date.now();
  for (;;) {
    try {
      const r = await fetch(`${base}/readyz`);
      if (r.ok) break;
    } catch (e) {
      /* not listening yet */
    }
    if (proc.exitCode !== null) throw new Error(`fovea exited: ${log}`);
    if (Date.now() - t0 > 30000) throw new Error(`fovea did not get ready: ${log}`);
    await new Promise((r) => setTimeout(r, 100));
  }
  return { base, port, proc, stop: () => proc.kill("SIGINT") };
}


// Steps both browsers' tests take: calls that playwright-core's and puppeteer-core's pages share.

/** Press Run and wait for the answer with `status`. */
export async function run(page, status = "200") {
  await page.click("#run");
  await page.waitForSelector(`#results[data-status="${status}"]:not([aria-busy])`, { timeout: 60000 });
}

/** The size a canvas stands for (its data attributes) and the distinct colours of every 7th pixel. */
export async function canvasStats(page, selector) {
  return page.$eval(selector, (c) => {
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return { width: Number(c.dataset.width), height: Number(c.dataset.height), colours: colours.size };
  });
}

const focused = (page, selector) => page.evaluate((s) => !!document.activeElement && document.activeElement.matches(s), selector);

/** Tab (at most `max` times) until the focused element matches `selector`. */
export async function tabTo(page, selector, max = 80) {
  for (let i = 0; i < max; i++) {
    if (await focused(page, selector)) return i;
    await page.keyboard.press("Tab");
  }
  throw new Error(`${selector} not reached in ${max} Tab presses`);
}

/** Shift+Tab (at most `max` times) until the focused element matches `selector`. */
export async function shiftTabTo(page, selector, max = 40) {
  for (let i = 0; i < max; i++) {
    if (await focused(page, selector)) return;
    await page.keyboard.down("Shift");
    await page.keyboard.press("Tab");
    await page.keyboard.up("Shift");
  }
  throw new Error(`${selector} not reached in ${max} Shift+Tab presses`);
}

/** Arrow down a focused closed <select> until its value is `value`. */
export async function arrowTo(page, value, max = 80) {
  for (let i = 0; i < max; i++) {
    if ((await page.evaluate(() => document.activeElement.value)) === value) return;
    await page.keyboard.press("ArrowDown");
  }
  throw new Error(`option ${value} not reached with the arrow keys`);
}

/**
 * Runs every operation's documented example from its form; `pick(path)` selects the operation
 * and waits until its form is ready. Asserts none failed and fewer than half were skipped (a path
 * parameter without an example, a model name say, cannot be guessed).
 */
export async function runEveryExample(page, ops, pick) {
  const failed = [];
  const skipped = [];
  for (const op of ops) {
    await pick(op.path);
    const unnamed = await page.$$eval('[data-field^="path:"] input, [data-field^="path:"] select', (es) => es.filter((e) => !e.value).length);
    if (unnamed) {
      skipped.push(op.path);
      continue;
    }
    await page.click("#run");
    await page.waitForSelector("#results[data-status]:not([aria-busy])", { timeout: 60000 });
    const status = await page.$eval("#results", (e) => e.dataset.status);
    if (status !== "200") failed.push(`${op.path}: ${status} ${await page.$eval("#error-summary", (e) => e.textContent)}`);
  }
  if (skipped.length) console.log(`not run (a path parameter without an example): ${skipped.join(", ")}`);
  assert.ok(skipped.length < ops.length / 2, `skipped ${skipped}`);
  assert.deepEqual(failed, []);
}

/**
 * The page's decoders and colour maps against the server's: one grayscale answer in every output
 * encoding against raw, and the server's own pictures (`visualize`) of a disparity and a flow
 * against the page's. Asserts the bounds and returns the figures.
 */
export async function checkDecoders(page) {
  const r = await page.evaluate(async () => {
    const D = await import("/web/js/decode.js");
    const R = await import("/web/js/render.js");
    const ops = (await (await fetch("/v1/ops")).json()).operations;
    const post = async (path, body) =>
      (await fetch(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) })).json();
    const example = (p) => ops.find((o) => o.path === p).example;
    const g = example("/v1/filter/grayscale");
    const raw = await D.decodeOutput((await post("/v1/filter/grayscale", { ...g, encoding: "raw" })).image);
    const err = {};
    for (const enc of ["png16", "png", "pfm"]) {
      const img = await D.decodeOutput((await post("/v1/filter/grayscale", { ...g, encoding: enc })).image);
      let e = img.values.length === raw.values.length ? 0 : Infinity;
      for (let i = 0; i < raw.values.length; i++) e = Math.max(e, Math.abs(img.values[i] - raw.values[i]));
      err[enc] = e;
    }
    const diff = async (path, field, name) => {
      const a = await post(path, { ...example(path), visualize: true });
      const pic = await D.decodeOutput(a.picture);
      const mine = R.picture(await D.decodeOutput(a[field]), name).rgba;
      let d = 0;
      for (let i = 0; i < pic.width * pic.height; i++) {
        for (let c = 0; c < 3; c++) d = Math.max(d, Math.abs(mine[4 * i + c] - Math.round(pic.values[3 * i + c] * 255)));
      }
      return d;
    };
    return { err, disparity: await diff("/v1/stereo/disparity", "disparity", "disparity"), flow: await diff("/v1/flow/dense", "flow", "flow") };
  });
  console.log(`decoders: max |error| vs raw ${JSON.stringify(r.err)}; pictures: max level difference disparity ${r.disparity}, flow ${r.flow}`);
  assert.equal(r.err.pfm, 0);
  assert.ok(r.err.png16 <= 0.5 / 65535 + 1e-7, `png16 ${r.err.png16}`);
  assert.ok(r.err.png <= 0.5 / 255 + 1e-6, `png ${r.err.png}`);
  assert.ok(r.disparity <= 2, `disparity picture differs by ${r.disparity} levels`);
  assert.ok(r.flow <= 2, `flow picture differs by ${r.flow} levels`);
  return r;
}
