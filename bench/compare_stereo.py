#!/usr/bin/env python3
"""Times Fovea's stereo::disparity against OpenCV StereoSGBM (MODE_HH, block 3) on the four
Middlebury pairs of tests/data/middlebury-stereo and prints time ratios and accuracies.

Usage (from anywhere): python3 bench/compare_stereo.py [--no-rust]

1. Creates bench/.venv if missing (pip install numpy opencv-python-headless) and re-runs itself
   inside it.
2. Times cv2.StereoSGBM (MODE_HH, blockSize 3, P1 = 8*3*9, P2 = 32*3*9, uniqueness 10,
   speckle 100/2, disp12MaxDiff 1) with 2 threads, best of 7, on each pair; numDisparities is the
   pair's range rounded up to a multiple of 16 (16, 32, 64, 64; OpenCV's constraint) and also
   prints its bad>1 nonocc % (invalid counted wrong, no filling).
3. Runs `cargo bench --bench stereo` (release, RAYON_NUM_THREADS=2), reads
   $CARGO_TARGET_DIR/criterion/stereo/<pair>/new/estimates.json and .../bp-<pair>/... (medians)
   and prints ours / OpenCV for SGM (the default) and BP.
"""
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from peers import best_of, ensure_venv  # noqa: E402

DATA = os.path.join(ROOT, "tests", "data", "middlebury-stereo")
PAIRS = [("tsukuba", 16), ("venus", 20), ("teddy", 60), ("cones", 60)]


def main():
    ensure_venv()
    import cv2
    import numpy as np

    cv2.setNumThreads(2)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    env = dict(os.environ, RAYON_NUM_THREADS="2")
    if "--no-rust" not in sys.argv:
        # Build first, so the OpenCV timings and ours run back to back.
        subprocess.check_call(["cargo", "bench", "--bench", "stereo", "--no-run"], cwd=ROOT, env=env)
    load = os.getloadavg()
    ocv = {}
    for scene, maxd in PAIRS:
        left = cv2.imread(os.path.join(DATA, scene, "imL.png"))
        right = cv2.imread(os.path.join(DATA, scene, "imR.png"))
        nd = (maxd + 15) // 16 * 16
        sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=3,
                                     P1=8 * 3 * 9, P2=32 * 3 * 9, disp12MaxDiff=1,
                                     uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                     mode=cv2.StereoSGBM_MODE_HH)
        ms = best_of(lambda: sgbm.compute(left, right))
        d = sgbm.compute(left, right).astype(np.float32) / 16.0
        scale = float(open(os.path.join(DATA, scene, "info.txt")).read().split()[0])
        gt = cv2.imread(os.path.join(DATA, scene, "groundtruth.png"), cv2.IMREAD_GRAYSCALE)
        mask = cv2.imread(os.path.join(DATA, scene, "nonocc.png"), cv2.IMREAD_GRAYSCALE)
        sel = (mask == 255) & (gt > 0)
        err = np.abs(d - gt.astype(np.float32) / scale)
        bad = ((d < 0) | (err > 1))[sel].mean() * 100
        ocv[scene] = ms
        print(f"opencv {scene}: {ms:.1f} ms, {nd} disparities, bad>1 nonocc {bad:.2f} %")
    if "--no-rust" in sys.argv:
        return
    subprocess.check_call(["cargo", "bench", "--bench", "stereo"], cwd=ROOT, env=env)
    print(f"load average before the run: {load}")
    print("| pair | OpenCV SGBM HH (ms) | Fovea SGM (ms) | ratio | Fovea BP (ms) | ratio |")
    print("|---|---:|---:|---:|---:|---:|")

    def ours(name):
        path = os.path.join(target, "criterion", "stereo", name, "new", "estimates.json")
        with open(path) as f:
            return json.load(f)["median"]["point_estimate"] / 1e6

    for scene, _ in PAIRS:
        sgm, bp = ours(scene), ours("bp-" + scene)
        print(f"| {scene} | {ocv[scene]:.1f} | {sgm:.1f} | {sgm / ocv[scene]:.2f} | {bp:.1f} | {bp / ocv[scene]:.2f} |")


if __name__ == "__main__":
    main()
