#!/usr/bin/env python3
"""Generates tests/data/conv/reference.json: SciPy / OpenCV outputs the Rust tests compare with.

Run from the repository root with any Python that has numpy, scipy and opencv-python-headless
(e.g. `bench/.venv/bin/python bench/gen_conv_fixtures.py`, the venv `bench/compare_conv.py`
creates). Images are stored as 8-bit integers (the tests divide by 255); expected outputs as
float32 values printed with 8 significant digits.

Cases:
- convolve: scipy.signal.convolve2d, modes same/valid/full, boundaries fill (fillvalue 0 and 0.5),
  wrap, symm; replicate/reflect as numpy.pad(edge/reflect) followed by a valid convolution
  (pads for `same`: kw-1-(kw-1)//2 before, (kw-1)//2 after). Odd, even and rectangular kernels,
  per channel.
- canny: cv2.Canny(u8, 50, 150) and (80, 200, L2gradient) of a 200 x 160 gray crop of
  building.jpg, written as PNG (canny_input.png, canny_50_150.png, canny_80_200_l2.png).
- derivative: cv2.Sobel / cv2.Scharr, first order in x and y, on a random f32 image.
- gaussian: cv2.GaussianBlur(img_f32, (0, 0), sigma, borderType=...) on random images and on a
  32 x 24 crop of OpenCV's baboon.jpg (RGB).
- gauss8: cv2.GaussianBlur on u8 (OpenCV's 8-bit kernel size and fixed point) of a 160 x 120 RGB
  crop of baboon.jpg, written as PNG (gauss8_input.png, gauss8_s3_reflect.png,
  gauss8_s1x2_replicate.png).
"""
import json
import os
import sys

import cv2
import numpy as np
import scipy.signal as ss

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "tests", "data", "conv", "reference.json")
BABOON = os.environ.get("BABOON", "/work/shared/data/opencv-test-images/baboon.jpg")

rng = np.random.default_rng(20261212)


def f32list(a):
    return [float("%.8g" % v) for v in np.asarray(a, dtype=np.float32).ravel()]


IMAGES = []


def image_id(img8, source):
    """Index of `img8` (h x w x c uint8) in the fixture's shared image list."""
    for i, im in enumerate(IMAGES):
        if im["_array"] is img8:
            return i
    h, w, c = img8.shape
    IMAGES.append({"_array": img8, "source": source, "w": w, "h": h, "c": c,
                   "u8": img8.ravel().tolist()})
    return len(IMAGES) - 1


def u8_image(h, w, c):
    return rng.integers(0, 256, size=(h, w, c), dtype=np.uint8)


def conv_same_pad(img2, k, npmode):
    kh, kw = k.shape
    ox, oy = (kw - 1) // 2, (kh - 1) // 2
    p = np.pad(img2, ((kh - 1 - oy, oy), (kw - 1 - ox, ox)), mode=npmode)
    return ss.convolve2d(p, k, mode="valid")


def conv_full_pad(img2, k, npmode):
    kh, kw = k.shape
    p = np.pad(img2, ((kh - 1, kh - 1), (kw - 1, kw - 1)), mode=npmode)
    return ss.convolve2d(p, k, mode="valid")


def convolve_cases():
    cases = []
    shapes = [(3, 3), (2, 4), (4, 5), (1, 3), (6, 2)]  # (kh, kw)
    for ci, (kh, kw) in enumerate(shapes):
        c = 3 if ci == 0 else 1
        img8 = u8_image(9, 11, c)
        img = img8.astype(np.float64) / 255.0
        k = rng.normal(size=(kh, kw)).astype(np.float32).astype(np.float64)
        for mode in ["same", "valid", "full"]:
            pads = [("zero", 0.0), ("constant", 0.5), ("circular", 0.0), ("symmetric", 0.0)]
            if mode in ("same", "full"):
                pads += [("replicate", 0.0), ("reflect", 0.0)]
            for pname, pval in pads:
                outs = []
                for ch in range(c):
                    x = img[:, :, ch]
                    if pname in ("zero", "constant"):
                        o = ss.convolve2d(x, k, mode=mode, boundary="fill", fillvalue=pval)
                    elif pname == "circular":
                        o = ss.convolve2d(x, k, mode=mode, boundary="wrap")
                    elif pname == "symmetric":
                        o = ss.convolve2d(x, k, mode=mode, boundary="symm")
                    else:
                        npmode = "edge" if pname == "replicate" else "reflect"
                        f = conv_same_pad if mode == "same" else conv_full_pad
                        o = f(x, k, npmode)
                    outs.append(o)
                out = np.stack(outs, axis=-1)
                cases.append({
                    "image": image_id(img8, "random"),
                    "kw": kw, "kh": kh, "kernel": f32list(k),
                    "mode": mode, "padding": pname, "value": pval,
                    "out_w": out.shape[1], "out_h": out.shape[0], "expected": f32list(out),
                })
    return cases


