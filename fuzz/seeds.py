#!/usr/bin/env python3
"""Writes the seed corpus of every fuzz target into fuzz/corpus/<target>/ (stdlib only).

    python3 fuzz/seeds.py

- decode_png: small PNGs made here (gray, gray + alpha, RGB, RGBA, 16-bit, palette, Adam7).
- decode_jpeg: two 16 x 16 JPEGs (baseline JFIF and a bare one) from CPython's test data
  (Lib/test/imghdrdata, PSF licence), copied in fuzz/seed_files/.
- decode_pnm: P1 to P7 made here, plus CPython's python.pbm / .pgm / .ppm (fuzz/seed_files/).
- decode_pfm: PF and Pf, little- and big-endian.
- decode_flo: a 3 x 2 Middlebury flow file.
- decode_raw: the target's layout (width, height, channels, flags, payload).
- request: each operation's example request from api/openapi.json as a JSON body, and for the
  operations that take a binary body a query string + NUL + a small PNG, numbered as
  fuzz_targets/request.rs numbers them (families, then paths, in alphabetical order). Examples
  over 12 KB are left out to keep the corpus small (their operations still get mutated bodies).
"""
import json
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, "corpus")
FILES = os.path.join(HERE, "seed_files")


def put(target, name, data):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def png(w, h, color_type, depth, rows, plte=None, interlace=0):
    def chunk(kind, payload):
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))
    raw = b"".join(b"\x00" + r for r in rows)
    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, color_type, 0, 0, interlace))
    if plte:
        out += chunk(b"PLTE", plte)
    return out + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def main():
    w, h = 5, 4
    put("decode_png", "gray8.png", png(w, h, 0, 8, [bytes((x * 40 + y) % 256 for x in range(w)) for y in range(h)]))
    put("decode_png", "graya8.png", png(w, h, 4, 8, [bytes((x * 9) % 256 for x in range(2 * w)) for y in range(h)]))
    put("decode_png", "rgb8.png", png(w, h, 2, 8, [bytes((x * 17 + y) % 256 for x in range(3 * w)) for y in range(h)]))
    put("decode_png", "rgba8.png", png(w, h, 6, 8, [bytes((x * 5 + y) % 256 for x in range(4 * w)) for y in range(h)]))
    put("decode_png", "gray16.png", png(w, h, 0, 16, [bytes((x * 31) % 256 for x in range(2 * w)) for y in range(h)]))
    put("decode_png", "rgb16.png", png(2, 2, 2, 16, [bytes(range(12)), bytes(range(12, 24))]))
    put("decode_png", "palette.png", png(w, h, 3, 8, [bytes(x % 3 for x in range(w)) for y in range(h)], plte=bytes(range(9))))
    put("decode_png", "adam7.png", png(8, 8, 0, 8, [bytes(range(y, y + 8)) for y in range(8)], interlace=1))
    put("decode_png", "gray1.png", png(8, 2, 0, 1, [b"\xa5", b"\x5a"]))
    for name in ("python.jpg", "python-raw.jpg"):
        put("decode_jpeg", name, open(os.path.join(FILES, name), "rb").read())
    put("decode_pnm", "p1.pbm", b"P1\n3 2\n1 0 1\n0 1 0\n")
    put("decode_pnm", "p2.pgm", b"P2\n# comment\n3 2\n255\n0 128 255\n1 2 3\n")
    put("decode_pnm", "p3.ppm", b"P3\n2 1\n65535\n0 1 2 65535 4 5\n")
    put("decode_pnm", "p4.pbm", b"P4\n8 2\n\xa5\x5a")
    put("decode_pnm", "p5.pgm", b"P5\n3 2\n255\n" + bytes(range(6)))
    put("decode_pnm", "p5_16.pgm", b"P5\n2 2\n65535\n" + bytes(range(8)))
    put("decode_pnm", "p6.ppm", b"P6\n2 2\n255\n" + bytes(range(12)))
    put("decode_pnm", "p7.pam", b"P7\nWIDTH 2\nHEIGHT 1\nDEPTH 4\nMAXVAL 255\nTUPLTYPE RGB_ALPHA\nENDHDR\n" + bytes(range(8)))
    for name in ("python.pbm", "python.pgm", "python.ppm"):
        put("decode_pnm", name, open(os.path.join(FILES, name), "rb").read())
    floats = [0.0, 0.5, -1.0, 2.5, float("inf"), 1e-3]
    put("decode_pfm", "gray_le.pfm", b"Pf\n3 2\n-1.0\n" + struct.pack("<6f", *floats))
    put("decode_pfm", "gray_be.pfm", b"Pf\n3 2\n1.0\n" + struct.pack(">6f", *floats))
    put("decode_pfm", "rgb_le.pfm", b"PF\n2 1\n-1\n" + struct.pack("<6f", *floats))
    put("decode_flo", "3x2.flo", b"PIEH" + struct.pack("<ii", 3, 2) + struct.pack("<12f", *range(12)))
    put("decode_flo", "unknown.flo", b"PIEH" + struct.pack("<ii", 1, 1) + struct.pack("<2f", 1e10, 1e10))
    put("decode_raw", "gray.bin", bytes([3, 2, 1, 0]) + struct.pack("<6f", *floats))
    put("decode_raw", "rgb.bin", bytes([2, 1, 3, 0]) + struct.pack("<6f", *floats))
    put("decode_raw", "text.bin", bytes([1, 1, 1, 1]) + b"AACAPw==")

    doc = json.load(open(os.path.join(ROOT, "api", "openapi.json")))
    posts = {p: v["post"] for p, v in doc["paths"].items() if "post" in v}
    families = sorted({p.split("/")[2] for p in posts})
    small = png(4, 3, 2, 8, [bytes(range(12)) for _ in range(3)])
    kept = skipped = 0
    for fi, fam in enumerate(families):
        paths = sorted(p for p in posts if p.split("/")[2] == fam)
        for oi, path in enumerate(paths):
            content = posts[path]["requestBody"]["content"]
            ex = content.get("application/json", {}).get("example")
            slug = path.strip("/").replace("/", "_").replace("{", "").replace("}", "")
            if ex is not None:
                body = json.dumps(ex, separators=(",", ":")).encode()
                if len(body) <= 12 * 1024:
                    put("request", slug + ".json", bytes([fi, oi, 0]) + body)
                    kept += 1
                else:
                    skipped += 1
            if any(k.startswith("image/") for k in content):
                put("request", slug + ".bin", bytes([fi, oi, 1]) + b"\x00" + small)
    print(f"request: {kept} examples kept, {skipped} over 12 KB left out")


if __name__ == "__main__":
    main()
