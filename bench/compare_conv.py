#!/usr/bin/env python3
"""Times Fovea's convolution kernels against OpenCV on the same inputs and prints the ratios.

Usage (from anywhere): python3 bench/compare_conv.py [--no-rust]

1. Creates bench/.venv if missing (pip install numpy opencv-python-headless scipy) and re-runs
   itself inside it.
2. Writes the inputs to bench/out/: rgb2048.f32 (2048 x 2048 x 3), gray2048.f32 (2048 x 2048),
   kernel9.f32 (9 x 9, normalised), raw little-endian float32, values in [0, 1) (u8 copies for
   OpenCV's 8-bit Gaussian are the same values * 255).
3. Times OpenCV with 2 threads, best of 7: GaussianBlur sigma 3 on the u8 RGB image (OpenCV's
   u8 rule gives 19x19) and on the f32 image (25x25, the rule Fovea uses), filter2D 9x9 on the
   f32 gray image, all BORDER_REFLECT_101.
4. Runs `cargo bench --bench filter_conv` (release; the bench reads bench/out/ when present,
   criterion's estimate is the mean of its samples) with RAYON_NUM_THREADS=2, reads
   $CARGO_TARGET_DIR/criterion/conv/<name>/new/estimates.json and prints ours / OpenCV.
"""
import json
import os
import subprocess
import sys
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import best_of, ensure_venv  # noqa: E402


HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main():
    ensure_venv(('cv2', 'numpy', 'scipy'), ('numpy', 'opencv-python-headless', 'scipy'))
    import cv2
    import numpy as np

    cv2.setNumThreads(2)
    out = os.path.join(HERE, "out")
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(7)
    rgb8 = rng.integers(0, 256, size=(2048, 2048, 3), dtype=np.uint8)
    rgb = rgb8.astype(np.float32) / np.float32(255)
    gray = rng.random((2048, 2048), dtype=np.float32)
    k9 = rng.random((9, 9), dtype=np.float32)
    k9 /= k9.sum()
    rgb.tofile(os.path.join(out, "rgb2048.f32"))
    gray.tofile(os.path.join(out, "gray2048.f32"))
    k9.tofile(os.path.join(out, "kernel9.f32"))

    b = cv2.BORDER_REFLECT_101
    cv = {
        "gaussian u8 (19x19)": best_of(lambda: cv2.GaussianBlur(rgb8, (0, 0), 3, borderType=b)),
        "gaussian f32 (25x25)": best_of(lambda: cv2.GaussianBlur(rgb, (0, 0), 3, borderType=b)),
        # filter2D correlates; flip to convolve (same cost).
        "filter2D 9x9 f32": best_of(lambda: cv2.filter2D(gray, -1, k9[::-1, ::-1].copy(), borderType=b)),
    }
    for k, v in cv.items():
        print(f"opencv {k:24s} {v:8.2f} ms")
    if "--no-rust" in sys.argv:
        return
    env = dict(os.environ, RAYON_NUM_THREADS="2")
    subprocess.check_call(["cargo", "bench", "--bench", "filter_conv"], cwd=ROOT, env=env)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))

    def ours(name):
        p = os.path.join(target, "criterion", "conv", name, "new", "estimates.json")
        with open(p) as f:
            return json.load(f)["mean"]["point_estimate"] / 1e6

    rows = [
        ("gaussian8_rgb2048_s3", "gaussian u8 (19x19)"),
        ("gaussian_rgb2048_s3", "gaussian u8 (19x19)"),
        ("gaussian_rgb2048_s3", "gaussian f32 (25x25)"),
        ("filter2d9_gray2048_direct", "filter2D 9x9 f32"),
        ("filter2d9_gray2048_auto", "filter2D 9x9 f32"),
        ("filter2d9_gray2048_fft", "filter2D 9x9 f32"),
    ]
    print(f"\n{'fovea bench':28s} {'ms':>8s}   {'vs opencv':24s} {'ms':>8s}  ratio")
    for mine, theirs in rows:
        a, b_ = ours(mine), cv[theirs]
        print(f"{mine:28s} {a:8.2f}   {theirs:24s} {b_:8.2f}  {a / b_:5.2f}x")


if __name__ == "__main__":
    main()
