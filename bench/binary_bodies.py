#!/usr/bin/env python3
"""The HTTP layer's share, and what binary bodies save: `fovea loadtest` against gaussian (sigma 3)
on a 512 x 512 RGB PNG (home.jpg resized to 512 x 512 by the service itself), one worker,
concurrency 1, in three forms interleaved round by round:

- json:        `{"image": {"data": base64 PNG}, "sigma": 3}`, answered as JSON (base64 PNG)
- binary-json: the PNG as the body, `?sigma=3`, answered as JSON
- binary:      the PNG as the body, `?sigma=3`, `Accept: image/png`: the PNG as the answer
- binary-pnm:  the same image as an uncompressed binary PNM (P6, made by the service from the PNG)
               as the body, `Accept: image/x-portable-anymap`: a P6 as the answer (no deflate
               either way; the same 8-bit samples and the same 8-bit kernel path)

For each form: the client's p50 latency and the server's mean decode, kernel and encode from
`Server-Timing` (medians over the rounds). Printed: p50 / (decode + kernel + encode) of the JSON
form (the HTTP and scheduling layer's share; the issue asks < 1.2) and decode + encode of each
binary form over the JSON form's (the issue asks <= 0.5).

    python3 bench/binary_bodies.py [--rounds 5] [--requests 200]
"""
import argparse
import base64
import json
import os
import statistics
import subprocess
import sys
import tempfile
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from robustness import ROOT, Server, binary  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--requests", type=int, default=200)
    args = ap.parse_args()
    s = Server("--workers", "1")
    home = open(os.path.join(ROOT, "tests", "data", "images", "home.jpg"), "rb").read()
    req = urllib.request.Request(
        s.base + "/v1/filter/resize",
        data=json.dumps({"image": {"data": base64.b64encode(home).decode()}, "width": 512, "height": 512}).encode(),
        headers={"content-type": "application/json", "accept": "image/png"},
    )
    png = urllib.request.urlopen(req, timeout=60).read()
    tmp = tempfile.mkdtemp(prefix="fovea-binary-")
    img = os.path.join(tmp, "home512.png")
    with open(img, "wb") as f:
        f.write(png)
    req = urllib.request.Request(
        s.base + "/v1/filter/resize?width=512&height=512",
        data=png,
        headers={"content-type": "image/png", "accept": "image/x-portable-anymap"},
    )
    pnm = urllib.request.urlopen(req, timeout=60).read()
    assert pnm.startswith(b"P6\n512 512\n255\n"), pnm[:20]
    pnm_path = os.path.join(tmp, "home512.ppm")
    with open(pnm_path, "wb") as f:
        f.write(pnm)
    common = ["--url", s.base, "--path", "/v1/filter/gaussian", "--params", '{"sigma": 3}',
              "--concurrency", "1", "--requests", str(args.requests), "--warmup", "1", "--json"]
    forms = {
        "json": ["--image", img],
        "binary-json": ["--image", img, "--binary"],
        "binary": ["--image", img, "--binary", "--accept-png"],
        "binary-pnm": ["--image", pnm_path, "--binary", "--accept", "image/x-portable-anymap"],
    }
    runs = {k: [] for k in forms}
    for _ in range(args.rounds):
        for name, extra in forms.items():
            out = subprocess.run([binary(), "loadtest", *common, *extra], capture_output=True, text=True, check=True)
            r = json.loads(out.stdout)
            assert r["statuses"] == {"200": args.requests}, r["statuses"]
            m = r["server_mean_ms"]
            runs[name].append({"p50": r["latency_ms"]["p50"], **{k: m[k] for k in ("queue", "decode", "kernel", "encode")}})
    s.stop()
    med = {n: {k: statistics.median(x[k] for x in v) for k in v[0]} for n, v in runs.items()}
    print(f"gaussian sigma 3, 512x512 RGB PNG ({len(png)} bytes), concurrency 1, {args.rounds} rounds x {args.requests} requests")
    print("| form | p50 ms | decode ms | kernel ms | encode ms | p50 / (decode + kernel + encode) | decode + encode / JSON form's |")
    print("|---|---|---|---|---|---|---|")
    j = med["json"]
    for n, m in med.items():
        work = m["decode"] + m["kernel"] + m["encode"]
        print(f"| {n} | {m['p50']:.2f} | {m['decode']:.2f} | {m['kernel']:.2f} | {m['encode']:.2f} | {m['p50'] / work:.2f} | {(m['decode'] + m['encode']) / (j['decode'] + j['encode']):.2f} |")
    print(json.dumps({"median": med, "runs": runs}))


if __name__ == "__main__":
    main()
