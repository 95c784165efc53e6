#!/usr/bin/env python3
"""Issue 19's whole speed table in one run: Fovea through the service (release binary, the
`kernel` phase of `Server-Timing`, best of 5) beside the fastest peer on the same input and the
same two cores (OpenCV 5.1 with 2 threads, best of 7; scikit-image for SLIC and the wavelet
denoiser), interleaved request by call, with the machine's load average printed before and
after. Besides issue 19's own rows it times every later operation with a peer (`later_rows`:
geometry, calibration, segmentation).

Usage: python3 bench/speed.py [--help] [--markdown] [--only SUBSTRING[,SUBSTRING...]]
`FOVEA_EXE=path` runs that binary instead of building (see peers.Service).
Creates bench/.venv (numpy, opencv-python-headless, scikit-image, PyWavelets) when missing,
builds and starts the release service (one worker; a kernel gets both cores through rayon;
`Service` in peers.py). Inputs: the
synthetic 2048² RGB / gray arrays of compare_filtering.py (blurred noise), f32 noise for the
float rows, tests/data/hough (sudoku edges, smarties), Middlebury flow (RubberWhale, Urban2) and
stereo 2003 (teddy, cones) from tests/data or /work/shared/data. 8-bit inputs go as PNG, f32
inputs as `raw`; float answers are asked for as `raw` (the kernel phase does not include the
encoding either way).
"""
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import ROOT, Service, b64, ensure_venv  # noqa: E402

ensure_venv(("cv2", "numpy", "skimage", "pywt"), ("numpy", "opencv-python-headless", "scikit-image", "PyWavelets"))
import cv2  # noqa: E402
import numpy as np  # noqa: E402
from skimage.restoration import denoise_wavelet  # noqa: E402
from skimage.segmentation import slic  # noqa: E402

from compare_filtering import png  # noqa: E402


def data_dir(*parts):
    """tests/data/<parts> when the checkout has it, else /work/shared/data/<parts>."""
    for base in (os.path.join(ROOT, "tests", "data"), "/work/shared/data"):
        p = os.path.join(base, *parts)
        if os.path.exists(p):
            return p
    raise FileNotFoundError(os.path.join(*parts))


def file_b64(path):
    with open(path, "rb") as f:
        return b64(f.read())


def raw(img):
    """A float array as a `raw` wire image (f32, interleaved channels)."""
    img = np.ascontiguousarray(img, dtype=np.float32)
    ch = 1 if img.ndim == 2 else img.shape[2]
    return {"raw": b64(img.tobytes()), "width": img.shape[1], "height": img.shape[0], "channels": ch}


def interleaved(svc, path, body, peer, n_ours=5, n_peer=7):
    """Best kernel time of `n_ours` requests and best peer time of `n_peer` calls, alternating
    (one warm-up each), in ms."""
    svc.post(path, body)
    peer()
    ours = theirs = float("inf")
    for i in range(max(n_ours, n_peer)):
        if i < n_peer:
            t = time.perf_counter()
            peer()
            theirs = min(theirs, time.perf_counter() - t)
        if i < n_ours:
            _, phases = svc.post(path, body)
            ours = min(ours, phases["kernel"])
    return ours, theirs * 1e3


