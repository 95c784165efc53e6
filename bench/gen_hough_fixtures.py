#!/usr/bin/env python3
"""Generates the cv2 peer fixtures in tests/data/hough/ (run via bench/gen_hough_fixtures.sh).

* sudoku_edges.png: cv2.Canny(sudoku.png gray, 50, 150) (0/255, 8-bit gray).
* sudoku_lines_cv2.txt: cv2.HoughLinesWithAccumulator(edges, 1, pi/180, 150), one line
  "rho theta votes" per detected line, in cv2's order (votes descending).
* smarties_circles_cv2.txt: cv2.HoughCircles(medianBlur(gray, 5), HOUGH_GRADIENT, dp=1,
  minDist=10, param1=100, param2=30, minRadius=1, maxRadius=30) as "x y r" lines (not ground
  truth: a peer's answer on a real photo).
"""
import os
import sys

import cv2
import numpy as np

SRC = sys.argv[1]  # folder holding OpenCV's sample images (sudoku.png, smarties.png)
OUT = sys.argv[2]


def main():
    os.makedirs(OUT, exist_ok=True)
    g = cv2.imread(os.path.join(SRC, "sudoku.png"), cv2.IMREAD_GRAYSCALE)
    e = cv2.Canny(g, 50, 150, apertureSize=3)
    cv2.imwrite(os.path.join(OUT, "sudoku_edges.png"), e)
    lines = cv2.HoughLinesWithAccumulator(e, 1, np.pi / 180, 150)
    with open(os.path.join(OUT, "sudoku_lines_cv2.txt"), "w") as f:
        for rho, theta, votes in lines.reshape(-1, 3):
            f.write(f"{rho:.6f} {theta:.9f} {int(votes)}\n")
    s = cv2.imread(os.path.join(SRC, "smarties.png"), cv2.IMREAD_GRAYSCALE)
    c = cv2.HoughCircles(cv2.medianBlur(s, 5), cv2.HOUGH_GRADIENT, 1, 10,
                         param1=100, param2=30, minRadius=1, maxRadius=30)
    with open(os.path.join(OUT, "smarties_circles_cv2.txt"), "w") as f:
        for x, y, r in c[0]:
            f.write(f"{x:.2f} {y:.2f} {r:.2f}\n")
    print("cv2", cv2.__version__, len(lines), "lines,", len(c[0]), "circles ->", os.path.abspath(OUT))


if __name__ == "__main__":
    main()
