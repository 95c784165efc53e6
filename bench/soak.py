#!/usr/bin/env python3
"""Issue 12's soak: a mix of every family at concurrency 8 for 10 minutes (stdlib only).

    python3 bench/soak.py [--seconds 600] [--warmup 60] [--concurrency 8] [--json OUT]

Starts its own `fovea serve` (2 workers, queue 32) on a free loopback port, drives it with
`fovea loadtest --mix --duration S --warmup W` over every operation's example from `/v1/ops`
(all families) plus 512 x 384 Gaussian, median and bilateral jobs on a photo and SGM disparity
on Teddy, and samples the process's RSS (/proc/PID/status VmRSS) every second. Reports RSS per
minute, the counts per status, throughput and latency percentiles from the loadtest report, and
the machine's load average before and after.

Holds when every answer is 200 or 503, no request failed (connection error or timeout), and RSS
is flat after the warm-up: the largest RSS of the last minute is within 64 MB of the largest
RSS of the first measured minute.

The binary: $FOVEA_BIN, else ${CARGO_TARGET_DIR:-target}/release/fovea (as bench/robustness.py).
Exit status 1 when it does not hold.
"""
import argparse
import base64
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import robustness  # noqa: E402  (the Server, the binary and /v1/ops helpers)

MB = 1 << 20


def mix_file(server, tmp):
    """Every operation's example, plus heavier photo filters and a stereo pair."""
    d = os.path.join(robustness.ROOT, "tests", "data")
    home = os.path.join(d, "images", "home.jpg")
    teddy = os.path.join(d, "middlebury-stereo", "teddy")
    stereo = {
        "left": {"data": base64.b64encode(robustness.read(os.path.join(teddy, "imL.png"))).decode()},
        "right": {"data": base64.b64encode(robustness.read(os.path.join(teddy, "imR.png"))).decode()},
        "max_disparity": 64,
    }
    with open(os.path.join(tmp, "stereo.json"), "w") as f:
        json.dump(stereo, f)
    listed = robustness.ops(server)
    mix = [{"path": o["path"]} for o in listed]
    mix += [
        {"path": "/v1/filter/gaussian", "image": home, "params": {"sigma": 3}, "weight": 4},
        {"path": "/v1/filter/rank", "image": home, "params": {"op": "median", "size": 5}, "weight": 2},
        {"path": "/v1/filter/bilateral", "image": home, "params": {"sigma_space": 3.0, "sigma_range": 0.1}, "weight": 1},
        {"path": "/v1/stereo/disparity", "body_file": "stereo.json", "weight": 2},
    ]
    path = os.path.join(tmp, "mix.json")
    with open(path, "w") as f:
        json.dump(mix, f)
    families = sorted({o["path"].split("/")[2] for o in listed})
    return path, len(mix), families


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=600)
    ap.add_argument("--warmup", type=float, default=60)
    ap.add_argument("--concurrency", type=int, default=8)
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()

    load_before = os.getloadavg()
    s = robustness.Server("--workers", "2", "--queue", "32")
    tmp = tempfile.mkdtemp(prefix="fovea-soak-")
    mix, entries, families = mix_file(s, tmp)
    samples = []  # (seconds since the load started, RSS bytes)
    done = threading.Event()
    t0 = time.time()

    def sample():
        while not done.is_set():
            samples.append((time.time() - t0, s.rss()))
            done.wait(1.0)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out = subprocess.run(
        [robustness.binary(), "loadtest", "--url", s.base, "--mix", mix,
         "--duration", str(args.seconds), "--warmup", str(args.warmup),
         "--concurrency", str(args.concurrency), "--json"],
        capture_output=True, text=True, check=False,
    )
    done.set()
    sampler.join()
    alive, hwm = s.stop()
    load_after = os.getloadavg()
    rep = json.loads(out.stdout) if out.stdout.strip() else {"error": out.stderr[-2000:]}

    per_minute = []
    total = args.warmup + args.seconds
    m = 0
    while m * 60 < total:
        xs = [r for (t, r) in samples if m * 60 <= t < (m + 1) * 60]
        if xs:
            per_minute.append({"minute": m + 1, "rss_mean_mb": round(sum(xs) / len(xs) / MB, 1),
                               "rss_max_mb": round(max(xs) / MB, 1)})
        m += 1
    measured = [r for (t, r) in samples if t >= args.warmup]
    first = [r for (t, r) in samples if args.warmup <= t < args.warmup + 60]
    last = [r for (t, r) in samples if t >= total - 60]
    drift = (max(last) - max(first)) if first and last else None
    statuses = rep.get("statuses", {})
    ok = bool(statuses) and set(statuses) <= {"200", "503"} and not rep.get("failed")
    result = {
        "seconds": args.seconds,
        "warmup_s": args.warmup,
        "concurrency": args.concurrency,
        "mix_entries": entries,
        "families": families,
        "statuses": statuses,
        "failed": rep.get("failed"),
        "answered": rep.get("answered"),
        "throughput_rps": rep.get("throughput_rps"),
        "latency_ms": rep.get("latency_ms"),
        "rss_per_minute": per_minute,
        "rss_measured_min_mb": round(min(measured) / MB, 1) if measured else None,
        "rss_measured_max_mb": round(max(measured) / MB, 1) if measured else None,
        "rss_drift_first_to_last_minute_mb": round(drift / MB, 1) if drift is not None else None,
        "peak_rss_mb": round(hwm / MB, 1),
        "alive": alive,
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in load_after],
    }
    result["holds"] = ok and alive and drift is not None and drift < 64 * MB
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    sys.exit(0 if result["holds"] else 1)


if __name__ == "__main__":
    main()
