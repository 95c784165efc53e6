#!/usr/bin/env python3
"""Times Fovea's segmentation kernels beside their peers on the same inputs and prints ratios.

Usage (from anywhere): python3 bench/compare_segment.py [--no-rust]

1. Creates bench/.venv if missing (numpy, opencv-python-headless, scikit-image, PyMaxflow) and
   re-runs itself inside it.
2. Writes the inputs to bench/out/segment/:
   - photo640.png: opencv-test-images/fruits.jpg resized to 640 x 480 (INTER_AREA), RGB;
   - mask640.png: its gray (mean of R, G, B) thresholded at 0.5, 0/255;
   - grid1000.bin: the graph cut of a 1000 x 1000 noisy disk (0.6 inside, 0.4 outside, noise
     sigma 0.2, seed 0), integer capacities in 1/1000 nats: source = (I - 0.4)^2 / (2 0.2^2),
     sink = (I - 0.6)^2 / (2 0.2^2), right/down = 3 exp(-dI^2 / (2 <dI^2>)); 4-connected.
3. Times, best of 7 (2 threads for OpenCV): skimage.segmentation.slic(n_segments=100 and 400,
   compactness=10, start_label=0) on the photo, cv2.connectedComponents(mask, connectivity=8),
   and PyMaxflow's g.maxflow() alone on the same grid graph (built with add_grid_edges /
   add_grid_tedges, capacities int32).
4. Runs `cargo bench --bench segment` (release, RAYON_NUM_THREADS=2), reads
   $CARGO_TARGET_DIR/criterion/segment/<name>/new/estimates.json (mean) and prints ours / peer,
   and compares the max-flow values (ours from bench/out/segment/maxflow_ours.txt).
"""
import json
import os
import struct
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from peers import best_of, ensure_venv  # noqa: E402

OUT = os.path.join(HERE, "out", "segment")
SHARED = os.path.join(ROOT, "..", "shared", "data")
PHOTO = os.path.join(SHARED, "opencv-test-images", "fruits.jpg")


def grid_graph(np, n=1000, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:n, :n]
    inside = (x - n / 2) ** 2 + (y - n * 0.45) ** 2 <= (n * 0.3) ** 2
    img = np.clip(np.where(inside, 0.6, 0.4) + 0.2 * rng.standard_normal((n, n)), 0, 1)
    src = np.round(1000 * (img - 0.4) ** 2 / (2 * 0.04)).astype(np.int32)
    snk = np.round(1000 * (img - 0.6) ** 2 / (2 * 0.04)).astype(np.int32)
    dx = np.zeros_like(img)
    dy = np.zeros_like(img)
    dx[:, :-1] = (img[:, 1:] - img[:, :-1]) ** 2
    dy[:-1, :] = (img[1:, :] - img[:-1, :]) ** 2
    s2 = (dx[:, :-1].sum() + dy[:-1, :].sum()) / (n * (n - 1) * 2)
    right = np.round(1000 * 3 * np.exp(-dx / (2 * s2))).astype(np.int32)
    down = np.round(1000 * 3 * np.exp(-dy / (2 * s2))).astype(np.int32)
    right[:, -1] = 0
    down[-1, :] = 0
    return src, snk, right, down


def main():
    ensure_venv(
        ("cv2", "numpy", "skimage", "maxflow"),
        ("numpy", "opencv-python-headless", "scikit-image", "PyMaxflow"),
    )
    import cv2
    import maxflow
    import numpy as np
    from skimage.segmentation import slic

    cv2.setNumThreads(2)
    os.makedirs(OUT, exist_ok=True)
    bgr = cv2.resize(cv2.imread(PHOTO), (640, 480), interpolation=cv2.INTER_AREA)
    cv2.imwrite(os.path.join(OUT, "photo640.png"), bgr)
    rgb = bgr[:, :, ::-1].copy()
    mask = ((rgb.astype(np.float32).mean(axis=2) / 255.0) > 0.5).astype(np.uint8) * 255
    cv2.imwrite(os.path.join(OUT, "mask640.png"), mask)
    src, snk, right, down = grid_graph(np)
    with open(os.path.join(OUT, "grid1000.bin"), "wb") as f:
        f.write(struct.pack("<II", 1000, 1000))
        for a in (src, snk, right, down):
            f.write(a.astype("<i4").tobytes())

    peer = {}
    for k in (100, 400):
        peer[f"slic-{k}"] = best_of(lambda: slic(rgb, n_segments=k, compactness=10, start_label=0))
    peer["components"] = best_of(lambda: cv2.connectedComponents(mask, connectivity=8))

    def build():
        g = maxflow.Graph[int]()
        nodes = g.add_grid_nodes((1000, 1000))
        g.add_grid_edges(nodes, weights=right, structure=np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0]]), symmetric=True)
        g.add_grid_edges(nodes, weights=down, structure=np.array([[0, 0, 0], [0, 0, 0], [0, 1, 0]]), symmetric=True)
        g.add_grid_tedges(nodes, src, snk)
        return g

    import time

    best = float("inf")
    theirs_flow = None
    for _ in range(5):
        g = build()
        t = time.perf_counter()
        theirs_flow = g.maxflow()
        best = min(best, time.perf_counter() - t)
    peer["maxflow-1mp"] = best * 1e3

    if "--no-rust" in sys.argv:
        for k, v in peer.items():
            print(f"{k}: peer {v:.2f} ms")
        return
    env = dict(os.environ, RAYON_NUM_THREADS="2")
    subprocess.check_call(["cargo", "bench", "--bench", "segment"], cwd=ROOT, env=env)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    peers_name = {
        "slic-100": "skimage slic (100)",
        "slic-400": "skimage slic (400)",
        "components": "cv2.connectedComponents (8)",
        "maxflow-1mp": "PyMaxflow maxflow()",
    }
    print("| kernel | input | ours (ms) | peer | peer (ms) | ours / peer |")
    print("|---|---|---|---|---|---|")
    inputs = {"slic-100": "640x480 RGB", "slic-400": "640x480 RGB", "components": "640x480 mask", "maxflow-1mp": "1000x1000 grid, 4-conn"}
    for name, t in peer.items():
        with open(os.path.join(target, "criterion", "segment", name, "new", "estimates.json")) as f:
            ours = json.load(f)["mean"]["point_estimate"] / 1e6
        print(f"| {name} | {inputs[name]} | {ours:.2f} | {peers_name[name]} | {t:.2f} | {ours / t:.2f} |")
    with open(os.path.join(OUT, "maxflow_ours.txt")) as f:
        ours_flow = int(f.read())
    print(f"max-flow (= min-cut energy) on the same graph: ours {ours_flow}, PyMaxflow {theirs_flow}")


if __name__ == "__main__":
    main()
