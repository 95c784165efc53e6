#!/usr/bin/env python3
"""Generates the OpenCV reference outputs under tests/data/filter/ used by tests/filter_opencv.rs.

Input: a crop of OpenCV's sample baboon.jpg (../shared copy, see tests/data/filter/SOURCE.md).
Every output is an 8-bit PNG written by OpenCV itself (RGB order on disk, as the Rust side
loads it). Run: python3 bench/gen_filter_fixtures.py [path/to/baboon.jpg]
Creates bench/.venv with opencv-python-headless and numpy when they are missing.
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from peers import ensure_venv  # noqa: E402

ensure_venv()
import cv2  # noqa: E402
import numpy as np  # noqa: E402


SRC = sys.argv[1] if len(sys.argv) > 1 else "/work/shared/data/opencv-test-images/baboon.jpg"
OUT = os.path.join(HERE, "..", "tests", "data", "filter")
os.makedirs(OUT, exist_ok=True)
cv2.setNumThreads(1)


def save(name, img):
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    cv2.imwrite(os.path.join(OUT, name + ".png"), img)


def disk(n):
    r = (n - 1) // 2
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return (x * x + y * y <= r * r).astype(np.uint8)


bgr = cv2.imread(SRC, cv2.IMREAD_COLOR)
# An odd-sized crop (exercises CLAHE's padding and the rank filters' borders).
bgr = bgr[200:261, 150:233].copy()
gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
binary = ((gray > 128) * 255).astype(np.uint8)
save("in_rgb", bgr)
save("in_gray", gray)
save("in_binary", binary)

for k in (3, 5, 7):
    save(f"median{k}_gray", cv2.medianBlur(gray, k))
    save(f"median{k}_rgb", cv2.medianBlur(bgr, k))
for k in (3, 7):
    sq = np.ones((k, k), np.uint8)
    save(f"erode{k}_gray", cv2.erode(gray, sq))
    save(f"dilate{k}_gray", cv2.dilate(gray, sq))
save("erode5x2_gray", cv2.erode(gray, np.ones((5, 5), np.uint8), iterations=2))
d7 = disk(7)
for name, op in (("erode", cv2.MORPH_ERODE), ("dilate", cv2.MORPH_DILATE),
                 ("open", cv2.MORPH_OPEN), ("close", cv2.MORPH_CLOSE)):
    save(f"{name}_disk7_binary", cv2.morphologyEx(binary, op, d7))
    save(f"{name}_disk7_gray", cv2.morphologyEx(gray, op, d7))
save("open_cross5_binary", cv2.morphologyEx(binary, cv2.MORPH_OPEN,
                                            cv2.getStructuringElement(cv2.MORPH_CROSS, (5, 5))))
save("equalize_gray", cv2.equalizeHist(gray))
save("clahe_default_gray", cv2.createCLAHE().apply(gray))
save("clahe_2_4x3_gray", cv2.createCLAHE(clipLimit=2.0, tileGridSize=(4, 3)).apply(gray))
save("bilateral_d9_c25_s3_gray", cv2.bilateralFilter(gray, 9, 25, 3))
save("bilateral_d9_c25_s3_rgb", cv2.bilateralFilter(bgr, 9, 25, 3))
save("bilateral_auto_c40_s2_rgb", cv2.bilateralFilter(bgr, -1, 40, 2))
print("wrote", len(os.listdir(OUT)), "files to", os.path.normpath(OUT), "with OpenCV", cv2.__version__)
