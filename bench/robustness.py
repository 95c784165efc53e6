#!/usr/bin/env python3
"""Issue 12's robustness acceptance drills against the release binary (stdlib only).

    python3 bench/robustness.py [--drill mutate|slowloris|memory|steady|all] [--json OUT]

Each drill starts its own `fovea serve` on a free loopback port and samples the process's RSS
(/proc/PID/status VmRSS every 20 ms, and VmHWM, the kernel's own peak, at the end):

- mutate: 400 mutated bodies across every operation of `/v1/ops` (wrong types, missing fields,
  huge numbers, NaN and Infinity, negative sizes, truncated base64, byte flips in the image file,
  PNG and raw images declaring 100000 x 100000, and binary image bodies with the same faults),
  deadline 10 s. Holds when no answer is a 5xx other than 503/504, no connection is dropped,
  each answer comes within the deadline + 1 s, and peak RSS stays under 3 GB.
- slowloris: 64 connections sending a request head one byte every 200 ms, while `/healthz` is
  asked every 100 ms on fresh connections. Holds when no `/healthz` takes 1 s or more.
- memory: ten concurrent SGM disparity jobs on a synthetic 800 x 600 pair, each estimated at E
  bytes, with `--max-memory` 2.5 E (two fit, ten do not) and ten workers. Holds when every job
  is answered 200 or 503, the process is alive at the end and its peak RSS stays under
  `--max-memory` + 256 MB.
- steady: 400 requests at concurrency 8 (`fovea loadtest --mix`) over every operation's example
  plus 512 x 384 Gaussian, median and bilateral jobs and SGM disparity on Teddy, after a warm-up
  of 200 requests of the same mix. Holds when every answer is 200 or 503 and RSS grows by less
  than 64 MB from after the warm-up to the end.

The binary: $FOVEA_BIN, else ${CARGO_TARGET_DIR:-target}/release/fovea (built with `cargo build
--release` when missing). Exit status 1 when a drill does not hold.
"""
import argparse
import base64
import http.client
import json
import os
import random
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MB = 1 << 20


def binary():
    exe = os.environ.get("FOVEA_BIN")
    if exe:
        return exe
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    exe = os.path.join(target, "release", "fovea")
    if not os.path.exists(exe):
        subprocess.check_call(["cargo", "build", "--release", "--quiet", "--bin", "fovea"], cwd=ROOT)
    return exe


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_bytes(pid, key="VmRSS"):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


