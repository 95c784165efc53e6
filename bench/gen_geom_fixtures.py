#!/usr/bin/env python3
"""Generates the cv2 reference fixtures in tests/data/geom/ for resize and pyramid tests.

Run through bench/gen_geom_fixtures.sh (creates bench/.venv with opencv-python-headless).
File format (*.f32): three little-endian u32 (width, height, channels) then width*height*channels
little-endian f32 samples, row-major, channels interleaved (the layout of fovea's Image).
"""
import os
import struct
import sys

import cv2
import numpy as np

OUT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "data", "geom")


def save(name, arr):
    arr = np.asarray(arr, dtype=np.float32)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    h, w, c = arr.shape
    with open(os.path.join(OUT, name + ".f32"), "wb") as f:
        f.write(struct.pack("<III", w, h, c))
        f.write(arr.astype("<f4").tobytes())


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(20261212)
    a = rng.random((11, 15, 3), dtype=np.float32)  # 15 x 11, RGB
    b = rng.random((12, 16), dtype=np.float32)  # 16 x 12, gray
    save("in_a", a)
    save("in_b", b)
    methods = {
        "nearest": cv2.INTER_NEAREST,
        "bilinear": cv2.INTER_LINEAR,
        "bicubic": cv2.INTER_CUBIC,
        "area": cv2.INTER_AREA,
    }
    targets = {
        "a": (a, [(26, 19), (7, 5), (6, 20), (30, 22)]),
        "b": (b, [(8, 6), (5, 5), (40, 7)]),
    }
    for key, (img, sizes) in targets.items():
        for (w, h) in sizes:
            for mname, m in methods.items():
                save(f"resize_{key}_{mname}_{w}x{h}", cv2.resize(img, (w, h), interpolation=m))
        save(f"pyrdown_{key}", cv2.pyrDown(img))
        ih, iw = img.shape[:2]
        for (w, h) in [(2 * iw, 2 * ih), (2 * iw - 1, 2 * ih - 1), (2 * iw + 1, 2 * ih + 1)]:
            save(f"pyrup_{key}_{w}x{h}", cv2.pyrUp(img, dstsize=(w, h)))
    print("cv2", cv2.__version__, "->", os.path.abspath(OUT))


if __name__ == "__main__":
    main()
