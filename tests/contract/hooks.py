"""Schemathesis hooks: swap generated image payloads for real images.

The document can only say that `ImageInput.data` is a string and `ImageInput.raw` a string with
`width`, `height` and `channels`; generated strings are never a decodable PNG nor the right number
of f32 samples, so without this almost every positive case stops at image decoding and the other
fields of the request are never reached. This hook (loaded through SCHEMATHESIS_HOOKS) rewrites,
in every generated body:

- an image object with a string `data` and no `raw`/`width`/`height`/`channels`: `data` becomes
  a real 64 x 48 PNG (RGB; gray for masks and weights; `left`/`right` a stereo pair shifted by
  4 px) or, for fields the server wants as float fields (`flow`, `gt`, `disparity`, `magnitude`,
  `phase`, `spectrum`, Laplacian `levels`), a `raw` image of the right channel count;
- an image object with a string `raw` and integer `width`, `height`, `channels` whose product is
  at most 2**16: `raw` gets exactly that many f32 samples (the generated sizes are kept, so their
  bounds are still tested).

With FOVEA_CONTRACT_KEEP_ONE_IN=N (the long run sets 10), about one image in N is left as generated
(chosen by a hash of the operation and the generated value, so runs repeat), which keeps the
findings about the image fields themselves in view.

Anything else (a mutated image object of a negative case, say) is left as generated, and
Schemathesis re-validates each rewritten case, so positive and negative stay what they are.
"""

from __future__ import annotations

import base64
import hashlib
import math
import os
import struct
import zlib

import schemathesis
from hypothesis import strategies as st

W, H = 64, 48
KEEP_ONE_IN = int(os.environ.get("FOVEA_CONTRACT_KEEP_ONE_IN", "0"))
IMAGE_KEYS = {"data", "raw", "width", "height", "channels"}
# Fields that hold float fields rather than pictures: (channels, value at pixel (x, y, c)).
FLOAT_FIELDS = {
    "flow": (2, lambda x, y, c: 0.5 * math.sin(0.2 * x + c) + 0.25 * math.cos(0.3 * y)),
    "gt": (2, lambda x, y, c: 0.5 * math.sin(0.2 * x + c)),
    "disparity": (1, lambda x, y, c: 4.0 + (x % 5)),
    "magnitude": (1, lambda x, y, c: 1.0 + ((x * 7 + y * 3) % 11) / 11.0),
    "phase": (1, lambda x, y, c: math.sin(0.1 * x * y)),
    "spectrum": (2, lambda x, y, c: math.cos(0.3 * x + 0.7 * y + c)),
}
GRAY_FIELDS = {"mask", "weights"}


def _png(width: int, height: int, channels: int, pixel) -> str:
    """Base64 of an 8-bit PNG (colour type 0 gray or 2 RGB)."""
    rows = bytearray()
    for y in range(height):
        rows.append(0)
        for x in range(width):
            for c in range(channels):
                rows.append(pixel(x, y, c) & 0xFF)

    def chunk(kind: bytes, payload: bytes) -> bytes:
        body = kind + payload
        return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body))

    colour = {1: 0, 3: 2}[channels]
    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(bytes(rows)))
        + chunk(b"IEND", b"")
    )
    return base64.b64encode(png).decode()


def _texture(x: int, y: int, c: int) -> int:
    """A deterministic picture with edges, a disc and some texture."""
    v = 40 + (x * 3 + y * 2) % 64 + c * 30
    if (x - 32) ** 2 + (y - 24) ** 2 < 120:
        v += 110
    if (x // 8 + y // 8) % 2:
        v += 40
    return min(v, 255)


def _raw(width: int, height: int, channels: int, value) -> str:
    samples = [value(x, y, c) for y in range(height) for x in range(width) for c in range(channels)]
    return base64.b64encode(struct.pack(f"<{len(samples)}f", *samples)).decode()


RGB = _png(W, H, 3, _texture)
LEFT = RGB
RIGHT = _png(W, H, 3, lambda x, y, c: _texture(x + 4, y, c))
GRAY = _png(W, H, 1, lambda x, y, c: _texture(x, y, 1))
FLOATS = {name: {"raw": _raw(W, H, ch, f), "width": W, "height": H, "channels": ch} for name, (ch, f) in FLOAT_FIELDS.items()}
LEVELS = [
    {"raw": _raw(W >> i, H >> i, 3, lambda x, y, c: 0.1 * math.sin(x + y + c)), "width": W >> i, "height": H >> i, "channels": 3}
    for i in range(4)
]


# Binary image bodies (`Content-Type: image/...` with the other fields in the query string):
# the body is a real PNG whatever the declared type (the server sniffs the format).
_FILE = base64.b64decode(RGB)
for _media in ("image/png", "image/jpeg", "image/x-portable-anymap", "image/x-pfm"):
    schemathesis.openapi.media_type(_media, st.just(_FILE))


def _is_image(value) -> bool:
    return isinstance(value, dict) and bool(value) and set(value) <= IMAGE_KEYS and ("data" in value or "raw" in value)


def _absent(value, *keys) -> bool:
    return all(value.get(k) is None for k in keys)


def _kept(label: str, value: dict) -> bool:
    """Whether this generated image stays as it is (one in KEEP_ONE_IN)."""
    if KEEP_ONE_IN <= 0:
        return False
    key = (label + repr(sorted(value.items()))).encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little") % KEEP_ONE_IN == 0


def _rewrite_image(field: str, value: dict, index: int | None) -> dict:
    if isinstance(value.get("data"), str) and _absent(value, "raw", "width", "height", "channels"):
        if field == "levels" and index is not None:
            return dict(LEVELS[min(index, len(LEVELS) - 1)])
        if field in FLOATS:
            return dict(FLOATS[field])
        data = {"left": LEFT, "right": RIGHT}.get(field, GRAY if field in GRAY_FIELDS else RGB)
        return {**value, "data": data}
    w, h, c = value.get("width"), value.get("height"), value.get("channels")
    if (
        isinstance(value.get("raw"), str)
        and value.get("data") is None
        and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in (w, h, c))
        and w * h * c <= 1 << 16
    ):
        return {**value, "raw": _raw(w, h, c, lambda x, y, ch: ((x * 7 + y * 13 + ch * 5) % 17) / 17.0)}
    return value


def _walk(value, label: str, field: str = "", index: int | None = None):
    if _is_image(value):
        return value if _kept(label, value) else _rewrite_image(field, value, index)
    if isinstance(value, dict):
        return {k: _walk(v, label, k) for k, v in value.items()}
    if isinstance(value, list):
        return [_walk(v, label, field, i) for i, v in enumerate(value)]
    return value


def _rewrite_case(case):
    body = case.body
    if isinstance(body, (dict, list)):
        new = _walk(body, case.operation.label)
        if new != body:
            # Assigning (rather than mutating) marks the body for re-validation.
            case.body = new
    return case


@schemathesis.hook
def map_case(context, case):
    """Coverage and fuzzing phases."""
    return _rewrite_case(case)


@schemathesis.hook
def before_add_examples(context, examples):
    """Examples phase (the document's own examples carry placeholder images)."""
    for case in examples:
        _rewrite_case(case)
