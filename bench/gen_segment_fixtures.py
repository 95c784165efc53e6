#!/usr/bin/env python3
"""Regenerates tests/data/segment/: OpenCV connected-components fixtures and the BSDS500 SLIC
accuracy sample.

Usage (from anywhere): python3 bench/gen_segment_fixtures.py

- `cc_fruits_mask.png`: opencv-test-images/fruits.jpg, crop x 100..300, y 100..250, gray
  (cv2.IMREAD_GRAYSCALE) thresholded at 128 (255 above, 0 otherwise);
  `cc_noise_mask.png`: 97 x 61 uniform noise (numpy seed 14) thresholded at 0.45;
  `cc_<name>_cv2_8.png`, `cc_<name>_cv2_4.png`: cv2.connectedComponents(mask, connectivity=8 /
  4) labels (CV_32S, default algorithm), written as 16-bit PNG (the label itself).
- `bsds/<id>.jpg`, `bsds/<id>_seg<k>.png`, `bsds/<id>_bdry<k>.png`: BSDS500 test images 3063
  and 8068 with every annotator's segmentation and boundary map (copied from ../shared/data/bsds500-sample; its SOURCE.md).
"""
import os
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from peers import ensure_venv  # noqa: E402

OUT = os.path.join(ROOT, "tests", "data", "segment")
SHARED = os.path.join(ROOT, "..", "shared", "data")


def main():
    ensure_venv()
    import cv2
    import numpy as np

    os.makedirs(os.path.join(OUT, "bsds"), exist_ok=True)
    gray = cv2.imread(os.path.join(SHARED, "opencv-test-images", "fruits.jpg"), cv2.IMREAD_GRAYSCALE)
    fruits = ((gray[100:250, 100:300] > 128) * 255).astype(np.uint8)
    noise = ((np.random.default_rng(14).random((61, 97)) > 0.45) * 255).astype(np.uint8)
    for name, mask in (("fruits", fruits), ("noise", noise)):
        cv2.imwrite(os.path.join(OUT, f"cc_{name}_mask.png"), mask)
        for conn in (8, 4):
            n, labels = cv2.connectedComponents(mask, connectivity=conn)
            assert n <= 65536
            cv2.imwrite(os.path.join(OUT, f"cc_{name}_cv2_{conn}.png"), labels.astype(np.uint16))
            print(name, conn, "components:", n - 1)
    bsds = os.path.join(SHARED, "bsds500-sample")
    for i in ("3063", "8068"):
        shutil.copyfile(os.path.join(bsds, "images", f"{i}.jpg"), os.path.join(OUT, "bsds", f"{i}.jpg"))
        k = 1
        while os.path.exists(os.path.join(bsds, "derived", f"{i}_seg{k}.png")):
            for kind in ("seg", "bdry"):
                shutil.copyfile(
                    os.path.join(bsds, "derived", f"{i}_{kind}{k}.png"),
                    os.path.join(OUT, "bsds", f"{i}_{kind}{k}.png"),
                )
            k += 1
    print("cv2", cv2.__version__)


if __name__ == "__main__":
    main()