class Server:
    """`fovea serve` with `args` on a free port; an RSS sampler runs while it lives."""

    def __init__(self, *args):
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            [binary(), "serve", "--addr", f"127.0.0.1:{self.port}", "--drain-delay", "0", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.peak = 0
        self.samples = []
        self._stop = False
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                urllib.request.urlopen(self.base + "/healthz", timeout=1).read()
                break
            except OSError:
                time.sleep(0.05)
        else:
            self.proc.kill()
            raise RuntimeError("the service did not start")
        self._t0 = time.time()
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._sampler.start()

    def _sample(self):
        while not self._stop and self.proc.poll() is None:
            r = rss_bytes(self.proc.pid)
            self.peak = max(self.peak, r)
            self.samples.append((time.time() - self._t0, r))
            time.sleep(0.02)

    def rss(self):
        return rss_bytes(self.proc.pid)

    def hwm(self):
        return rss_bytes(self.proc.pid, "VmHWM")

    def get(self, path, timeout=10):
        with urllib.request.urlopen(self.base + path, timeout=timeout) as r:
            return r.read()

    def post(self, path, body, ctype="application/json", timeout=60, query=""):
        """(status or an exception name, seconds)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        t = time.perf_counter()
        try:
            conn.request("POST", path + (("?" + query) if query else ""), body=body, headers={"content-type": ctype})
            r = conn.getresponse()
            r.read()
            return r.status, time.perf_counter() - t
        except Exception as e:  # noqa: BLE001 - any failure to get an answer is the finding
            return type(e).__name__, time.perf_counter() - t
        finally:
            conn.close()

    def stop(self):
        self._stop = True
        alive = self.proc.poll() is None
        hwm = self.hwm()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=40)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return alive, hwm


def png(width, height, channels, rows):
    """An 8-bit PNG (gray or RGB) of `rows` (a bytes object per row)."""
    def chunk(kind, payload):
        body = kind + payload
        return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body))

    raw = b"".join(b"\x00" + r for r in rows)
    colour = {1: 0, 3: 2}[channels]
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw, 1))
        + chunk(b"IEND", b"")
    )


def png_bomb(file, side=100000):
    """`file` (a PNG) with its header declaring side x side, CRC fixed so decoders believe it."""
    if not file.startswith(b"\x89PNG"):
        return file
    ihdr = bytearray(file[12:29])
    ihdr[4:12] = struct.pack(">II", side, side)
    return file[:12] + bytes(ihdr) + struct.pack(">I", zlib.crc32(bytes(ihdr))) + file[33:]


def ops(server):
    return json.loads(server.get("/v1/ops"))["operations"]


# --- mutate ----------------------------------------------------------------------------------

def images_of(v, path=()):
    """Paths of the image objects in a body."""
    if isinstance(v, dict):
        if "data" in v or "raw" in v:
            yield path
            return
        for k, x in v.items():
            yield from images_of(x, path + (k,))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from images_of(x, path + (i,))


def get_at(v, path):
    for p in path:
        v = v[p]
    return v


def set_at(v, path, value):
    for p in path[:-1]:
        v = v[p]
    v[path[-1]] = value


def mutations(example, rng):
    """(kind, body bytes) pairs: every kind of fault, applied to `example`."""
    out = []
    keys = list(example)
    imgs = list(images_of(example))

    def body(b, allow_nan=False):
        return json.dumps(b, allow_nan=allow_nan).encode()

    for k in keys:
        for wrong in ("abc", [1, "x"], {"a": 1}, True, None):
            b = json.loads(json.dumps(example))
            b[k] = wrong
            out.append(("wrong-type", body(b)))
        b = dict(example)
        del b[k]
        out.append(("missing-field", body(b)))
        for huge in (1e308, 2**63, -(2**63), 10**40, -1e308, 2**31):
            b = dict(example)
            b[k] = huge
            out.append(("huge-number", body(b)))
        for bad in (float("nan"), float("inf"), float("-inf")):
            b = dict(example)
            b[k] = bad
            out.append(("nan", body(b, allow_nan=True)))
        b = dict(example)
        b[k] = -7
        out.append(("negative", body(b)))
    for p in imgs:
        img = get_at(example, p)
        data = img.get("data") or img.get("raw") or ""
        b = json.loads(json.dumps(example))
        set_at(b, p, {**img, ("data" if "data" in img else "raw"): data[: max(1, len(data) // 2 - 1)]})
        out.append(("truncated-base64", body(b)))
        b = json.loads(json.dumps(example))
        set_at(b, p, {"raw": base64.b64encode(b"\0" * 64).decode(), "width": -4, "height": 4, "channels": 1})
        out.append(("negative", body(b)))
        b = json.loads(json.dumps(example))
        set_at(b, p, {"raw": base64.b64encode(b"\0" * 64).decode(), "width": 100000, "height": 100000, "channels": 1})
        out.append(("100000x100000", body(b)))
        if "data" in img:
            file = bytearray(base64.b64decode(data))
            for _ in range(3):
                f = bytearray(file)
                for _ in range(rng.randint(1, 8)):
                    i = rng.randrange(len(f))
                    f[i] ^= 1 << rng.randrange(8)
                b = json.loads(json.dumps(example))
                set_at(b, p, {"data": base64.b64encode(bytes(f)).decode()})
                out.append(("byte-flip", body(b)))
            b = json.loads(json.dumps(example))
            set_at(b, p, {"data": base64.b64encode(png_bomb(bytes(file))).decode()})
            out.append(("100000x100000", body(b)))
    out.append(("truncated-json", body(example)[: rng.randint(1, 40)]))
    return out


def drill_mutate(n=400, deadline_ms=10000):
    s = Server("--workers", "2", "--queue", "16", "--deadline-ms", str(deadline_ms))
    rng = random.Random(20261216)
    listed = ops(s)
    per_op = []
    for o in listed:
        ms = mutations(o["example"], rng)
        rng.shuffle(ms)
        per_op.append((o, ms))
    # Binary bodies: flipped and bomb files, bad query values.
    binary_cases = []
    for o in listed:
        img = o["example"].get("image")
        if not o.get("binary_body") or not isinstance(img, dict) or "data" not in img:
            continue
        file = base64.b64decode(img["data"])
        f = bytearray(file)
        f[rng.randrange(len(f))] ^= 0xFF
        binary_cases.append((o.get("example_path", o["path"]), bytes(f), "image/png", ""))
        binary_cases.append((o.get("example_path", o["path"]), png_bomb(file), "image/png", ""))
        binary_cases.append((o.get("example_path", o["path"]), file, "image/png", "sigma=NaN&size=-3&bogus=%FF"))
    cases = []
    i = 0
    while len(cases) < n - min(len(binary_cases), n // 8):
        o, ms = per_op[i % len(per_op)]
        k = i // len(per_op)
        if k < len(ms):
            cases.append((o.get("example_path", o["path"]), ms[k][1], "application/json", "", ms[k][0]))
        i += 1
        if i > 100 * n:
            break
    rng.shuffle(binary_cases)
    for path, file, ctype, q in binary_cases[: n - len(cases)]:
        cases.append((path, file, ctype, q, "binary-body"))
    kinds, statuses, bad, slowest = {}, {}, [], 0.0
    for path, b, ctype, q, kind in cases:
        status, secs = s.post(path, b, ctype=ctype, query=q, timeout=deadline_ms / 1000 + 5)
        kinds[kind] = kinds.get(kind, 0) + 1
        statuses[str(status)] = statuses.get(str(status), 0) + 1
        slowest = max(slowest, secs)
        if not isinstance(status, int) or (status >= 500 and status not in (503, 504)) or secs > deadline_ms / 1000 + 1:
            bad.append({"path": path, "kind": kind, "status": status, "seconds": round(secs, 3)})
    peak = s.peak
    alive, hwm = s.stop()
    holds = not bad and alive and max(peak, hwm) < 3 << 30
    return {
        "drill": "mutate",
        "bodies": len(cases),
        "operations": len(listed),
        "kinds": kinds,
        "statuses": statuses,
        "slowest_s": round(slowest, 3),
        "peak_rss_mb": round(max(peak, hwm) / MB, 1),
        "alive": alive,
        "bad": bad[:20],
        "holds": holds,
    }


# --- slowloris -------------------------------------------------------------------------------

def drill_slowloris(conns=64, seconds=8.0):
    s = Server("--workers", "2")
    socks = []
    for _ in range(conns):
        c = socket.create_connection(("127.0.0.1", s.port))
        c.sendall(b"POST /v1/filter/gaussian HTTP/1.1\r\nHost: x\r\n")
        socks.append(c)
    stop = threading.Event()
    closed = [0]

    def dribble():
        alive = list(socks)
        while not stop.is_set() and alive:
            for c in list(alive):
                try:
                    c.sendall(b"X")
                except OSError:
                    alive.remove(c)
                    closed[0] += 1
            time.sleep(0.2)

    t = threading.Thread(target=dribble, daemon=True)
    t.start()
    lat = []
    t0 = time.time()
    failures = 0
    while time.time() - t0 < seconds:
        q = time.perf_counter()
        try:
            urllib.request.urlopen(s.base + "/healthz", timeout=5).read()
            lat.append(time.perf_counter() - q)
        except OSError:
            failures += 1
        time.sleep(0.1)
    # Past the header timeout (10 s) the dribblers are cut.
    time.sleep(max(0.0, 11.5 - (time.time() - t0)))
    stop.set()
    t.join()
    for c in socks:
        c.close()
    alive, _ = s.stop()
    lat.sort()
    worst = lat[-1] if lat else float("inf")
    return {
        "drill": "slowloris",
        "connections": conns,
        "healthz_requests": len(lat) + failures,
        "healthz_failures": failures,
        "healthz_p50_ms": round(lat[len(lat) // 2] * 1e3, 2) if lat else None,
        "healthz_max_ms": round(worst * 1e3, 2),
        "dribblers_cut_by_the_header_timeout": closed[0],
        "holds": failures == 0 and worst < 1.0 and alive,
    }


# --- memory ----------------------------------------------------------------------------------

def stereo_pair(w, h, shift, seed=7):
    rng = random.Random(seed)
    base = [bytes(rng.randrange(256) for _ in range(w + shift)) for _ in range(h)]
    left = [r[shift : shift + w] for r in base]
    right = [r[:w] for r in base]
    return png(w, h, 1, left), png(w, h, 1, right)


def estimate_of(server, route):
    text = server.get("/metrics").decode()
    for line in text.splitlines():
        if line.startswith(f'fovea_job_estimated_bytes_last{{route="{route}"}}'):
            return int(float(line.split()[-1]))
    raise RuntimeError("no estimate metric")


def drill_memory(jobs=10, w=800, h=600, max_disparity=128):
    l, r = stereo_pair(w, h, 24)
    route = "/v1/stereo/disparity"
    body = json.dumps({
        "left": {"data": base64.b64encode(l).decode()},
        "right": {"data": base64.b64encode(r).decode()},
        "max_disparity": max_disparity,
        "method": "sgm",
        "encoding": "raw",
    }).encode()
    probe = Server("--workers", "1")
    status, alone_s = probe.post(route, body, timeout=300)
    assert status == 200, status
    estimate = estimate_of(probe, route)
    base_rss = probe.rss()
    _, alone_hwm = probe.stop()
    budget = int(2.5 * estimate)
    s = Server("--workers", str(jobs), "--queue", str(jobs), "--deadline-ms", "600000", "--max-memory", str(budget))
    idle = s.rss()
    results = [None] * jobs

    def one(i):
        results[i] = s.post(route, body, timeout=900)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(jobs)]
    t0 = time.time()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.time() - t0
    peak = s.peak
    alive, hwm = s.stop()
    statuses = {}
    for st, _ in results:
        statuses[str(st)] = statuses.get(str(st), 0) + 1
    peak = max(peak, hwm)
    holds = alive and set(statuses) <= {"200", "503"} and peak < budget + 256 * MB
    return {
        "drill": "memory",
        "job": f"{route} sgm {w}x{h} max_disparity {max_disparity}",
        "estimate_mb": round(estimate / MB, 1),
        "alone": {"seconds": round(alone_s, 2), "peak_rss_mb": round(alone_hwm / MB, 1), "rss_after_mb": round(base_rss / MB, 1)},
        "max_memory_mb": round(budget / MB, 1),
        "jobs": jobs,
        "statuses": statuses,
        "wall_s": round(wall, 1),
        "idle_rss_mb": round(idle / MB, 1),
        "peak_rss_mb": round(peak / MB, 1),
        "bound_mb": round((budget + 256 * MB) / MB, 1),
        "alive": alive,
        "holds": holds,
    }


# --- steady ----------------------------------------------------------------------------------

def read(path):
    with open(path, "rb") as f:
        return f.read()


def drill_steady(requests=400, concurrency=8, warmup=200):
    s = Server("--workers", "2", "--queue", "32")
    listed = ops(s)
    d = os.path.join(ROOT, "tests", "data")
    home = os.path.join(d, "images", "home.jpg")
    teddy = os.path.join(d, "middlebury-stereo", "teddy")
    tmp = tempfile.mkdtemp(prefix="fovea-steady-")
    stereo = {
        "left": {"data": base64.b64encode(read(os.path.join(teddy, "imL.png"))).decode()},
        "right": {"data": base64.b64encode(read(os.path.join(teddy, "imR.png"))).decode()},
        "max_disparity": 64,
    }
    with open(os.path.join(tmp, "stereo.json"), "w") as f:
        json.dump(stereo, f)
    mix = [{"path": o["path"]} for o in listed]
    mix += [
        {"path": "/v1/filter/gaussian", "image": home, "params": {"sigma": 3}, "weight": 4},
        {"path": "/v1/filter/rank", "image": home, "params": {"op": "median", "size": 5}, "weight": 2},
        {"path": "/v1/filter/bilateral", "image": home, "params": {"sigma_space": 3.0, "sigma_range": 0.1}, "weight": 1},
        {"path": "/v1/stereo/disparity", "body_file": "stereo.json", "weight": 2},
    ]
    with open(os.path.join(tmp, "mix.json"), "w") as f:
        json.dump(mix, f)

    def loadtest(n):
        out = subprocess.run(
            [binary(), "loadtest", "--url", s.base, "--mix", os.path.join(tmp, "mix.json"), "--requests", str(n), "--concurrency", str(concurrency), "--json"],
            capture_output=True, text=True, check=False,
        )
        return json.loads(out.stdout)

    before = s.rss()
    # Warm-up: the same mix, so every worker and allocator arena has held each kind of job.
    warm = loadtest(warmup)
    after_warmup = s.rss()
    t0 = time.time()
    rep = loadtest(requests)
    wall = time.time() - t0
    end = s.rss()
    peak = s.peak
    alive, hwm = s.stop()
    statuses = rep.get("statuses", {})
    ok = set(statuses) <= {"200", "503"} and not rep.get("failed")
    growth = end - after_warmup
    return {
        "drill": "steady",
        "requests": requests,
        "concurrency": concurrency,
        "mix_entries": len(mix),
        "warmup_requests": warmup,
        "warmup_statuses": warm.get("statuses"),
        "rss_before_warmup_mb": round(before / MB, 1),
        "statuses": statuses,
        "failed": rep.get("failed"),
        "throughput_rps": rep.get("throughput_rps"),
        "wall_s": round(wall, 1),
        "rss_after_warmup_mb": round(after_warmup / MB, 1),
        "rss_end_mb": round(end / MB, 1),
        "growth_mb": round(growth / MB, 1),
        "peak_rss_mb": round(max(peak, hwm) / MB, 1),
        "alive": alive,
        "holds": ok and alive and growth < 64 * MB,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drill", default="all", choices=["all", "mutate", "slowloris", "memory", "steady"])
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    drills = {"mutate": drill_mutate, "slowloris": drill_slowloris, "memory": drill_memory, "steady": drill_steady}
    names = list(drills) if args.drill == "all" else [args.drill]
    results = []
    for n in names:
        r = drills[n]()
        print(json.dumps(r), flush=True)
        results.append(r)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    sys.exit(0 if all(r["holds"] for r in results) else 1)


if __name__ == "__main__":
    main()