BORDERS = {
    "reflect": cv2.BORDER_REFLECT_101,
    "replicate": cv2.BORDER_REPLICATE,
    "symmetric": cv2.BORDER_REFLECT,
    "zero": cv2.BORDER_CONSTANT,
}


def gaussian_cases():
    cases = []
    imgs = [("random", u8_image(17, 23, 1)), ("random", u8_image(14, 16, 3))]
    bab = cv2.imread(BABOON, cv2.IMREAD_COLOR)
    if bab is None:
        sys.exit("cannot read " + BABOON)
    bab = cv2.cvtColor(bab, cv2.COLOR_BGR2RGB)[200:224, 100:132].copy()
    imgs.append(("baboon.jpg crop [200:224, 100:132] RGB", bab))
    for name, img8 in imgs:
        if img8.ndim == 2:
            img8 = img8[:, :, None]
        img = img8.astype(np.float32) / np.float32(255.0)
        h, w, c = img.shape
        runs = [(s, "reflect") for s in (0.6, 1.0, 2.5, 3.0)]
        runs += [(1.3, p) for p in BORDERS if p != "reflect"]
        for sigma, pname in runs:
            out = cv2.GaussianBlur(img, (0, 0), sigma, borderType=BORDERS[pname])
            out = out.reshape(h, w, c)
            cases.append({"image": image_id(img8, name), "sigma": sigma, "padding": pname,
                          "expected": f32list(out)})
    return cases


def derivative_cases():
    """cv2.Sobel / cv2.Scharr (dx or dy = 1, ksize 3, scale 1, BORDER_REFLECT_101) on f32."""
    img8 = u8_image(13, 17, 1)
    img = img8[:, :, 0].astype(np.float32) / np.float32(255.0)
    cases = []
    for op in ["sobel", "scharr"]:
        for dx, dy in [(1, 0), (0, 1)]:
            if op == "sobel":
                out = cv2.Sobel(img, cv2.CV_32F, dx, dy, ksize=3, borderType=cv2.BORDER_REFLECT_101)
            else:
                out = cv2.Scharr(img, cv2.CV_32F, dx, dy, borderType=cv2.BORDER_REFLECT_101)
            cases.append({"image": image_id(img8, "random"), "op": op, "dx": dx, "dy": dy,
                          "expected": f32list(out)})
    return cases


def main():
    data = {
        "generator": "bench/gen_conv_fixtures.py",
        "versions": {"numpy": np.__version__, "scipy": __import__("scipy").__version__,
                     "opencv": cv2.__version__},
        "convolve": convolve_cases(),
        "gaussian": gaussian_cases(),
        "derivative": derivative_cases(),
    }
    data["images"] = [{k: v for k, v in im.items() if k != "_array"} for im in IMAGES]
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as f:
        json.dump(data, f, separators=(",", ":"))
    print("wrote", OUT, len(data["convolve"]), "convolve and", len(data["gaussian"]), "gaussian cases")



def canny_fixture():
    """tests/data/conv/canny_*.png: a gray crop of building.jpg and cv2.Canny of it."""
    src = os.environ.get("BUILDING", "/work/shared/data/opencv-test-images/building.jpg")
    img = cv2.imread(src, cv2.IMREAD_GRAYSCALE)
    if img is None:
        sys.exit("cannot read " + src)
    crop = img[100:260, 150:350].copy()  # 200 x 160
    d = os.path.join(ROOT, "tests", "data", "conv")
    cv2.imwrite(os.path.join(d, "canny_input.png"), crop)
    for lo, hi, l2, name in [(50, 150, False, "canny_50_150.png"), (80, 200, True, "canny_80_200_l2.png")]:
        e = cv2.Canny(crop, lo, hi, apertureSize=3, L2gradient=l2)
        cv2.imwrite(os.path.join(d, name), e)
    print("wrote canny fixtures")


def gauss8_fixture():
    """tests/data/conv/gauss8_*.png: an RGB crop of baboon.jpg and cv2.GaussianBlur of it on u8."""
    img = cv2.imread(BABOON, cv2.IMREAD_COLOR)
    if img is None:
        sys.exit("cannot read " + BABOON)
    crop = img[100:220, 150:310].copy()  # 160 x 120, BGR (per-channel filters ignore the order)
    d = os.path.join(ROOT, "tests", "data", "conv")
    cv2.imwrite(os.path.join(d, "gauss8_input.png"), crop)
    for sx, sy, border, name in [
        (3.0, 3.0, cv2.BORDER_REFLECT_101, "gauss8_s3_reflect.png"),
        (1.0, 2.0, cv2.BORDER_REPLICATE, "gauss8_s1x2_replicate.png"),
    ]:
        out = cv2.GaussianBlur(crop, (0, 0), sigmaX=sx, sigmaY=sy, borderType=border)
        cv2.imwrite(os.path.join(d, name), out)
    print("wrote gauss8 fixtures")


if __name__ == "__main__":
    main()
    canny_fixture()
    gauss8_fixture()