def rows():
    """(operation, our route, request body, peer callable, peer name, requests of ours)."""
    rng = np.random.default_rng(3)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (2048, 2048, 3), dtype=np.uint8), (0, 0), 1.5)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    gray_png, rgb_png = png(gray), png(rgb)
    rgb1k = np.ascontiguousarray(rgb[:1024, :1024])
    rgb1k_f = rgb1k.astype(np.float32) / 255
    gray1k_f = rng.random((1024, 1024), dtype=np.float32)
    gray_f = rng.random((2048, 2048), dtype=np.float32)
    k9 = rng.random((9, 9), dtype=np.float32)
    k9 /= k9.sum()
    b101 = cv2.BORDER_REFLECT_101
    table = ((np.arange(256) / 255.0) ** 0.5 * 255).round().astype(np.uint8)
    disk7 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    out = []

    def row(name, path, body, peer, peer_name, n=5):
        out.append((name, path, body, peer, peer_name, n))

    row("grayscale, 2048x2048 RGB", "/v1/filter/grayscale",
        {"image": {"data": rgb_png}, "weights": "rec601"},
        lambda: cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), "cv2.cvtColor RGB2GRAY")
    row("RGB -> Lab, 1024x1024 f32", "/v1/color/convert",
        {"image": raw(rgb1k_f), "from": "rgb", "to": "lab", "encoding": "raw"},
        lambda: cv2.cvtColor(rgb1k_f, cv2.COLOR_RGB2Lab), "cv2.cvtColor RGB2Lab f32")
    row("LUT, 2048x2048 RGB", "/v1/filter/lut",
        {"image": {"data": rgb_png}, "table": (table / 255.0).tolist()},
        lambda: cv2.LUT(rgb, table), "cv2.LUT")
    row("Sobel derivatives, 2048x2048 gray", "/v1/filter/derivative",
        {"image": {"data": gray_png}, "operator": "sobel", "encoding": "raw"},
        lambda: (cv2.Sobel(gray, cv2.CV_32F, 1, 0, borderType=b101),
                 cv2.Sobel(gray, cv2.CV_32F, 0, 1, borderType=b101)), "cv2.Sobel x and y, CV_32F")
    row("histogram equalisation, 2048x2048 gray", "/v1/filter/equalize",
        {"image": {"data": gray_png}}, lambda: cv2.equalizeHist(gray), "cv2.equalizeHist")
    clahe = cv2.createCLAHE(40, (8, 8))
    row("CLAHE, 2048x2048 gray", "/v1/filter/equalize",
        {"image": {"data": gray_png}, "clahe": True, "clip_limit": 40, "tiles_x": 8, "tiles_y": 8},
        lambda: clahe.apply(gray), "cv2.createCLAHE(40, (8, 8))")
    row("Canny, 2048x2048 gray", "/v1/filter/edges",
        {"image": {"data": gray_png}}, lambda: cv2.Canny(gray, 50, 150), "cv2.Canny 50 150")
    row("resize bilinear, 2048 -> 1536 RGB", "/v1/filter/resize",
        {"image": {"data": rgb_png}, "width": 1536, "height": 1536, "interpolation": "bilinear"},
        lambda: cv2.resize(rgb, (1536, 1536), interpolation=cv2.INTER_LINEAR), "cv2.resize INTER_LINEAR")
    row("resize area, 2048 -> 683 RGB", "/v1/filter/resize",
        {"image": {"data": rgb_png}, "width": 683, "height": 683, "interpolation": "area"},
        lambda: cv2.resize(rgb, (683, 683), interpolation=cv2.INTER_AREA), "cv2.resize INTER_AREA")
    row("Gaussian pyramid, 2 levels, 2048 RGB", "/v1/filter/pyramid",
        {"image": {"data": rgb_png}, "kind": "gaussian", "levels": 2},
        lambda: cv2.pyrDown(rgb), "cv2.pyrDown")
    row("translate bilinear, 2048 RGB", "/v1/filter/translate",
        {"image": {"data": rgb_png}, "dx": 10.5, "dy": -7.25, "interpolation": "bilinear", "padding": "zero"},
        lambda: cv2.warpAffine(rgb, np.float32([[1, 0, 10.5], [0, 1, -7.25]]), (2048, 2048),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT), "cv2.warpAffine")
    hough = data_dir("hough")
    sm = cv2.imread(os.path.join(hough, "smarties.png"), cv2.IMREAD_GRAYSCALE)
    row("Hough circles, smarties", "/v1/filter/hough-circles",
        {"image": {"data": file_b64(os.path.join(hough, "smarties.png"))}, "min_radius": 15,
         "max_radius": 40, "min_dist": 20},
        lambda: cv2.HoughCircles(cv2.medianBlur(sm, 5), cv2.HOUGH_GRADIENT, 1, 20, param1=100,
                                 param2=30, minRadius=15, maxRadius=40), "cv2.HoughCircles (gradient)")
    edges = cv2.imread(os.path.join(hough, "sudoku_edges.png"), cv2.IMREAD_GRAYSCALE)
    row("Hough lines, sudoku edges", "/v1/filter/hough-lines",
        {"image": {"data": file_b64(os.path.join(hough, "sudoku_edges.png"))}, "threshold": 150},
        lambda: cv2.HoughLines(edges, 1, np.pi / 180, 150), "cv2.HoughLines")
    row("opening, disk 7, 2048 gray", "/v1/filter/morphology",
        {"image": {"data": gray_png}, "op": "open", "shape": "disk", "size": 7},
        lambda: cv2.morphologyEx(gray, cv2.MORPH_OPEN, disk7), "cv2.morphologyEx (ellipse 7x7)")
    row("min 7 (erode), 2048 gray", "/v1/filter/morphology",
        {"image": {"data": gray_png}, "op": "erode", "shape": "square", "size": 7},
        lambda: cv2.erode(gray, np.ones((7, 7), np.uint8)), "cv2.erode")
    row("unsharp, sigma 2, 2048 RGB", "/v1/filter/unsharp",
        {"image": {"data": rgb_png}, "sigma": 2.0, "amount": 1.0},
        lambda: cv2.addWeighted(rgb, 2.0, cv2.GaussianBlur(rgb, (0, 0), 2, borderType=b101), -1.0, 0),
        "cv2.GaussianBlur + cv2.addWeighted")
    row("9x9 convolution, f32, 2048 gray", "/v1/filter/convolve",
        {"image": raw(gray_f), "kernel": k9.tolist(), "padding": "reflect", "encoding": "raw"},
        lambda: cv2.filter2D(gray_f, -1, k9[::-1, ::-1].copy(), borderType=b101), "cv2.filter2D")
    row("Gaussian sigma 3, 2048 RGB", "/v1/filter/gaussian",
        {"image": {"data": rgb_png}, "sigma": 3.0, "padding": "reflect"},
        lambda: cv2.GaussianBlur(rgb, (0, 0), 3, borderType=b101), "cv2.GaussianBlur")

    # FFT rows (helper "speedfft" optimises them).
    def spectrum():
        d = cv2.dft(gray1k_f, flags=cv2.DFT_COMPLEX_OUTPUT)
        return cv2.cartToPolar(d[..., 0], d[..., 1])

    yy, xx = np.meshgrid(np.fft.fftfreq(1024), np.fft.fftfreq(1024), indexing="ij")
    lowpass = np.repeat((1 / (1 + ((xx**2 + yy**2) / 0.1**2) ** 2)).astype(np.float32)[..., None], 2, 2)

    def fourier_lowpass():
        d = cv2.dft(gray1k_f, flags=cv2.DFT_COMPLEX_OUTPUT)
        return cv2.idft(d * lowpass, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)

    row("spectrum, 1024 gray f32", "/v1/fourier/spectrum",
        {"image": raw(gray1k_f), "encoding": "raw"}, spectrum, "cv2.dft + cv2.cartToPolar")
    row("Fourier low-pass, 1024 gray f32", "/v1/fourier/filter",
        {"image": raw(gray1k_f), "kind": "lowpass", "cutoff": 0.1, "profile": "butterworth",
         "order": 2, "encoding": "raw"}, fourier_lowpass, "cv2.dft, multiply, cv2.idft")
    row("Wiener deconvolution, 1024 gray f32", "/v1/restore/deconvolve",
        {"image": raw(gray1k_f), "method": "wiener", "psf": {"kind": "gaussian", "sigma": 2.0},
         "balance": 0.01, "encoding": "raw"}, fourier_lowpass, "the same three OpenCV calls")

    # Flow and stereo rows (helpers "speedfft" and "dis").
    rw = data_dir("middlebury-flow", "RubberWhale")
    f1 = cv2.imread(os.path.join(rw, "frame10_gray.png"), cv2.IMREAD_GRAYSCALE)
    f2 = cv2.imread(os.path.join(rw, "frame11_gray.png"), cv2.IMREAD_GRAYSCALE)
    pts = cv2.goodFeaturesToTrack(f1, 500, 0.001, 5).reshape(-1, 2)
    row(f"sparse LK, {len(pts)} points, RubberWhale", "/v1/flow/sparse",
        {"frame1": {"data": png(f1)}, "frame2": {"data": png(f2)}, "points": pts.tolist(),
         "window": 21, "levels": 3},
        lambda: cv2.calcOpticalFlowPyrLK(f1, f2, pts[:, None, :], None, winSize=(21, 21), maxLevel=2),
        "cv2.calcOpticalFlowPyrLK (21x21, 3 levels)")
    row("good features to track, 2048 gray", "/v1/flow/features",
        {"image": {"data": gray_png}, "max_corners": 1000, "quality_level": 0.01, "min_distance": 10},
        lambda: cv2.goodFeaturesToTrack(gray, 1000, 0.01, 10), "cv2.goodFeaturesToTrack")
    for pair in ("teddy", "cones"):
        d = data_dir("middlebury-stereo", pair)
        left, right = (cv2.imread(os.path.join(d, f), cv2.IMREAD_COLOR) for f in ("imL.png", "imR.png"))
        sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=3, P1=8 * 3 * 9,
                                     P2=32 * 3 * 9, disp12MaxDiff=1, uniquenessRatio=10,
                                     speckleWindowSize=100, speckleRange=2, mode=cv2.StereoSGBM_MODE_HH)
        row(f"stereo SGM, {pair} 2003, 64 disparities", "/v1/stereo/disparity",
            {"left": {"data": file_b64(os.path.join(d, "imL.png"))},
             "right": {"data": file_b64(os.path.join(d, "imR.png"))}, "max_disparity": 64, "encoding": "raw"},
            lambda s=sgbm, a=left, b=right: s.compute(a, b), "cv2.StereoSGBM HH (block 3)")
    u2 = data_dir("middlebury-flow", "Urban2")
    g1, g2 = (cv2.imread(os.path.join(u2, f), cv2.IMREAD_GRAYSCALE) for f in ("frame10_gray.png", "frame11_gray.png"))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    for method, n in (("fast", 5), ("accurate", 3)):
        row(f"dense flow `{method}`, Urban2 640x480", "/v1/flow/dense",
            {"frame1": {"data": png(g1)}, "frame2": {"data": png(g2)}, "method": method, "encoding": "raw"},
            lambda: dis.calc(g1, g2, None), "cv2.DISOpticalFlow medium", n)

    later_rows(row)

    # Rows already ahead (kept in the table so they stay there).
    row("median 5, 2048 gray", "/v1/filter/rank", {"image": {"data": gray_png}, "op": "median", "size": 5},
        lambda: cv2.medianBlur(gray, 5), "cv2.medianBlur")
    row("median 15, 2048 gray", "/v1/filter/rank", {"image": {"data": gray_png}, "op": "median", "size": 15},
        lambda: cv2.medianBlur(gray, 15), "cv2.medianBlur")
    row("bilateral exact, d 19, 1024 RGB", "/v1/filter/bilateral",
        {"image": {"data": png(rgb1k)}, "sigma_space": 3.0, "sigma_range": 25 / 255, "diameter": 19},
        lambda: cv2.bilateralFilter(rgb1k, 19, 25, 3), "cv2.bilateralFilter")
    noisy = np.clip(cv2.GaussianBlur(gray[:1024, :1024], (0, 0), 2.0) / 255.0
                    + rng.normal(0, 0.08, (1024, 1024)), 0, 1).astype(np.float32)
    row("wavelet denoise (db1, BayesShrink), 1024 gray f32", "/v1/restore/denoise",
        {"image": raw(noisy), "method": "wavelet", "wavelet": "db1", "shrink": "bayes",
         "thresholding": "soft", "encoding": "raw"},
        lambda: denoise_wavelet(noisy, method="BayesShrink", mode="soft", wavelet="db1"),
        "skimage denoise_wavelet (db1, BayesShrink, soft)")
    return out


