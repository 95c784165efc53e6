#!/usr/bin/env python3
"""Issue #19's FFT, sparse-LK and SGM rows through the service, beside OpenCV in one run.

Usage (from anywhere): python3 bench/compare_speed_fft.py [--rounds N] [--only spectrum,lk,...]
(FOVEA_BIN=path/to/fovea runs that binary instead of building this checkout.)

Builds and starts the release service (`peers.Service`, one worker; kernels use both cores),
then for every row alternates requests and OpenCV calls on the same input: per round one request
(the `kernel` entry of `Server-Timing`) and one peer call, 7 rounds after a warm-up of each; the
figure is our best of the first 5 requests (the issue's "best of 5") against the peer's best of 7.
OpenCV 5.1 runs with 2 threads. Prints `uptime`'s load before and after.

Rows (ours | peer):
- spectrum, 1024 gray f32 raw (clean.png tiled 4x4): /v1/fourier/spectrum with `log: false`,
  and with the defaults (log image too) | cv2.dft(COMPLEX_OUTPUT) + split + cv2.cartToPolar.
- Fourier low-pass 1024: /v1/fourier/filter lowpass (Gaussian, cutoff 0.1) | cv2.dft, multiply
  by the transfer function (precomputed, two channels), cv2.idft(SCALE | REAL_OUTPUT).
- Wiener 1024: /v1/restore/deconvolve wiener, Gaussian PSF sigma 2, balance 0.01, with
  `taper: none` (periodic, the peer's model) and the default taper (1080^2 canvas) | cv2.dft,
  multiply by the precomputed Wiener filter (cv2.mulSpectrums), cv2.idft.
- sparse LK, RubberWhale gray, the 500 points of tests/data/middlebury-flow/rubberwhale_lk.csv:
  /v1/flow/sparse window 21, levels 3 | cv2.calcOpticalFlowPyrLK(21x21, maxLevel 2).
- SGM on the four Middlebury 2003 pairs: /v1/stereo/disparity (defaults, max_disparity the
  pair's range) | cv2.StereoSGBM MODE_HH, block 3 (the settings of compare_stereo.py).
"""
import base64
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from peers import Service, ensure_venv  # noqa: E402


def raw(a):
    import numpy as np
    a = np.ascontiguousarray(a, dtype="<f4")
    c = 1 if a.ndim == 2 else a.shape[2]
    return {"raw": base64.b64encode(a.tobytes()).decode(), "width": a.shape[1], "height": a.shape[0], "channels": c}


def png(path):
    with open(path, "rb") as f:
        return {"data": base64.b64encode(f.read()).decode()}


def side_by_side(svc, path, body, peer, rounds):
    """Alternates requests and peer calls; returns (our best of 5, peer best of `rounds`)."""
    svc.post(path, body)
    peer()
    ours, theirs = [], []
    for _ in range(rounds):
        _, ph = svc.post(path, body)
        ours.append(ph["kernel"])
        t = time.perf_counter()
        peer()
        theirs.append((time.perf_counter() - t) * 1e3)
    return min(ours[:5]), min(theirs)


