#!/usr/bin/env python3
"""Times Fovea's default dense flow (`accurate`) against OpenCV DIS (medium preset) on the six
Middlebury pairs of tests/data/middlebury-flow/ and prints EPEs and time ratios.

Usage (from anywhere): python3 bench/compare_flow.py [--no-rust] [--fast]

With `--fast`: Fovea's `method: "fast"` (dense inverse search) through the service instead of
the criterion bench: a release `fovea serve` on loopback, per sequence interleaved with OpenCV
DIS medium (2 threads, best of 7): our kernel time from `Server-Timing` (best of 5) and our
EPE from the `raw` flow in the answer, and prints the ratios and the machine's load.

1. Creates bench/.venv if missing (pip install numpy opencv-python-headless) and re-runs itself
   inside it.
2. For each sequence: OpenCV DIS medium on the 8-bit gray frames with 2 threads, best of 7, and
   its average EPE over known ground-truth pixels.
3. Runs `cargo bench --bench flow -- flow_accurate` (release) with RAYON_NUM_THREADS=2, reads
   $CARGO_TARGET_DIR/criterion/flow_accurate/<Sequence>/new/estimates.json (mean of the
   samples) and prints ours / DIS. Needs `[[bench]] name = "flow" harness = false` in Cargo.toml.
"""
import base64
import json
import os
import subprocess
import sys
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import Service, b64, best_of, ensure_venv  # noqa: E402


HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.path.join(ROOT, "tests", "data", "middlebury-flow")
SEQUENCES = ["Dimetrodon", "Grove2", "Hydrangea", "RubberWhale", "Urban2", "Venus"]


def read_flo(path):
    import numpy as np

    d = open(path, "rb").read()
    w, h = np.frombuffer(d[4:12], np.int32)
    return np.frombuffer(d[12:], np.float32).reshape(h, w, 2)


def epe(f, g):
    import numpy as np

    k = (np.abs(g) < 1e9).all(-1)
    return float(np.sqrt(((f - g) ** 2).sum(-1))[k].mean())


def fast_through_service():
    """`method: "fast"` through the service beside OpenCV DIS medium, interleaved per pair."""
    import cv2
    import numpy as np

    cv2.setNumThreads(2)
    rows = []
    load0 = os.getloadavg()[0]
    with Service() as s:
        for seq in SEQUENCES:
            d = os.path.join(DATA, seq)
            p1, p2 = (os.path.join(d, f"frame1{i}_gray.png") for i in (0, 1))
            a = cv2.imread(p1, cv2.IMREAD_GRAYSCALE)
            b = cv2.imread(p2, cv2.IMREAD_GRAYSCALE)
            g = read_flo(os.path.join(d, "flow10.flo"))
            body = {"frame1": {"data": b64(open(p1, "rb").read())},
                    "frame2": {"data": b64(open(p2, "rb").read())}, "method": "fast"}
            dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
            cv_ms = best_of(lambda: dis.calc(a, b, None), 7)
            ours_ms, ans = s.kernel_ms("/v1/flow/dense", body, 5)
            cv_ms = min(cv_ms, best_of(lambda: dis.calc(a, b, None), 7))
            f = ans["flow"]
            ours = np.frombuffer(base64.b64decode(f["data"]), "<f4").reshape(f["height"], f["width"], 2)
            rows.append((seq, a.shape, ours_ms, cv_ms, epe(ours, g), epe(dis.calc(a, b, None), g)))
    load1 = os.getloadavg()[0]
    print(f"load average (1 min) before / after: {load0:.2f} / {load1:.2f}")
    print("| sequence | size | Fovea fast (ms) | DIS medium (ms) | ratio | Fovea fast EPE | DIS medium EPE |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for seq, sh, o, c, e, ec in rows:
        print(f"| {seq} | {sh[1]}x{sh[0]} | {o:.1f} | {c:.1f} | {o / c:.2f} | {e:.3f} | {ec:.3f} |")
    n = len(rows)
    mo = sum(r[4] for r in rows) / n
    mc = sum(r[5] for r in rows) / n
    ratios = [r[2] / r[3] for r in rows]
    print(f"| mean | | | | {sum(ratios) / n:.2f} (max {max(ratios):.2f}) | {mo:.3f} | {mc:.3f} |")


def main():
    ensure_venv(('cv2', 'numpy'), ('numpy', 'opencv-python-headless'))
    if "--fast" in sys.argv:
        fast_through_service()
        return
    import cv2
    import numpy as np

    cv2.setNumThreads(2)
    dis_ms, dis_epe = {}, {}
    for s in SEQUENCES:
        a = cv2.imread(os.path.join(DATA, s, "frame10_gray.png"), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(os.path.join(DATA, s, "frame11_gray.png"), cv2.IMREAD_GRAYSCALE)
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        dis_ms[s] = best_of(lambda: dis.calc(a, b, None))
        f = dis.calc(a, b, None)
        g = read_flo(os.path.join(DATA, s, "flow10.flo"))
        k = (np.abs(g) < 1e9).all(-1)
        dis_epe[s] = float(np.sqrt(((f - g) ** 2).sum(-1))[k].mean())
    ours = {}
    if "--no-rust" not in sys.argv:
        env = dict(os.environ, RAYON_NUM_THREADS="2")
        subprocess.check_call(["cargo", "bench", "--bench", "flow", "--", "flow_accurate"], cwd=ROOT, env=env)
        target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
        for s in SEQUENCES:
            p = os.path.join(target, "criterion", "flow_accurate", s, "new", "estimates.json")
            with open(p) as fh:
                ours[s] = json.load(fh)["mean"]["point_estimate"] / 1e6
    print(f"{'sequence':<12} {'DIS EPE':>8} {'DIS ms':>8} {'ours ms':>9} {'ratio':>7}")
    for s in SEQUENCES:
        o = ours.get(s)
        print(f"{s:<12} {dis_epe[s]:>8.3f} {dis_ms[s]:>8.1f} "
              f"{(f'{o:9.1f}' if o else '        -')} {(f'{o / dis_ms[s]:7.1f}' if o else '      -')}")


if __name__ == "__main__":
    main()
