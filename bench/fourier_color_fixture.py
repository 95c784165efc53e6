"""Writes tests/data/fourier_restore/skimage_color.txt: sRGB pixels and scikit-image's
rgb2xyz, rgb2lab, rgb2hsv, rgb2yuv of them (one pixel per line, 15 numbers).

Run: python3 bench/fourier_color_fixture.py
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fourier_venv  # noqa: E402

fourier_venv.ensure()

import numpy as np  # noqa: E402
from skimage import color  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
rng = np.random.default_rng(1234)
px = rng.random((200, 3))
# Edge cases: black, white, grays, primaries, secondaries, near-black (linear gamma segment).
extra = np.array(
    [[0, 0, 0], [1, 1, 1], [0.5, 0.5, 0.5], [1, 0, 0], [0, 1, 0], [0, 0, 1],
     [1, 1, 0], [0, 1, 1], [1, 0, 1], [0.01, 0.02, 0.03], [0.2, 0.2, 0.1], [0.04, 0.5, 0.9]]
)
px = np.vstack([px, extra])
img = px[None, :, :]
cols = [px, color.rgb2xyz(img)[0], color.rgb2lab(img)[0], color.rgb2hsv(img)[0], color.rgb2yuv(img)[0]]
out = np.hstack(cols)
path = os.path.join(ROOT, "tests/data/fourier_restore/skimage_color.txt")
np.savetxt(path, out, fmt="%.7f", header="r g b | x y z | L a b | h s v | y u v  (scikit-image %s)" % __import__("skimage").__version__)
print("wrote", path)
