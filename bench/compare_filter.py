#!/usr/bin/env python3
"""Times OpenCV (best of 7 before and 7 after our benches, 2 threads) on the inputs
benches/filter_order.rs uses and prints ours / OpenCV ratios from criterion's estimates.json,
with the load average before and after.

Usage: python3 bench/compare_filter.py [--no-run] [FILTER]
  --no-run   do not run `cargo bench --bench filter_order`, only read existing estimates.
  FILTER     passed to criterion (e.g. `bilateral` runs only the bilateral benches).
Creates bench/.venv (numpy, opencv-python-headless) when they are missing. The criterion
directory is $CARGO_TARGET_DIR/criterion (default target/criterion).
"""
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


sys.path.insert(0, HERE)
from peers import best_of, ensure_venv  # noqa: E402

ensure_venv()
import cv2  # noqa: E402
import numpy as np  # noqa: E402


def pattern(w, h, c):
    """Same as `pattern` in benches/filter_order.rs."""
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    planes = []
    for k in range(c):
        hh = ((x * 2654435761) ^ (y * 40503) ^ (k * 9176)) % 64
        planes.append(((x // 3 + y // 5 + k * 40 + hh) % 256).astype(np.uint8))
    return planes[0] if c == 1 else np.dstack(planes)


def main():
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    cv2.setNumThreads(2)
    gray = pattern(2048, 2048, 1)
    rgb = pattern(1024, 1024, 3)  # channel order is irrelevant to the timing
    k7 = np.ones((7, 7), np.uint8)
    def time_cv():
        return {
            "median5": best_of(lambda: cv2.medianBlur(gray, 5)),
            "erode7": best_of(lambda: cv2.erode(gray, k7)),
            "bilateral19": best_of(lambda: cv2.bilateralFilter(rgb, 19, 25, 3)),
            "bilateral11": best_of(lambda: cv2.bilateralFilter(rgb, 11, 25, 3)),
            # d = 0: OpenCV's window for sigma_space 3, radius cvRound(4.5) = 4 (d = 9).
            "bilateral9": best_of(lambda: cv2.bilateralFilter(rgb, 0, 25, 3)),
        }

    cv = time_cv()
    if "--no-run" not in sys.argv:
        env = dict(os.environ)
        extra = [a for a in sys.argv[1:] if not a.startswith("--")]
        subprocess.check_call(
            ["cargo", "bench", "--bench", "filter_order", "--"] + extra, cwd=ROOT, env=env
        )
        # OpenCV again after our benches, keeping the best: the machine's load drifts.
        cv = {k: min(v, w) for (k, v), w in zip(cv.items(), time_cv().values())}
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    crit = os.path.join(target, "criterion", "filter_order")
    rows = [
        ("median5_gray2048_u8", "median5"),
        ("median5_gray2048_f32", "median5"),
        ("erode7_gray2048_u8", "erode7"),
        ("erode7_gray2048_f32", "erode7"),
        ("bilateral_d19_rgb1024_u8", "bilateral19"),
        ("bilateral_d19_rgb1024_f32", "bilateral19"),
        ("bilateral_d11_rgb1024_u8", "bilateral11"),
        ("bilateral_d11_rgb1024_f32", "bilateral11"),
        ("bilateral_d9_rgb1024_u8", "bilateral9"),
        ("bilateral_d9_rgb1024_f32", "bilateral9"),
        ("bilateral_grid_rgb1024", "bilateral19"),
    ]
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(f"OpenCV {cv2.__version__}, 2 threads, best of 7 (+7 after); ours: criterion median")
    print(f"{'bench':28} {'ours ms':>9} {'OpenCV ms':>10} {'ratio':>7}")
    for name, key in rows:
        path = os.path.join(crit, name, "new", "estimates.json")
        if not os.path.exists(path):
            print(f"{name:28} {'missing':>9}")
            continue
        with open(path) as f:
            ns = json.load(f)["median"]["point_estimate"]
        ours = ns / 1e6
        ref = cv[key]
        print(f"{name:28} {ours:9.2f} {ref:10.2f} {ours / ref:7.2f}")


if __name__ == "__main__":
    main()