def main():
    ensure_venv()
    import cv2
    import numpy as np

    cv2.setNumThreads(2)
    rounds = 7
    only = None
    args = sys.argv[1:]
    if "--rounds" in args:
        rounds = int(args[args.index("--rounds") + 1])
    if "--only" in args:
        only = set(args[args.index("--only") + 1].split(","))
    want = lambda k: only is None or k in only  # noqa: E731

    rows = []
    load0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    if os.environ.get("FOVEA_BIN"):  # an earlier build, for a before / after run
        os.environ["FOVEA_EXE"] = os.environ["FOVEA_BIN"]
    with Service() as svc:
        clean = cv2.imread(os.path.join(ROOT, "tests/data/fourier_restore/clean.png"), cv2.IMREAD_GRAYSCALE)
        x = np.tile(clean.astype(np.float32) / 255.0, (4, 4))
        assert x.shape == (1024, 1024)
        xr = raw(x)
        if want("spectrum"):
            def spec():
                f = cv2.dft(x, flags=cv2.DFT_COMPLEX_OUTPUT)
                re, im = cv2.split(f)
                return cv2.cartToPolar(re, im)
            o, p = side_by_side(svc, "/v1/fourier/spectrum", {"image": xr, "log": False}, spec, rounds)
            rows.append(("spectrum 1024 gray f32 (log: false)", o, p))
            o, p = side_by_side(svc, "/v1/fourier/spectrum", {"image": xr}, spec, rounds)
            rows.append(("spectrum 1024 gray f32 (defaults: + log image)", o, p))
        if want("lowpass"):
            h, w = x.shape
            fu = np.fft.fftfreq(w)[None, :]
            fv = np.fft.fftfreq(h)[:, None]
            c = 0.1
            tf = np.exp(-(fu * fu + fv * fv) / (2 * c * c)).astype(np.float32)
            tf2 = np.ascontiguousarray(np.dstack([tf, tf]))

            def lowpass():
                f = cv2.dft(x, flags=cv2.DFT_COMPLEX_OUTPUT)
                f = cv2.multiply(f, tf2)
                return cv2.idft(f, flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT)
            body = {"image": xr, "kind": "lowpass", "cutoff": 0.1, "encoding": "raw"}
            o, p = side_by_side(svc, "/v1/fourier/filter", body, lowpass, rounds)
            rows.append(("Fourier low-pass 1024 (Gaussian 0.1)", o, p))
        if want("wiener"):
            s = 2.0
            r = int(np.ceil(3 * s))
            yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
            k = np.exp(-(xx * xx + yy * yy) / (2 * s * s))
            k /= k.sum()
            canvas = np.zeros_like(x)
            canvas[:k.shape[0], :k.shape[1]] = k
            canvas = np.roll(canvas, (-r, -r), axis=(0, 1))
            otf = cv2.dft(canvas.astype(np.float32), flags=cv2.DFT_COMPLEX_OUTPUT)
            hc = otf[..., 0] + 1j * otf[..., 1]
            g = np.conj(hc) / (np.abs(hc) ** 2 + 0.01)
            g2 = np.ascontiguousarray(np.dstack([g.real, g.imag]).astype(np.float32))

            def wiener():
                f = cv2.dft(x, flags=cv2.DFT_COMPLEX_OUTPUT)
                f = cv2.mulSpectrums(f, g2, 0)
                return cv2.idft(f, flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT)
            base = {"image": xr, "psf": {"kind": "gaussian", "sigma": 2.0}, "method": "wiener",
                    "balance": 0.01, "encoding": "raw"}
            o, p = side_by_side(svc, "/v1/restore/deconvolve", dict(base, taper="none"), wiener, rounds)
            rows.append(("Wiener 1024, taper none (periodic)", o, p))
            o, p = side_by_side(svc, "/v1/restore/deconvolve", base, wiener, rounds)
            rows.append(("Wiener 1024, default taper (1080^2 canvas)", o, p))
        if want("lk"):
            d = os.path.join(ROOT, "tests/data/middlebury-flow")
            f1 = cv2.imread(os.path.join(d, "RubberWhale/frame10_gray.png"), cv2.IMREAD_GRAYSCALE)
            f2 = cv2.imread(os.path.join(d, "RubberWhale/frame11_gray.png"), cv2.IMREAD_GRAYSCALE)
            pts = np.loadtxt(os.path.join(d, "rubberwhale_lk.csv"), delimiter=",", skiprows=2,
                             usecols=(0, 1), dtype=np.float32)
            p0 = pts.reshape(-1, 1, 2)
            body = {"frame1": png(os.path.join(d, "RubberWhale/frame10_gray.png")),
                    "frame2": png(os.path.join(d, "RubberWhale/frame11_gray.png")),
                    "points": pts.tolist(), "window": 21, "levels": 3}
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
            o, p = side_by_side(svc, "/v1/flow/sparse", body, lambda: cv2.calcOpticalFlowPyrLK(
                f1, f2, p0, None, winSize=(21, 21), maxLevel=2, criteria=crit), rounds)
            rows.append((f"sparse LK, {len(pts)} points, RubberWhale", o, p))
        if want("sgm"):
            d = os.path.join(ROOT, "tests/data/middlebury-stereo")
            for scene, maxd in [("tsukuba", 16), ("venus", 20), ("teddy", 60), ("cones", 60)]:
                left = cv2.imread(os.path.join(d, scene, "imL.png"))
                right = cv2.imread(os.path.join(d, scene, "imR.png"))
                nd = (maxd + 15) // 16 * 16
                sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=3,
                                             P1=8 * 3 * 9, P2=32 * 3 * 9, disp12MaxDiff=1,
                                             uniquenessRatio=10, speckleWindowSize=100,
                                             speckleRange=2, mode=cv2.StereoSGBM_MODE_HH)
                body = {"left": png(os.path.join(d, scene, "imL.png")),
                        "right": png(os.path.join(d, scene, "imR.png")), "max_disparity": maxd}
                o, p = side_by_side(svc, "/v1/stereo/disparity", body, lambda: sgbm.compute(left, right), rounds)
                rows.append((f"SGM {scene} ({maxd} disparities)", o, p))
    load1 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"load before: {load0}\nload after:  {load1}")
    print("| operation | Fovea kernel ms (best of 5) | OpenCV ms (best of 7) | ours / OpenCV |")
    print("|---|---:|---:|---:|")
    for name, o, p in rows:
        print(f"| {name} | {o:.2f} | {p:.2f} | {o / p:.2f} |")


if __name__ == "__main__":
    main()
