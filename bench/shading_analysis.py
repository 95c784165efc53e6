"""Why photometric stereo misses 3 degrees on the UW gray sphere (issue #15): an analysis.

Reads /work/shared/data/uw-photometric-stereo (full-resolution PNGs, gray = mean of R, G, B,
levels / 255), the sphere's analytic normals from SOURCE.md (centre (244.5, 144.5), radius 108,
orthographic, x right, y up, z towards the camera; disc = mask > 127 and inside the circle) and
prints:

1. per light, the Lambertian fit I = s_i . n with the analytic normals (|s_i| = intensity x
   albedo, angle of s_i to lights.txt) and the mean I by bins of l_i . n;
2. the test for a camera response: one monotone f with I = f(e_i l . n) cannot make light 0's
   curve lie above light 10's at high l . n and below it at low l . n;
3. the normal error (mean, median, inner 90 % radius, by radius band) of the estimators:
   plain least squares, shadow threshold, the kernel's highlight dropping (outlier 0.05), Cauchy
   IRLS (the kernel's robust_scale), Tukey, and two oracles that use the ground truth (light
   vectors fitted to the analytic normals; the best global rotation of the estimate);
4. model residuals (lights.txt directions, one intensity per light) for Oren-Nayar roughness
   sigma and for a perspective camera (sphere radius / distance k);
5. the floor: per-light direction, intensity and offset fitted to the analytic normals reach
   2.5 deg, the same with lights.txt's directions 5.8 deg, the chrome ball's lights 5.5 deg: the
   lights' directions (off by up to 8 deg from what the sphere's shading implies) are what no
   per-pixel estimator given lights.txt can undo.

Not used by any test. `python3 bench/shading_analysis.py` (makes bench/.venv with numpy and
opencv on first use).
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peers import ensure_venv  # noqa: E402

ensure_venv(modules=("cv2", "numpy"), packages=("numpy", "opencv-python-headless"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

D = "/work/shared/data/uw-photometric-stereo"
CX, CY, R = 244.5, 144.5, 108.0
BANDS = [(0, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.8), (0.8, 0.9), (0.9, 0.95), (0.95, 1.0)]

L = np.loadtxt(f"{D}/lights.txt", skiprows=1)
imgs = np.stack(
    [cv2.imread(f"{D}/gray/gray.{i}.png").astype(np.float64).mean(2) / 255 for i in range(12)]
)
mask = cv2.imread(f"{D}/gray/gray.mask.png")[:, :, 0] > 127
h, w = mask.shape
ys, xs = np.mgrid[0:h, 0:w]
dx, dy = (xs - CX) / R, -(ys - CY) / R
d2 = dx * dx + dy * dy
disc = (d2 < 1) & mask
n = np.stack([dx, dy, np.sqrt(np.clip(1 - d2, 0, 1))], -1)[disc]
I = imgs[:, disc]  # 12 x P
rr = np.sqrt(d2[disc])


def solve(W, lights=L, values=I):
    """Per-pixel weighted least squares b = argmin sum_i W_i (l_i . b - I_i)^2."""
    W = np.nan_to_num(W)
    A = np.einsum("kp,ki,kj->pij", W, lights, lights)
    rhs = np.einsum("kp,kp,ki->pi", W, values, lights)
    B = np.full((values.shape[1], 3), np.nan)
    good = ((W > 0).sum(0) >= 3) & (np.linalg.cond(A) < 1e3)
    B[good] = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
    return B


def report(name, B, truth=n):
    nb = B / np.linalg.norm(B, axis=1, keepdims=True)
    e = np.degrees(np.arccos(np.clip((nb * truth).sum(1), -1, 1)))
    bands = " ".join(f"{np.nanmean(e[(rr >= a) & (rr < b)]):5.2f}" for a, b in BANDS)
    print(
        f"  {name:44s} {np.nanmean(e):5.2f} {np.nanmedian(e):6.2f} {np.nanmean(e[rr < 0.9]):7.2f}"
        f"  {bands}  {np.isnan(e).sum():4d}"
    )


def drop_bright(W0, B0, thr=0.05):
    """The kernel's highlight rejection: drop the sample furthest above the fit while it
    exceeds thr x albedo, keeping half the usable lights and at least 3."""
    W, B = W0.copy(), B0.copy()
    P = I.shape[1]
    keep = np.maximum(np.ceil(W.sum(0) / 2), 3)
    for _ in range(12):
        res = np.where(W > 0, I - L @ B.T, -np.inf)
        j = np.argmax(res, 0)
        do = (res[j, np.arange(P)] > thr * np.linalg.norm(B, axis=1)) & (W.sum(0) > keep)
        if not do.any():
            break
        W[j[do], np.arange(P)[do]] = 0
        Bn = solve(W)
        B = np.where(np.isfinite(Bn) & do[:, None], Bn, B)
    return W, B


def irls(W0, B0, c, kind="cauchy", rounds=10):
    B = B0.copy()
    for _ in range(rounds):
        u = (I - L @ B.T) / (c * np.linalg.norm(B, axis=1))
        if kind == "cauchy":
            wt = 1 / (1 + u**2)
        else:
            t = u / 4.685
            wt = np.where(np.abs(t) < 1, (1 - t**2) ** 2, 0)
        Bn = solve(W0 * wt)
        B = np.where(np.isfinite(Bn), Bn, B)
    return B


def main():
    print(f"gray sphere: {disc.sum()} disc pixels; images linear 8-bit, max {I.max():.3f}")
    print("\n1. Lambertian fit with the analytic normals (l.n > 0.15 and 0.02 < I < 0.99)")
    for i in range(12):
        ln = n @ L[i]
        sel = (ln > 0.15) & (I[i] > 0.02) & (I[i] < 0.99)
        s = np.linalg.lstsq(n[sel], I[i][sel], rcond=None)[0]
        e = np.linalg.norm(s)
        ang = np.degrees(np.arccos(np.clip(s @ L[i] / e, -1, 1)))
        rms = (I[i][sel] - n[sel] @ s).std()
        cen = np.median(I[i][rr < 0.1] / (n[rr < 0.1] @ L[i]))
        print(
            f"  light {i:2d}: |s| {e:.3f}, angle(s, lights.txt) {ang:4.2f} deg, rms {rms:.4f};"
            f" centre I / (l.n) {cen:.3f}"
        )
    print("\n   mean I by l.n bin (columns: bin starts)")
    bins = np.arange(-0.2, 1.01, 0.1)
    print("   " + " ".join(f"{b:5.2f}" for b in bins[:-1]))
    for i in range(12):
        ln = n @ L[i]
        row = []
        for a, b in zip(bins[:-1], bins[1:]):
            s = (ln >= a) & (ln < b)
            row.append(f"{I[i][s].mean():5.3f}" if s.sum() > 20 else "    -")
        print(f"{i:2d} " + " ".join(row))

    print("\n2. Camera response? I = f(e_i l.n), f increasing, would need, between two lights,")
    print("   the same order at every l.n (e_0 > e_10 or e_0 < e_10 at all l.n):")
    for a in (0.2, 0.5, 0.9):
        m = [I[i][np.abs(n @ L[i] - a) < 0.025].mean() for i in (0, 10)]
        print(f"   l.n = {a}: light 0 {m[0]:.3f}, light 10 {m[1]:.3f}")

    print("\n   Wrap: I / (l.n) at 0.1 < l.n < 0.2 per light, against l_z (closeness to the view)")
    print("   and against the backdrop's brightness (a ring outside the mask): interreflection?")
    out = ~(cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0) & (d2 < 1.3**2)
    wrap = np.array([I[i][((n @ L[i]) > 0.1) & ((n @ L[i]) < 0.2)].mean() / 0.15 for i in range(12)])
    back = np.array([imgs[i][out].mean() for i in range(12)])
    print("   wrap  " + " ".join(f"{x:5.2f}" for x in wrap))
    print("   l_z   " + " ".join(f"{x:5.2f}" for x in L[:, 2]))
    print("   back  " + " ".join(f"{x:5.3f}" for x in back))
    print(
        f"   correlation with l_z {np.corrcoef(L[:, 2], wrap)[0, 1]:.2f},"
        f" with the backdrop {np.corrcoef(back, wrap)[0, 1]:.2f}"
    )

    W0 = (I > 0.02) * 1.0
    B0 = solve(W0)
    Wd, Bd = drop_bright(W0, B0)
    print("\n3. Normal error (deg) against the analytic normals")
    print(
        f"  {'estimator':44s}  mean median inner90  "
        + " ".join(f"{b:>5}" for a, b in BANDS)
        + "  invalid"
    )
    report("plain least squares, all lights", solve(np.ones_like(I)))
    report("shadow 0.02", B0)
    report("shadow 0.02 + highlight drop (kernel, old)", Bd)
    for c in (0.01, 0.02, 0.03):
        report(f"  + Cauchy IRLS robust_scale {c}", irls(Wd, Bd, c))
    report("shadow 0.02 + Tukey IRLS c 0.01 (no drop)", irls(W0, B0, 0.01, "tukey"))
    for k in (2, 4):
        order = np.argsort(I, 0)
        W = W0.copy()
        W[order[:k], np.arange(I.shape[1])] = 0
        report(f"shadow + rank: drop the {k} darkest", solve(W))
    # Oracles (use the ground truth; not methods).
    S = np.array(
        [
            np.linalg.lstsq(n[(I[i] > 0.1) & (rr < 0.97)], I[i][(I[i] > 0.1) & (rr < 0.97)], rcond=None)[0]
            for i in range(12)
        ]
    )
    report("ORACLE: light vectors fitted to the truth", solve(W0, S))
    Bc = irls(Wd, Bd, 0.02)
    ok = np.isfinite(Bc).all(1) & (rr < 0.9)
    nb = Bc / np.linalg.norm(Bc, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(nb[ok].T @ n[ok])
    Rot = Vt.T @ np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    ang = np.degrees(np.arccos((np.trace(Rot) - 1) / 2))
    report(f"ORACLE: Cauchy estimate rotated {ang:.2f} deg", (Rot @ Bc.T).T)

    print("\n4. Model residual rms (lights.txt directions, one intensity per light, I > 0.1)")
    v = np.array([0, 0, 1.0])

    def oren_nayar(N, l, sig):
        ci, cr = np.clip(N @ l, 1e-6, 1), np.clip(N[:, 2], 1e-6, 1)
        A = 1 - 0.5 * sig**2 / (sig**2 + 0.33)
        Bc_ = 0.45 * sig**2 / (sig**2 + 0.09)
        ti, tr = np.arccos(ci), np.arccos(cr)
        pl, pv = l - N * ci[:, None], v - N * cr[:, None]
        den = np.linalg.norm(pl, axis=1) * np.linalg.norm(pv, axis=1)
        cphi = np.where(den > 1e-9, (pl * pv).sum(1) / np.maximum(den, 1e-12), 0)
        a, b = np.maximum(ti, tr), np.minimum(ti, tr)
        return np.maximum(N @ l, 0) * (A + Bc_ * np.maximum(0, cphi) * np.sin(a) * np.tan(b))

    def persp(k):
        if k == 0:
            return n
        t0 = k / np.sqrt(1 - k * k)
        d = np.stack([dx[disc] * t0, dy[disc] * t0, -np.ones(disc.sum())], 1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        C = np.array([0, 0, -1 / k])
        b = d @ C
        t = b - np.sqrt(np.maximum(b * b - (1 / k**2 - 1), 0))
        N = t[:, None] * d - C
        return N / np.linalg.norm(N, axis=1, keepdims=True)

    def rms(model):
        out = []
        for i in range(12):
            f = model(i)
            sel = (I[i] > 0.1) & (rr < 0.97)
            e = (f[sel] @ I[i][sel]) / (f[sel] @ f[sel])
            out.append(np.sqrt(np.mean((I[i][sel] - e * f[sel]) ** 2)))
        return np.array(out)

    for sig in (0.0, 0.1, 0.2, 0.3):
        r_ = rms(lambda i: oren_nayar(n, L[i], sig))
        print(f"  Oren-Nayar sigma {sig:.1f}: mean {r_.mean():.4f}  light 0 {r_[0]:.4f} light 10 {r_[10]:.4f}")
    for sig in (0.1, 0.2):
        # Oren-Nayar photometric stereo by fixed point: I_i / c_i(n) = l_i . b with c_i the
        # Oren-Nayar factor over cos at the current normal.
        B = B0.copy()
        for _ in range(6):
            nb = B / np.linalg.norm(B, axis=1, keepdims=True)
            c = np.array([oren_nayar(nb, l, sig) / np.clip(nb @ l, 1e-6, None) for l in L])
            Bn = solve(W0 * (c > 0), L, np.nan_to_num(I / np.where(c > 0, c, 1)))
            B = np.where(np.isfinite(Bn), Bn, B)
        report(f"Oren-Nayar solve, sigma {sig}, shadow 0.02", B)
    for k in (0.0, 0.05, 0.09, 0.12):
        N = persp(k)
        r_ = rms(lambda i: np.maximum(N @ L[i], 0))
        ang = np.degrees(np.arccos(np.clip((N * n).sum(1), -1, 1))).mean()
        print(
            f"  perspective k {k:.2f}: mean {r_.mean():.4f}  light 0 {r_[0]:.4f} light 10 {r_[10]:.4f};"
            f" its normals differ from SOURCE.md's by {ang:.2f} deg on average"
        )

    print("\n5. Where the floor is: the lights. Per light, I = s . n + c (direction, intensity and an")
    print("   offset) fitted to the analytic normals over l.n > 0.15, 0.02 < I < 0.99, then solved per pixel:")
    lit = ((L @ n.T) > 0.15) & (I > 0.02) & (I < 0.99)
    Sa, Ca = np.zeros((12, 3)), np.zeros(12)
    for i in range(12):
        m = lit[i]
        x = np.linalg.lstsq(np.c_[n[m], np.ones(m.sum())], I[i][m], rcond=None)[0]
        Sa[i], Ca[i] = x[:3], x[3]
    print("   offsets c " + " ".join(f"{c:5.3f}" for c in Ca))
    print("   angle(s, lights.txt) " + " ".join(f"{np.degrees(np.arccos(s @ l / np.linalg.norm(s))):4.1f}" for s, l in zip(Sa, L)))
    report("ORACLE: fitted s and offsets c", solve(W0, Sa, I - Ca[:, None]))
    # The same model with lights.txt's directions (only intensity and offset fitted): no gain,
    # so the offsets are not what is missing; the directions are.
    Cd = np.array([np.linalg.lstsq(np.c_[n[lit[i]] @ L[i], np.ones(lit[i].sum())], I[i][lit[i]], rcond=None)[0] for i in range(12)])
    report("ORACLE: lights.txt dirs, fitted e and c", solve(W0, L * Cd[:, :1], I - Cd[:, 1:]))
    # The offsets from the data alone: alternate per-light (intensity e_i, offset a_i x albedo)
    # fits over the lit, unsaturated samples with per-pixel solves given them (lights.txt's
    # directions, no ground truth).
    Ws = ((I > 0.02) & (I < 0.99)) * 1.0
    B = np.nan_to_num(solve(Ws))
    a_, e_ = np.zeros(12), np.ones(12)
    for rnd in range(20):
        rho = np.linalg.norm(B, axis=1)
        ln_ = L @ B.T
        for i in range(12):
            m = (ln_[i] > 0.1 * rho) & (I[i] < 0.99) & (rho > 0)
            e_[i], a_[i] = np.linalg.lstsq(np.c_[ln_[i, m], rho[m]], I[i][m], rcond=None)[0]
        e_ /= e_.mean()
        Bn = solve(((ln_ > 0) & (I < 0.99)) * 1.0, L * e_[:, None], I - a_[:, None] * rho[None, :])
        B = np.where(np.isfinite(Bn), Bn, B)
        if rnd in (0, 19):
            report(f"self-calibrated offsets, round {rnd + 1}", B)
    # Lights from the chrome ball (the kernel's calibrate_lights: highlight >= 0.9 x peak,
    # weighted centroid, mirror reflection), no ground truth used.
    cm = cv2.imread(f"{D}/chrome/chrome.mask.png")[:, :, 0] > 127
    yy, xx = np.nonzero(cm)
    bx, by, br = xx.mean(), yy.mean(), np.sqrt(cm.sum() / np.pi)
    ins = (xs - bx) ** 2 + (ys - by) ** 2 <= (0.98 * br) ** 2
    Lc = []
    for i in range(12):
        im = cv2.imread(f"{D}/chrome/chrome.{i}.png").astype(np.float64).mean(2) / 255
        sel = ins & (im >= 0.9 * im[ins].max())
        wt = im[sel]
        nx, ny = ((wt * xs[sel]).sum() / wt.sum() - bx) / br, -((wt * ys[sel]).sum() / wt.sum() - by) / br
        nz = np.sqrt(max(0.0, 1 - nx * nx - ny * ny))
        lc = np.array([2 * nz * nx, 2 * nz * ny, 2 * nz * nz - 1])
        Lc.append(lc / np.linalg.norm(lc))
    Lc = np.array(Lc)
    print("   angle(chrome, fitted s) " + " ".join(f"{np.degrees(np.arccos(np.clip(s @ l / np.linalg.norm(s), -1, 1))):4.1f}" for s, l in zip(Sa, Lc)))
    report("chrome-ball lights, shadow 0.02", solve(W0, Lc))


if __name__ == "__main__":
    main()
