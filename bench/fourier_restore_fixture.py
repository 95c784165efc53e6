"""Builds the restoration acceptance inputs and scikit-image's figures on them.

Writes into tests/data/fourier_restore/:
  clean.png        256x256 gray crop of opencv-test-images/building.jpg (OpenCV BT.601 gray, 8 bit)
  blurred.png      clean * Gaussian PSF (sigma 2, 13x13, unit sum, scipy 'reflect' borders)
                   + 0.01 N(0, 1) noise (numpy default_rng(0)), 16-bit: v = p / 65535 * 1.5 - 0.25
  noisy08.png      clean + 0.08 N(0, 1) noise (default_rng(1)), same 16-bit encoding
  skimage_restore.txt  PSNR (dB, peak 1) of scikit-image on the decoded inputs:
                   wiener(blurred, psf, balance) for each balance, denoise_wavelet(noisy08,
                   method='BayesShrink', mode='soft', rescale_sigma=True) per wavelet.

Run: python3 bench/fourier_restore_fixture.py   (set BENCH_PYTHON to reuse an interpreter)
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fourier_venv  # noqa: E402

fourier_venv.ensure()

import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402
import scipy.ndimage as ndi  # noqa: E402
import skimage  # noqa: E402
from skimage.metrics import peak_signal_noise_ratio as psnr  # noqa: E402
from skimage.restoration import denoise_wavelet, wiener  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "tests/data/fourier_restore")
SRC = os.environ.get("FOVEA_SHARED", "/work/shared/data") + "/opencv-test-images/building.jpg"
BALANCES = [0.001, 0.003, 0.01, 0.03, 0.1]


def enc16(v):
    return np.round(np.clip((v + 0.25) / 1.5, 0, 1) * 65535).astype(np.uint16)


def dec16(p):
    return p.astype(np.float64) / 65535 * 1.5 - 0.25


def gaussian_psf(sigma):
    r = int(np.ceil(3 * sigma))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    k = np.exp(-(x * x + y * y) / (2 * sigma * sigma))
    return k / k.sum()


rgb = iio.imread(SRC)
# OpenCV's BT.601 gray on 8-bit: round(0.299 R + 0.587 G + 0.114 B).
gray = np.round(rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114).astype(np.uint8)
crop = gray[200:456, 300:556]
iio.imwrite(os.path.join(OUT, "clean.png"), crop)
clean = crop.astype(np.float64) / 255

psf = gaussian_psf(2.0)
blurred = ndi.convolve(clean, psf, mode="reflect") + 0.01 * np.random.default_rng(0).standard_normal(clean.shape)
iio.imwrite(os.path.join(OUT, "blurred.png"), enc16(blurred))
noisy = clean + 0.08 * np.random.default_rng(1).standard_normal(clean.shape)
iio.imwrite(os.path.join(OUT, "noisy08.png"), enc16(noisy))

blurred = dec16(iio.imread(os.path.join(OUT, "blurred.png")))
noisy = dec16(iio.imread(os.path.join(OUT, "noisy08.png")))
lines = [f"# scikit-image {skimage.__version__}, PSNR in dB against clean.png (peak 1)"]
lines.append(f"blurred_input {psnr(clean, blurred, data_range=1):.4f}")
lines.append(f"noisy08_input {psnr(clean, noisy, data_range=1):.4f}")
best = -1.0
for b in BALANCES:
    p = psnr(clean, wiener(blurred, psf, b), data_range=1)
    best = max(best, p)
    lines.append(f"wiener_balance_{b} {p:.4f}")
lines.append(f"wiener_best {best:.4f}")
for wv in ["db1", "db2", "db3", "db4"]:
    d = denoise_wavelet(noisy, method="BayesShrink", mode="soft", wavelet=wv, rescale_sigma=True)
    lines.append(f"wavelet_bayes_{wv} {psnr(clean, d, data_range=1):.4f}")
with open(os.path.join(OUT, "skimage_restore.txt"), "w") as f:
    f.write("\n".join(lines) + "\n")
print("\n".join(lines))
