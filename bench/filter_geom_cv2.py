#!/usr/bin/env python3
"""cv2 timings for the operations in benches/filter_geom.rs (best of 7, ms, 2 threads).

Usage: bench/filter_geom_cv2.sh (creates bench/.venv). Inputs: float32 noise of the same sizes,
and tests/data/hough/{sudoku_edges,smarties}.png.
"""
import os
import time

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "tests", "data", "hough")


def best(f, n=7):
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t) * 1e3


def main():
    cv2.setNumThreads(2)
    rng = np.random.default_rng(1)
    big = rng.random((2048, 2048, 3), dtype=np.float32)
    mid = rng.random((1024, 1024, 3), dtype=np.float32)
    rows = [
        ("resize_nearest_2048_to_1536_rgb", lambda: cv2.resize(big, (1536, 1536), interpolation=cv2.INTER_NEAREST)),
        ("resize_bilinear_2048_to_1536_rgb", lambda: cv2.resize(big, (1536, 1536), interpolation=cv2.INTER_LINEAR)),
        ("resize_bicubic_1024_to_2048_rgb", lambda: cv2.resize(mid, (2048, 2048), interpolation=cv2.INTER_CUBIC)),
        ("resize_area_2048_to_683_rgb", lambda: cv2.resize(big, (683, 683), interpolation=cv2.INTER_AREA)),
        ("resize_area_2048_to_1024_rgb", lambda: cv2.resize(big, (1024, 1024), interpolation=cv2.INTER_AREA)),
        ("pyr_down_2048_rgb", lambda: cv2.pyrDown(big)),
        ("pyr_up_1024_to_2048_rgb", lambda: cv2.pyrUp(mid)),
    ]
    edges = cv2.imread(os.path.join(DATA, "sudoku_edges.png"), cv2.IMREAD_GRAYSCALE)
    rows.append(("hough_lines_sudoku_edges", lambda: cv2.HoughLines(edges, 1, np.pi / 180, 150)))
    sm = cv2.imread(os.path.join(DATA, "smarties.png"), cv2.IMREAD_GRAYSCALE)
    rows.append(("hough_circles_smarties (u8, incl. medianBlur 5)", lambda: cv2.HoughCircles(
        cv2.medianBlur(sm, 5), cv2.HOUGH_GRADIENT, 1, 20, param1=100, param2=30, minRadius=15, maxRadius=40)))
    print("cv2", cv2.__version__)
    for name, f in rows:
        print(f"{name:50s} {best(f):8.2f} ms")


if __name__ == "__main__":
    main()
