#!/usr/bin/env python3
"""Issue 3's speed table: Fovea's kernel time (the `kernel` phase of `Server-Timing`, through the
real service) beside OpenCV on the same input and the same cores, as ratios ours / OpenCV.

Usage: python3 bench/compare_filtering.py [--markdown]
Creates bench/.venv (numpy, opencv-python-headless) when missing, builds and starts the release
service on a free loopback port (one worker: a request gets both cores through rayon), sends
each input once as a PNG (8-bit) or raw f32 (the 9x9 convolution, which OpenCV's figure runs on
f32), and times OpenCV with 2 threads on the same arrays. Both sides: best of 7 after a warm-up.
The machine is shared: only the ratios of one run mean something; the load average is printed.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import Service, b64, best_of, ensure_venv  # noqa: E402

ensure_venv()
import cv2  # noqa: E402
import numpy as np  # noqa: E402


def png(img):
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert ok
    return b64(buf.tobytes())


def main():
    cv2.setNumThreads(2)
    rng = np.random.default_rng(3)
    # Smooth-ish natural statistics: noise blurred a little, so PNGs stay small and medians /
    # bilateral see real structure; the kernels' work does not depend on the content.
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (2048, 2048, 3), dtype=np.uint8), (0, 0), 1.5)
    gray = cv2.cvtColor(rgb, cv2.COLOR_BGR2GRAY)
    gray_f = rng.random((2048, 2048), dtype=np.float32)
    k9 = rng.random((9, 9), dtype=np.float32)
    k9 /= k9.sum()
    rgb1k = np.ascontiguousarray(rgb[:1024, :1024])
    b = cv2.BORDER_REFLECT_101
    rows = [
        (
            "Gaussian RGB 2048², sigma 3",
            "/v1/filter/gaussian",
            {"image": {"data": png(rgb)}, "sigma": 3.0, "padding": "reflect"},
            lambda: cv2.GaussianBlur(rgb, (0, 0), 3, borderType=b),
        ),
        (
            "median 5, gray 2048²",
            "/v1/filter/rank",
            {"image": {"data": png(gray)}, "op": "median", "size": 5},
            lambda: cv2.medianBlur(gray, 5),
        ),
        (
            "min 7 (erode 7x7), gray 2048²",
            "/v1/filter/morphology",
            {"image": {"data": png(gray)}, "op": "erode", "shape": "square", "size": 7},
            lambda: cv2.erode(gray, np.ones((7, 7), np.uint8)),
        ),
        (
            "9x9 convolution, gray f32 2048²",
            "/v1/filter/convolve",
            {
                "image": {"raw": b64(gray_f.tobytes()), "width": 2048, "height": 2048, "channels": 1},
                "kernel": k9.tolist(),
                "padding": "reflect",
                "encoding": "raw",
            },
            # filter2D correlates: flip to convolve (same cost).
            lambda: cv2.filter2D(gray_f, -1, k9[::-1, ::-1].copy(), borderType=b),
        ),
        (
            "bilateral RGB 1024², sigma_space 3, d 19",
            "/v1/filter/bilateral",
            {"image": {"data": png(rgb1k)}, "sigma_space": 3.0, "sigma_range": 25 / 255, "diameter": 19},
            lambda: cv2.bilateralFilter(rgb1k, 19, 25, 3),
        ),
        (
            "bilateral RGB 1024², sigma_space 3, default window (d 9 both)",
            "/v1/filter/bilateral",
            {"image": {"data": png(rgb1k)}, "sigma_space": 3.0, "sigma_range": 25 / 255},
            lambda: cv2.bilateralFilter(rgb1k, 0, 25, 3),
        ),
    ]
    load = os.getloadavg()
    results = []
    with Service(workers=1) as svc:
        for name, path, body, peer in rows:
            ours, _ = svc.kernel_ms(path, body)
            theirs = best_of(peer)
            results.append((name, ours, theirs))
            print(f"{name:58s} fovea {ours:8.2f} ms  opencv {theirs:8.2f} ms  {ours / theirs:5.2f}x",
                  flush=True)
    print(f"OpenCV {cv2.__version__}, 2 threads; load average before the run {load[0]:.1f}")
    if "--markdown" in sys.argv:
        print("\n| operation | ours / OpenCV |\n|---|---|")
        for name, ours, theirs in results:
            print(f"| {name} | {ours / theirs:.2f} |")


if __name__ == "__main__":
    main()
