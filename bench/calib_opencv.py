"""OpenCV's reference figures for the calibration accuracy tests (issue #17).

Reads tests/data/opencv-calibration/{left,right}NN.jpg (9 x 6 inner corners, square = 1 unit),
finds corners with cv2.findChessboardCorners + cv2.cornerSubPix (11 x 11 window, i.e. winSize
(5, 5), zeroZone (-1, -1), criteria EPS + COUNT, 30 iterations, eps 0.001: OpenCV's sample), then
runs cv2.calibrateCamera (flags 0) on the left and right sets, cv2.stereoCalibrate with each
camera's own intrinsics fixed (CALIB_FIX_INTRINSIC), cv2.stereoRectify (flags
CALIB_ZERO_DISPARITY, alpha -1) and measures the rectified corners' mean vertical offset
(undistortPoints with R1/P1 and R2/P2). Writes the JSON fixture
tests/data/opencv-calibration/opencv_reference.json (or the path given as argv[1]).

    python3 bench/calib_opencv.py
"""
import json
import os
import sys

from peers import ROOT, ensure_venv

ensure_venv()

import cv2  # noqa: E402
import numpy as np  # noqa: E402

DATA = os.path.join(ROOT, "tests", "data", "opencv-calibration")
PATTERN = (9, 6)
NUMS = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
WIN = int(os.environ.get("CALIB_WIN", "11"))
CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)


def corners(path):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    ok, c = cv2.findChessboardCorners(img, PATTERN)
    if not ok:
        return img.shape[::-1], None
    c = cv2.cornerSubPix(img, c, (WIN, WIN), (-1, -1), CRIT)
    return img.shape[::-1], c.reshape(-1, 2)


def board():
    obj = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : PATTERN[0], 0 : PATTERN[1]].T.reshape(-1, 2)
    return obj


def calib(pts, size):
    obj = [board()] * len(pts)
    rms, k, d, rv, tv = cv2.calibrateCamera(obj, [p.reshape(-1, 1, 2) for p in pts], size, None, None)
    return rms, k, d.ravel()


def main():
    out = os.path.join(DATA, "opencv_reference.json") if len(sys.argv) < 2 else sys.argv[1]
    left, right, size = {}, {}, None
    for n in NUMS:
        size, c = corners(os.path.join(DATA, f"left{n}.jpg"))
        left[n] = c
        _, c = corners(os.path.join(DATA, f"right{n}.jpg"))
        right[n] = c
    lpts = [left[n] for n in NUMS if left[n] is not None]
    rpts = [right[n] for n in NUMS if right[n] is not None]
    rms_l, kl, dl = calib(lpts, size)
    rms_r, kr, dr = calib(rpts, size)
    pairs = [n for n in NUMS if left[n] is not None and right[n] is not None]
    obj = [board()] * len(pairs)
    pl = [left[n].reshape(-1, 1, 2) for n in pairs]
    pr = [right[n].reshape(-1, 1, 2) for n in pairs]
    rms_s, _, _, _, _, R, T, E, F = cv2.stereoCalibrate(
        obj, pl, pr, kl, dl, kr, dr, size, flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5),
    )
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(kl, dl, kr, dr, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
    offs = []
    for a, b in zip(pl, pr):
        ua = cv2.undistortPoints(a, kl, dl, R=R1, P=P1).reshape(-1, 2)
        ub = cv2.undistortPoints(b, kr, dr, R=R2, P=P2).reshape(-1, 2)
        offs.extend(np.abs(ua[:, 1] - ub[:, 1]).tolist())
    ref = {
        "producer": "bench/calib_opencv.py",
        "cv2_version": cv2.__version__,
        "pattern": list(PATTERN),
        "square": 1.0,
        "image_size": list(size),
        "subpix": {"win": [WIN, WIN], "zero_zone": [-1, -1], "max_iter": 30, "eps": 0.001},
        "left_corners": {n: (None if c is None else np.round(c, 4).tolist()) for n, c in left.items()},
        "right_corners": {n: (None if c is None else np.round(c, 4).tolist()) for n, c in right.items()},
        "left": {"rms": rms_l, "K": kl.tolist(), "dist": dl.tolist()},
        "right": {"rms": rms_r, "K": kr.tolist(), "dist": dr.tolist()},
        "stereo": {
            "pairs": pairs,
            "rms": rms_s,
            "R": R.tolist(),
            "t": T.ravel().tolist(),
            "baseline": float(np.linalg.norm(T)),
            "E": E.tolist(),
            "F": F.tolist(),
        },
        "rectify": {
            "R1": R1.tolist(),
            "R2": R2.tolist(),
            "P1": P1.tolist(),
            "P2": P2.tolist(),
            "Q": Q.tolist(),
            "mean_vertical_offset": float(np.mean(offs)),
        },
    }
    with open(out, "w") as f:
        json.dump(ref, f, indent=1)
    print(f"left rms {rms_l:.4f} fx {kl[0,0]:.3f} fy {kl[1,1]:.3f} cx {kl[0,2]:.3f} cy {kl[1,2]:.3f} dist {np.round(dl, 4)}")
    print(f"right rms {rms_r:.4f} fx {kr[0,0]:.3f}")
    print(f"stereo rms {rms_s:.4f} |t| {np.linalg.norm(T):.4f} t {T.ravel()}")
    print(f"rectified mean vertical offset {np.mean(offs):.4f} px")
    print("wrote", out)


if __name__ == "__main__":
    main()
