"""Times scikit-image / NumPy beside Fovea's criterion bench `fourier_restore` on 1024x1024.

Peers (best of 7, this machine, 1024x1024 float64 gray = clean.png tiled 4x4):
  spectrum    numpy.fft.fft2(x) / (W H), fftshift, abs and angle
  wiener      skimage.restoration.wiener(x, gaussian psf sigma 2, balance 0.01)
  wavelet     skimage.restoration.denoise_wavelet(x, BayesShrink, soft, db1 / db2)
Then reads target/criterion/fourier_restore_1024/*/new/estimates.json (run
`cargo bench --bench fourier_restore` first; CARGO_TARGET_DIR honoured) and prints ratios.

Run: python3 bench/compare_restore.py   (BENCH_PYTHON reuses an interpreter)
"""
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fourier_venv  # noqa: E402

fourier_venv.ensure()

import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402
from skimage.restoration import denoise_wavelet, wiener  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
x = np.tile(iio.imread(os.path.join(ROOT, "tests/data/fourier_restore/clean.png")) / 255.0, (4, 4))
assert x.shape == (1024, 1024)


def gaussian_psf(sigma):
    r = int(np.ceil(3 * sigma))
    y, xx = np.mgrid[-r:r + 1, -r:r + 1]
    k = np.exp(-(xx * xx + y * y) / (2 * sigma * sigma))
    return k / k.sum()


def best(f, n=7):
    f()
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t) * 1e3


def spectrum():
    f = np.fft.fftshift(np.fft.fft2(x) / x.size)
    return np.abs(f), np.angle(f)


psf = gaussian_psf(2.0)
peers = {
    "spectrum": best(spectrum),
    "wiener_periodic": best(lambda: wiener(x, psf, 0.01)),
    "wiener_taper": None,
    "wavelet_db1": best(lambda: denoise_wavelet(x, method="BayesShrink", mode="soft", wavelet="db1")),
    "wavelet_db2": best(lambda: denoise_wavelet(x, method="BayesShrink", mode="soft", wavelet="db2")),
}
peers["wiener_taper"] = peers["wiener_periodic"]

target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
print(f"{'operation':18} {'peer ms':>9} {'fovea ms':>9} {'peer/fovea':>10}")
for name, peer in peers.items():
    est = os.path.join(target, "criterion/fourier_restore_1024", name, "new/estimates.json")
    ours = None
    if os.path.exists(est):
        with open(est) as f:
            ours = json.load(f)["median"]["point_estimate"] / 1e6
    ratio = f"{peer / ours:10.2f}" if ours else "         -"
    print(f"{name:18} {peer:9.2f} {ours if ours else float('nan'):9.2f} {ratio}")
