#!/usr/bin/env python3
"""Issue 17's speed figure: chessboard corners + calibration of OpenCV's 13 left images
(tests/data/opencv-calibration/leftNN.jpg, 640 x 480, 9 x 6 inner corners) beside OpenCV.

    python3 bench/compare_calib.py [rounds]

Ours: the `kernel` phase of Server-Timing of one `/v1/calibrate/camera` request with the 13
images (release service, one worker, kernels on both cores through rayon): corner finding,
sub-pixel refinement (11 x 11) and Zhang + joint LM, decoding excluded. OpenCV 5.1 (2 threads):
`findChessboardCorners` (default flags) + `cornerSubPix` (11 x 11, 30 iterations, eps 0.001)
on each decoded gray image, then `calibrateCamera` (flags 0). The two are run interleaved,
`rounds` times each (default 7), and the best of each is kept; the ratio ours / OpenCV is
printed with the accuracy figures of both runs (rms, fx, fy, cx, cy).
"""
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import ROOT, Service, b64, ensure_venv  # noqa: E402

ensure_venv()
import cv2  # noqa: E402
import numpy as np  # noqa: E402

DATA = os.path.join(ROOT, "tests", "data", "opencv-calibration")
NUMS = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
PATTERN = (9, 6)
CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)


def opencv(images):
    obj = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : PATTERN[0], 0 : PATTERN[1]].T.reshape(-1, 2)
    pts = []
    for img in images:
        ok, c = cv2.findChessboardCorners(img, PATTERN)
        assert ok
        pts.append(cv2.cornerSubPix(img, c, (11, 11), (-1, -1), CRIT))
    rms, k, d, _, _ = cv2.calibrateCamera([obj] * len(pts), pts, images[0].shape[::-1], None, None)
    return rms, k


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    cv2.setNumThreads(2)
    files = [open(os.path.join(DATA, f"left{n}.jpg"), "rb").read() for n in NUMS]
    images = [cv2.imdecode(np.frombuffer(f, np.uint8), cv2.IMREAD_GRAYSCALE) for f in files]
    body = {"images": [{"data": b64(f)} for f in files], "pattern": list(PATTERN)}
    with Service() as svc:
        svc.post("/v1/calibrate/camera", body)
        opencv(images)
        ours, theirs = [], []
        for _ in range(rounds):
            answer, phases = svc.post("/v1/calibrate/camera", body)
            ours.append(phases["kernel"])
            t = time.perf_counter()
            rms, k = opencv(images)
            theirs.append((time.perf_counter() - t) * 1e3)
    a, b = min(ours), min(theirs)
    ka = answer["K"]
    print(f"ours   {a:8.1f} ms  rms {answer['rms']:.4f}  fx {ka[0][0]:.2f} fy {ka[1][1]:.2f} cx {ka[0][2]:.2f} cy {ka[1][2]:.2f}")
    print(f"OpenCV {b:8.1f} ms  rms {rms:.4f}  fx {k[0,0]:.2f} fy {k[1,1]:.2f} cx {k[0,2]:.2f} cy {k[1,2]:.2f}")
    print(f"ours / OpenCV = {a / b:.2f} (best of {rounds} interleaved; all ours {[round(x) for x in ours]}, OpenCV {[round(x) for x in theirs]})")


if __name__ == "__main__":
    main()