def later_rows(row):
    """The operations of the later families (geometry, calibration, segmentation) that have a
    peer: OpenCV with 2 threads, or scikit-image (single-threaded: it has no parallel path)."""
    rng = np.random.default_rng(11)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (2048, 2048, 3), dtype=np.uint8), (0, 0), 1.5)
    hw = np.array([[0.9, 0.05, 40.0], [-0.04, 0.95, 30.0], [3e-5, 2e-5, 1.0]])
    row("homography warp bilinear, 2048 RGB", "/v1/geometry/warp",
        {"image": {"data": png(rgb)}, "matrix": hw.tolist(), "interpolation": "bilinear"},
        lambda: cv2.warpPerspective(rgb, hw, (2048, 2048), flags=cv2.INTER_LINEAR), "cv2.warpPerspective")

    graf = data_dir("oxford-graf-homography")
    g1, g3 = (cv2.imread(os.path.join(graf, f), cv2.IMREAD_GRAYSCALE) for f in ("graf1.png", "graf3.png"))
    graf1, graf3 = (file_b64(os.path.join(graf, f)) for f in ("graf1.png", "graf3.png"))
    orb = cv2.ORB_create(nfeatures=4000)
    row("ORB features, 4000, graf 800x640", "/v1/geometry/features",
        {"image": {"data": graf1}, "max_features": 4000},
        lambda: orb.detectAndCompute(g1, None), "cv2.ORB_create(4000).detectAndCompute")

    def cv_match():
        k1, d1 = orb.detectAndCompute(g1, None)
        k3, d3 = orb.detectAndCompute(g3, None)
        knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(d1, d3, k=2)
        good = [m for m, n in (p for p in knn if len(p) == 2) if m.distance < 0.8 * n.distance]
        src = np.float32([k1[m.queryIdx].pt for m in good])
        dst = np.float32([k3[m.trainIdx].pt for m in good])
        return cv2.findHomography(src, dst, cv2.RANSAC, 3.0)

    row("features + match + RANSAC, graf 1 -> 3", "/v1/geometry/match",
        {"image_a": {"data": graf1}, "image_b": {"data": graf3}, "model": "homography"},
        cv_match, "ORB(4000) + BFMatcher + cv2.findHomography")

    c1, c3 = (cv2.imread(os.path.join(graf, f), cv2.IMREAD_COLOR) for f in ("graf1.png", "graf3.png"))
    stitcher = cv2.Stitcher_create(cv2.Stitcher_PANORAMA)
    row("stitch two views, graf 1 + 3", "/v1/geometry/stitch",
        {"images": [{"data": graf1}, {"data": graf3}]},
        lambda: stitcher.stitch([c1, c3]), "cv2.Stitcher (panorama)", 3)

    calib = data_dir("opencv-calibration")
    nums = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
    jpegs = [os.path.join(calib, f"left{n}.jpg") for n in nums]
    boards = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in jpegs]
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)

    def corners(img):
        ok, c = cv2.findChessboardCorners(img, (9, 6))
        return cv2.cornerSubPix(img, c, (11, 11), (-1, -1), crit)

    row("chessboard corners 9x6, 640x480", "/v1/calibrate/corners",
        {"image": {"data": file_b64(jpegs[0])}, "pattern": [9, 6]},
        lambda: corners(boards[0]), "findChessboardCorners + cornerSubPix")
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    row("calibration, 13 boards 640x480", "/v1/calibrate/camera",
        {"images": [{"data": file_b64(f)} for f in jpegs], "pattern": [9, 6]},
        lambda: cv2.calibrateCamera([obj] * 13, [corners(b) for b in boards], (640, 480), None, None),
        "the same two + cv2.calibrateCamera", 3)
    with open(os.path.join(calib, "opencv_reference.json")) as f:
        ref = json.load(f)["left"]
    k, dist = np.array(ref["K"]), np.array(ref["dist"]).ravel()
    photo = cv2.imread(jpegs[0], cv2.IMREAD_COLOR)
    row("undistort bilinear, 640x480 RGB", "/v1/calibrate/undistort",
        {"image": {"data": png(photo)}, "K": k.tolist(), "dist": dist.tolist()},
        lambda: cv2.undistort(photo, k, dist), "cv2.undistort")

    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    mask = np.where(gray > 128, 255, 0).astype(np.uint8)
    row("connected components 8, 2048 mask", "/v1/segment/components",
        {"image": {"data": png(mask)}, "connectivity": 8},
        lambda: cv2.connectedComponents(mask, connectivity=8), "cv2.connectedComponents")
    smooth = cv2.GaussianBlur(gray, (0, 0), 8)
    seed = (1024, 1024)

    def cv_flood():
        m = np.zeros((2050, 2050), np.uint8)
        return cv2.floodFill(smooth, m, seed, 255, 2, 2, 4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))

    row("flood fill 4, floating 2 levels, 2048 gray", "/v1/segment/flood-fill",
        {"image": {"data": png(smooth)}, "seed": list(seed), "tolerance": 2 / 255, "connectivity": 4},
        cv_flood, "cv2.floodFill (mask only)")

    bsds = cv2.imread(os.path.join(data_dir("segment", "bsds"), "3063.jpg"), cv2.IMREAD_COLOR)
    bsds_rgb = cv2.cvtColor(bsds, cv2.COLOR_BGR2RGB)
    row("SLIC 400 segments, 481x321 RGB", "/v1/segment/slic",
        {"image": {"data": png(bsds_rgb)}, "segments": 400, "compactness": 10},
        lambda: slic(bsds_rgb, n_segments=400, compactness=10, start_label=0),
        "skimage slic (400, compactness 10)")
    h, w = bsds.shape[:2]
    box = (w // 6, h // 6, w - w // 6, h - h // 6)

    def cv_grabcut():
        m = np.zeros((h, w), np.uint8)
        rect = (box[0], box[1], box[2] - box[0] + 1, box[3] - box[1] + 1)
        return cv2.grabCut(bsds, m, rect, None, None, 5, cv2.GC_INIT_WITH_RECT)

    row("graph cut in a box (GrabCut, 5 rounds), 481x321", "/v1/segment/graph-cut",
        {"image": {"data": png(bsds_rgb)}, "foreground": [], "background": [], "box": list(box)},
        cv_grabcut, "cv2.grabCut (rect, 5 iterations)", 3)


def codec_row(svc):
    """PNG decode + encode of a 512² RGB image: our `decode` + `encode` phases of a 1-level
    Gaussian pyramid (the image passed through) beside cv2.imdecode + cv2.imencode."""
    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 256, (512, 512, 3), dtype=np.uint8), (0, 0), 1.5)
    ok, buf = cv2.imencode(".png", img)
    body = {"image": {"data": b64(buf.tobytes())}, "kind": "gaussian", "levels": 1}
    svc.post("/v1/filter/pyramid", body)
    ours = theirs = float("inf")
    for _ in range(7):
        t = time.perf_counter()
        cv2.imencode(".png", cv2.imdecode(buf, cv2.IMREAD_COLOR))
        theirs = min(theirs, (time.perf_counter() - t) * 1e3)
        _, ph = svc.post("/v1/filter/pyramid", body)
        ours = min(ours, ph.get("decode", 0) + ph.get("encode", 0))
    return ours, theirs


