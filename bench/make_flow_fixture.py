#!/usr/bin/env python3
"""Generates tests/data/middlebury-flow/rubberwhale_lk.csv: Shi-Tomasi corners of RubberWhale
frame10 (cv2.goodFeaturesToTrack, 500 corners, quality 0.01, min distance 7, block 3) and
OpenCV's pyramidal Lucas-Kanade tracks of them (cv2.calcOpticalFlowPyrLK, 21x21 window,
maxLevel 2 = 3 levels, 30 iterations / eps 0.01). Run once with any Python that has
numpy + opencv-python-headless; the Rust test recomputes our tracks on the same points.

Columns: x, y (corner, pixels), status (OpenCV), x2, y2 (OpenCV's tracked position).
"""
import os
import sys

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "middlebury-flow")


def main():
    seq = os.path.join(ROOT, "RubberWhale")
    f1 = cv2.imread(os.path.join(seq, "frame10_gray.png"), cv2.IMREAD_GRAYSCALE)
    f2 = cv2.imread(os.path.join(seq, "frame11_gray.png"), cv2.IMREAD_GRAYSCALE)
    pts = cv2.goodFeaturesToTrack(f1, maxCorners=500, qualityLevel=0.01, minDistance=7, blockSize=3)
    pts = pts.reshape(-1, 1, 2).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    p2, st, _err = cv2.calcOpticalFlowPyrLK(f1, f2, pts, None, winSize=(21, 21), maxLevel=2, criteria=crit)
    out = os.path.join(ROOT, "rubberwhale_lk.csv")
    with open(out, "w") as fh:
        fh.write(f"# cv2 {cv2.__version__}: goodFeaturesToTrack(500, 0.01, 7, blockSize=3) + "
                 "calcOpticalFlowPyrLK(win 21x21, maxLevel 2, 30 it, eps 0.01)\n")
        fh.write("x,y,status,x2,y2\n")
        for p, q, s in zip(pts.reshape(-1, 2), p2.reshape(-1, 2), st.reshape(-1)):
            fh.write(f"{p[0]:.4f},{p[1]:.4f},{int(s)},{q[0]:.6f},{q[1]:.6f}\n")
    print(f"wrote {out}: {len(pts)} points, {int(st.sum())} tracked", file=sys.stderr)


if __name__ == "__main__":
    main()
