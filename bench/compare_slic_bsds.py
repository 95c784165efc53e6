#!/usr/bin/env python3
"""SLIC accuracy beside scikit-image on BSDS500 and synthetic mosaics, and the table of issue 14.

Usage (from anywhere): python3 bench/compare_slic_bsds.py [--markdown]

For each image and each (segments, compactness) it runs Fovea's /v1/segment/slic (a release
`fovea serve`, labels as png16) and skimage.segmentation.slic(image, n_segments, compactness,
start_label=0) (its defaults otherwise: max_num_iter 10, enforce_connectivity, Lab) and prints
per method:
- BR: boundary recall with a 2 px tolerance: the fraction of human boundary pixels
  (derived/<id>_bdry<k>.png, averaged over annotators) within a 5 x 5 square (Chebyshev
  distance <= 2) of a superpixel boundary pixel (a pixel whose right or lower neighbour has
  another label; the same rule for both methods);
- UE: undersegmentation error (Neubert and Protzel 2012), sum over ground-truth segments G and
  superpixels S meeting G of min(|S & G|, |S - G|), over the number of pixels (averaged over
  annotators);
- count and whether every superpixel is one 4-connected region.

Inputs: the five images of ../shared/data/bsds500-sample (its SOURCE.md) and three synthetic
mosaics (320 x 240, 40 Voronoi cells of random colours plus Gaussian noise sigma 0.04, numpy
seeds 1-3; ground truth = the cells).
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from peers import Service, b64, ensure_venv  # noqa: E402

BSDS = os.path.join(ROOT, "..", "shared", "data", "bsds500-sample")
IDS = ["2018", "3063", "5096", "6046", "8068"]
SETTINGS = [(100, 10), (200, 10), (400, 10), (400, 20), (200, 5)]


def main():
    ensure_venv(
        ("cv2", "numpy", "skimage"),
        ("numpy", "opencv-python-headless", "scikit-image"),
    )
    import cv2
    import numpy as np
    from skimage.measure import label as cc_label
    from skimage.segmentation import slic

    def boundaries(lab):
        b = np.zeros(lab.shape, bool)
        b[:, :-1] |= lab[:, :-1] != lab[:, 1:]
        b[:-1, :] |= lab[:-1, :] != lab[1:, :]
        return b

    def recall(lab, gts):
        dil = cv2.dilate(boundaries(lab).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        return float(np.mean([(g & dil).sum() / max(g.sum(), 1) for g in gts]))

    def under(lab, segs):
        out = []
        n = lab.size
        for g in segs:
            pair = lab.astype(np.int64) * (int(g.max()) + 1) + g
            u, cnt = np.unique(pair, return_counts=True)
            s_of = u // (int(g.max()) + 1)
            size = np.bincount(lab.ravel())
            out.append(np.minimum(cnt, size[s_of] - cnt).sum() / n)
        return float(np.mean(out))

    def connected(lab):
        k = len(np.unique(lab))
        return cc_label(lab + 1, connectivity=1, background=0).max() == k

    def mosaic(seed, w=320, h=240, cells=40):
        rng = np.random.default_rng(seed)
        pts = rng.random((cells, 2)) * [w, h]
        y, x = np.mgrid[:h, :w]
        d = (x[..., None] - pts[:, 0]) ** 2 + (y[..., None] - pts[:, 1]) ** 2
        region = d.argmin(axis=2)
        colours = rng.random((cells, 3))
        img = np.clip(colours[region] + 0.04 * rng.standard_normal((h, w, 3)), 0, 1)
        rgb = (img * 255).round().astype(np.uint8)
        return rgb, [boundaries(region)], [region]

    inputs = []
    for i in IDS:
        rgb = cv2.imread(os.path.join(BSDS, "images", f"{i}.jpg"))[:, :, ::-1].copy()
        gts, segs = [], []
        k = 1
        while os.path.exists(os.path.join(BSDS, "derived", f"{i}_bdry{k}.png")):
            gts.append(cv2.imread(os.path.join(BSDS, "derived", f"{i}_bdry{k}.png"), 0) > 0)
            segs.append(cv2.imread(os.path.join(BSDS, "derived", f"{i}_seg{k}.png"), cv2.IMREAD_UNCHANGED).astype(np.int64))
            k += 1
        inputs.append((f"bsds {i}", rgb, gts, segs))
    for s in (1, 2, 3):
        rgb, gts, segs = mosaic(s)
        inputs.append((f"mosaic {s}", rgb, gts, segs))

    rows = []
    with Service() as svc:
        for name, rgb, gts, segs in inputs:
            png = cv2.imencode(".png", rgb[:, :, ::-1])[1].tobytes()
            for k, m in SETTINGS:
                ans, _ = svc.post("/v1/segment/slic", {"image": {"data": b64(png)}, "segments": k, "compactness": m})
                data = np.frombuffer(__import__("base64").b64decode(ans["labels"]["data"]), np.uint8)
                ours = cv2.imdecode(data, cv2.IMREAD_UNCHANGED).astype(np.int64)
                theirs = slic(rgb, n_segments=k, compactness=m, start_label=0).astype(np.int64)
                rows.append((name, k, m,
                             recall(ours, gts), recall(theirs, gts),
                             under(ours, segs), under(theirs, segs),
                             ans["count"], len(np.unique(theirs)),
                             connected(ours), connected(theirs)))
    print("| input | segments | compactness | BR ours | BR skimage | UE ours | UE skimage | count ours | count skimage | connected ours / skimage |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.4f} | {r[4]:.4f} | {r[5]:.4f} | {r[6]:.4f} | {r[7]} | {r[8]} | {r[9]} / {r[10]} |")
    br_ok = sum(r[3] >= r[4] for r in rows)
    ue_ok = sum(r[5] <= r[6] for r in rows)
    cnt_ok = sum(abs(r[7] - r[1]) <= 0.25 * r[1] for r in rows)
    print(f"BR >= skimage: {br_ok}/{len(rows)}; UE <= skimage: {ue_ok}/{len(rows)}; count within 25%: {cnt_ok}/{len(rows)}; all connected: {all(r[9] for r in rows)}")
    mean = lambda j: sum(r[j] for r in rows) / len(rows)  # noqa: E731
    print(f"mean BR ours {mean(3):.4f} skimage {mean(4):.4f}; mean UE ours {mean(5):.4f} skimage {mean(6):.4f}")


if __name__ == "__main__":
    main()