def main():
    if "-h" in sys.argv or "--help" in sys.argv:
        print(__doc__)
        return
    cv2.setNumThreads(2)
    only = None
    if "--only" in sys.argv:
        only = sys.argv[sys.argv.index("--only") + 1].split(",")
    table = rows()
    before = os.getloadavg()
    print(f"load average before: {before[0]:.2f} {before[1]:.2f} {before[2]:.2f}", flush=True)
    results = []
    with Service(workers=1) as svc:
        for name, path, body, peer, peer_name, n in table:
            if only and not any(o in name for o in only):
                continue
            try:
                ours, theirs = interleaved(svc, path, body, peer, n_ours=n)
            except Exception as e:  # a row our branch cannot run yet (e.g. a new method)
                print(f"{name:44s} failed: {e}", flush=True)
                results.append((name, None, None, peer_name))
                continue
            results.append((name, ours, theirs, peer_name))
            print(f"{name:44s} fovea {ours:9.2f} ms  peer {theirs:9.2f} ms  {ours / theirs:6.2f}x  {peer_name}",
                  flush=True)
        if not only or any(o in "PNG codec" for o in only):
            ours, theirs = codec_row(svc)
            results.append(("PNG codec, decode + encode 512 RGB", ours, theirs, "cv2.imdecode + cv2.imencode"))
            print(f"{results[-1][0]:44s} fovea {ours:9.2f} ms  peer {theirs:9.2f} ms  {ours / theirs:6.2f}x",
                  flush=True)
    after = os.getloadavg()
    print(f"OpenCV {cv2.__version__}, 2 threads; load average after: {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}")
    if "--markdown" in sys.argv:
        print(f"\n| operation, input | ours / peer | peer |\n|---|---|---|")
        for name, ours, theirs, peer_name in results:
            ratio = "n/a" if ours is None else f"{ours / theirs:.2f}"
            print(f"| {name} | {ratio} | {peer_name} |")


if __name__ == "__main__":
    main()
