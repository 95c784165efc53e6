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

