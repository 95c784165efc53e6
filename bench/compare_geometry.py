#!/usr/bin/env python3
"""Issue 13's speed and accuracy figures beside OpenCV, on the same inputs and cores.

Usage: python3 bench/compare_geometry.py [--accuracy-only]

1. Accuracy on Oxford graf 1 -> 3 (tests/data/oxford-graf-homography): OpenCV ORB(4000) +
   BFMatcher(Hamming) knn ratio 0.8 + findHomography(RANSAC, 3 px), and Fovea's
   /v1/geometry/match, each scored by the mean distance between the image corners and centre of
   graf1 mapped by the estimate and by the ground truth H1to3p (the figure tests/geometry_graf.rs
   asserts on for ours).
2. Speed: the `kernel` phase of Server-Timing (release service, one worker, both cores through
   rayon; best of 7 after a warm-up) beside OpenCV with 2 threads (best of 7):
   - features + match + RANSAC on graf 1 -> 3 vs ORB(4000) + BFMatcher + findHomography;
   - warping a 2048x2048 RGB image by a homography (bilinear, 8-bit) vs cv2.warpPerspective.
Ratios ours / OpenCV; the machine is shared, so only ratios of one run mean something.
"""
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import ROOT, Service, b64, best_of, ensure_venv  # noqa: E402

ensure_venv()
import cv2  # noqa: E402
import numpy as np  # noqa: E402

DATA = os.path.join(ROOT, "tests", "data", "oxford-graf-homography")


def truth():
    text = open(os.path.join(DATA, "H1to3p.xml")).read()
    nums = re.search(r"<data>(.*)</data>", text, re.S).group(1).split()
    return np.array([float(v) for v in nums]).reshape(3, 3)


def corner_error(h, h_true, w, hgt):
    pts = np.array([[0, 0], [w - 1, 0], [w - 1, hgt - 1], [0, hgt - 1], [(w - 1) / 2, (hgt - 1) / 2]], np.float64)
    a = cv2.perspectiveTransform(pts[None], h)[0]
    b = cv2.perspectiveTransform(pts[None], h_true)[0]
    return float(np.linalg.norm(a - b, axis=1).mean())


def opencv_match(g1, g3):
    orb = cv2.ORB_create(nfeatures=4000)
    k1, d1 = orb.detectAndCompute(g1, None)
    k3, d3 = orb.detectAndCompute(g3, None)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(d1, d3, k=2)
    good = [m for m, n in (p for p in knn if len(p) == 2) if m.distance < 0.8 * n.distance]
    src = np.float32([k1[m.queryIdx].pt for m in good])
    dst = np.float32([k3[m.trainIdx].pt for m in good])
    h, mask = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
    return h, len(good), int(mask.sum())


def png(img):
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert ok
    return b64(buf.tobytes())


def main():
    cv2.setNumThreads(2)
    h_true = truth()
    i1 = cv2.imread(os.path.join(DATA, "graf1.png"))
    i3 = cv2.imread(os.path.join(DATA, "graf3.png"))
    g1 = cv2.cvtColor(i1, cv2.COLOR_BGR2GRAY)
    g3 = cv2.cvtColor(i3, cv2.COLOR_BGR2GRAY)
    hgt, w = g1.shape
    h_cv, n_good, n_in = opencv_match(g1, g3)
    err_cv = corner_error(h_cv, h_true, w, hgt)
    print(f"OpenCV ORB(4000)+ratio 0.8+RANSAC 3px: {n_good} matches, {n_in} inliers, mean corner+centre error {err_cv:.3f} px")
    if "--accuracy-only" in sys.argv:
        return
    with Service() as s:
        body = {
            "image_a": {"data": b64(open(os.path.join(DATA, "graf1.png"), "rb").read())},
            "image_b": {"data": b64(open(os.path.join(DATA, "graf3.png"), "rb").read())},
            "model": "homography",
        }
        ours_ms, ans = s.kernel_ms("/v1/geometry/match", body)
        h_ours = np.array(ans["matrix"], np.float64)
        err_ours = corner_error(h_ours, h_true, w, hgt)
        print(f"Fovea /v1/geometry/match: {len(ans['matches'])} matches, {len(ans['inliers'])} inliers, mean corner+centre error {err_ours:.3f} px")
        cv_ms = best_of(lambda: opencv_match(g1, g3))
        rows = [("features + match + RANSAC, graf 1 -> 3 (800x640)", ours_ms, cv_ms)]

        rng = np.random.default_rng(3)
        rgb = cv2.GaussianBlur(rng.integers(0, 256, (2048, 2048, 3), dtype=np.uint8), (0, 0), 1.5)
        hw = np.array([[0.9, 0.05, 40.0], [-0.04, 0.95, 30.0], [3e-5, 2e-5, 1.0]])
        body = {"image": {"data": png(rgb)}, "matrix": hw.tolist(), "interpolation": "bilinear"}
        ours_ms, _ = s.kernel_ms("/v1/geometry/warp", body)
        cv_ms = best_of(lambda: cv2.warpPerspective(rgb, hw, (2048, 2048), flags=cv2.INTER_LINEAR))
        rows.append(("warpPerspective bilinear, 2048x2048 RGB 8-bit", ours_ms, cv_ms))
    print(f"load average {os.getloadavg()[0]:.1f}")
    print("| operation | ours (ms) | OpenCV (ms) | ours / OpenCV |")
    print("|---|---|---|---|")
    for name, a, b in rows:
        print(f"| {name} | {a:.2f} | {b:.2f} | {a / b:.2f} |")


if __name__ == "__main__":
    main()
