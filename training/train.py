"""Trains Fovea's built-in models and writes them to models/ (ONNX + metadata + metrics).

    python3 training/train.py digits     # ~2 min on 2 cores
    python3 training/train.py denoise    # stages 1 and 2 (numpy, 8 layers, 1500 + 600
                                         # iterations, ~10 min of one idle core), then stage 3
                                         # (JAX: grown to 12 layers, 1600 iterations on 40x40
                                         # patches: 47 min here beside three builds)
    python3 training/train.py denoise --after-stage 2 FILE.onnx  # stage 3 only, from the net
                                         # stage 2 wrote (the model of commit 4bb2270:
                                         # `git show 4bb2270:models/denoise.onnx > FILE.onnx`)
    python3 training/train.py denoise-eval [--stages N]  # re-measure models/denoise.onnx (the net
                                         # after N stages; metrics, fixture)
    python3 training/train.py gradcheck  # finite-difference check of every layer's backward
    python3 training/train.py jaxcheck   # JAX's gradients (stage 3) against nn.py's backward

The script re-runs itself in training/.venv (numpy, scipy, scikit-learn, scikit-image,
PyWavelets, onnx, onnxruntime, jax (CPU jaxlib) from PyPI) on first use. The layers are
training/nn.py (numpy: im2col convolution, batch-norm, max-pool, Adam); digits and denoise
stages 1-2 train with its numpy gradients, denoise stage 3 with JAX's over the same net
(training/jaxnet.py); export with the onnx helper API (training/export.py). Seeds are
fixed; BLAS summation order may still differ across machines in the last bits.
"""
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MODELS = os.path.join(ROOT, "models")
# Small matrices: one BLAS thread is several times faster than a contended pool of them (set
# before numpy is first imported).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
PACKAGES = ["numpy", "scipy", "scikit-learn", "scikit-image", "PyWavelets", "onnx", "onnxruntime", "jax"]


def ensure_venv():
    try:
        import numpy, scipy, sklearn, skimage, pywt, onnx, onnxruntime, jax  # noqa: F401
        return
    except ImportError:
        pass
    venv = os.environ.get("FOVEA_TRAIN_VENV", os.path.join(HERE, ".venv"))
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
        subprocess.check_call([py, "-m", "pip", "install", "-q", *PACKAGES])
    os.execv(py, [py] + sys.argv)


ensure_venv()
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402
from scipy import ndimage  # noqa: E402

import export  # noqa: E402
import nn  # noqa: E402


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")


# ---------------------------------------------------------------------------------------------
# digits


def digits_data():
    from sklearn.datasets import load_digits

    d = load_digits()
    x = (d.images / 16.0).astype(np.float32)  # 0 = background, 1 = full ink
    y = d.target.astype(np.int64)
    idx = np.arange(len(y))
    test = idx % 5 == 0
    return x[~test], y[~test], x[test], y[test]


def upscale32(img8):
    """8x8 -> 32x32 bilinear with pixel-centre alignment (cv2.INTER_LINEAR's rule, what the
    Rust test does with the service's resize kernel)."""
    s = (np.arange(32) + 0.5) / 4 - 0.5
    i0 = np.clip(np.floor(s).astype(int), 0, 7)
    i1 = np.clip(i0 + 1, 0, 7)
    f = np.clip(s - np.floor(s), 0, 1)
    f = np.where(s < 0, 0, f)
    rows = img8[i0] * (1 - f)[:, None] + img8[i1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]


def area8(img32):
    """32x32 -> 8x8 block mean (cv2.INTER_AREA for a factor of 4; the served preprocessing)."""
    return img32.reshape(8, 4, 8, 4).mean((1, 3))


def augment(rng, img8):
    """Random similarity + small shear on a 32x32 bilinear upscale, then back to 8x8 by area:
    rotation +-12 deg, scale 0.85..1.1, shift +-1 px (of 8), shear +-0.1."""
    big = upscale32(img8)
    a = np.deg2rad(rng.uniform(-12, 12))
    s = rng.uniform(0.85, 1.1)
    sh = rng.uniform(-0.1, 0.1)
    m = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ np.array([[1, sh], [0, 1]]) / s
    c = np.array([15.5, 15.5])
    t = rng.uniform(-4, 4, size=2)
    off = c - m @ (c + t)
    out = ndimage.affine_transform(big, m, offset=off, order=1, mode="constant", cval=0.0)
    return area8(out)


def digits_net(rng):
    return nn.Sequential([
        nn.Conv2d(rng, 1, 16, pad=1), nn.BatchNorm(16), nn.ReLU(),
        nn.Conv2d(rng, 16, 32, pad=2, dil=2), nn.BatchNorm(32), nn.ReLU(),  # dilated: 5x5 field
        nn.MaxPool2(),  # 8x8 -> 4x4
        nn.Conv2d(rng, 32, 32, pad=1), nn.BatchNorm(32), nn.ReLU(),
        nn.Flatten(),
        nn.Dense(rng, 4 * 4 * 32, 64), nn.ReLU(),
        nn.Dense(rng, 64, 10),
    ])


def predict(net, x8):
    out = []
    for i in range(0, len(x8), 256):
        out.append(net.forward(x8[i : i + 256, :, :, None], train=False))
    return np.concatenate(out).argmax(1)


def train_digits():
    rng = np.random.default_rng(20261216)
    xtr, ytr, xte, yte = digits_data()
    net = digits_net(rng)
    epochs, batch, lr0 = 60, 32, 2e-3
    opt = nn.Adam(net, lr=lr0, wd=1e-4)
    steps = epochs * int(np.ceil(len(ytr) / batch))
    step = 0
    t0 = time.time()
    for ep in range(epochs):
        order = rng.permutation(len(ytr))
        tot = 0.0
        for i in range(0, len(order), batch):
            b = order[i : i + batch]
            xb = np.stack([augment(rng, xtr[j]) if rng.random() < 0.85 else xtr[j] for j in b]).astype(np.float32)
            opt.lr = lr0 * 0.5 * (1 + np.cos(np.pi * step / steps))
            net.zero_grad()
            loss, g = nn.softmax_xent(net.forward(xb[..., None], train=True), ytr[b])
            net.backward(g)
            opt.step()
            step += 1
            tot += loss * len(b)
        if ep % 10 == 9 or ep == epochs - 1:
            acc_tr = (predict(net, xtr) == ytr).mean()
            print(f"epoch {ep + 1}: loss {tot / len(ytr):.4f}, train accuracy {acc_tr:.4f} ({time.time() - t0:.0f} s)")
    acc = float((predict(net, xte) == yte).mean())
    up = np.stack([area8(upscale32(x)) for x in xte]).astype(np.float32)
    acc32 = float((predict(net, up) == yte).mean())
    print(f"held-out accuracy {acc:.4f} ({int(round(acc * len(yte)))}/{len(yte)}); 32x32 upscaled {acc32:.4f}")
    model = export.to_onnx(net, (1, 8, 8), "softmax", "digits",
                           "Fovea digits CNN trained by training/train.py digits on load_digits (index % 5 != 0)")
    diff = export.nhwc_forward_matches(net, model, xte[:64, :, :, None], "softmax")
    print(f"numpy vs onnxruntime max abs difference {diff:.2e}")
    os.makedirs(MODELS, exist_ok=True)
    onnx.save(model, os.path.join(MODELS, "digits.onnx"))
    write_json(os.path.join(MODELS, "digits.json"), {
        "kind": "classification",
        "description": "Handwritten digit classifier (scikit-learn load_digits, 8x8, bright ink on a dark background)",
        "input": "input",
        "output": "probabilities",
        "preprocessing": {"width": 8, "height": 8, "resize": "area", "color": "gray",
                          "scale": 1.0, "mean": [0.0], "std": [1.0]},
        "labels": [str(i) for i in range(10)],
    })
    write_json(os.path.join(MODELS, "digits.metrics.json"), {
        "command": "python3 training/train.py digits",
        "split": "load_digits indices with index % 5 == 0 (360 digits); trained on the other 1437",
        "held_out": len(yte),
        "accuracy": acc,
        "accuracy_upscaled_32": acc32,
        "upscale": "bilinear 8x8 -> 32x32 (pixel centres), preprocessing area resize back to 8x8",
        "onnxruntime_max_abs_diff": diff,
        "epochs": epochs,
        "seed": 20261216,
    })
    # The 360 held-out digits for the Rust test (tests/data/digits/): f32 LE values + labels.
    fix = os.path.join(ROOT, "tests", "data", "digits")
    os.makedirs(fix, exist_ok=True)
    xte.astype("<f4").tofile(os.path.join(fix, "heldout_8x8_f32le.bin"))
    yte.astype(np.uint8).tofile(os.path.join(fix, "heldout_labels_u8.bin"))


# ---------------------------------------------------------------------------------------------
# denoise

DATA = os.environ.get("FOVEA_DATA", os.path.join(os.path.dirname(ROOT), "shared", "data"))
# Held out for testing (never patched): the five BSDS500 test photos.
HELD_OUT = ["bsds500-sample/images/2018.jpg", "bsds500-sample/images/3063.jpg",
            "bsds500-sample/images/5096.jpg", "bsds500-sample/images/6046.jpg",
            "bsds500-sample/images/8068.jpg"]
TRAIN_DIRS = ["opencv-test-images", "middlebury-stereo", "middlebury-flow", "opencv-aloe-stereo",
              "oxford-graf-homography", "opencv-calibration"]


def gray(path):
    from skimage import io

    img = io.imread(path).astype(np.float32)
    img /= 65535.0 if img.max() > 255 else 255.0
    if img.ndim == 3:
        img = img[..., :3].mean(2)  # mean of R, G, B (the service's gray rule)
    return img


def training_photos():
    paths = []
    for d in TRAIN_DIRS:
        for dirpath, _, files in os.walk(os.path.join(DATA, d)):
            for f in sorted(files):
                if f.lower().endswith((".png", ".jpg", ".jpeg", ".ppm", ".pgm")) and "disp" not in f \
                        and "gt" not in f.lower() and "mask" not in f.lower() and "occ" not in f.lower():
                    paths.append(os.path.join(dirpath, f))
    imgs = []
    for p in sorted(paths):
        try:
            g = gray(p)
        except Exception:
            continue
        # Skip synthetic / nearly flat pictures (charts, masks): they teach nothing about texture.
        if min(g.shape) >= 64 and g.std() > 0.05:
            imgs.append(g)
    return imgs


def denoise_net(rng, depth=8, ch=32):
    layers = [nn.Conv2d(rng, 1, ch, pad=1), nn.ReLU()]
    for _ in range(depth - 2):
        layers += [nn.Conv2d(rng, ch, ch, pad=1), nn.BatchNorm(ch), nn.ReLU()]
    conv = nn.Conv2d(rng, ch, 1, pad=1)
    conv.params["W"] *= 0.1
    layers.append(conv)
    return nn.Sequential(layers)


# The served denoiser's recipe (training/train.py denoise), recorded in models/denoise.metrics.json.
# Three stages on one net. Stage 1 is the first model's recipe (8 layers; photos drawn in
# proportion to their pixels, sigma uniform); stage 2 continues from stage 1's weights with a
# fresh Adam, a lower rate, photos drawn ~ sqrt(pixels) and sigma weighted towards the middle of
# the range (stages 1 and 2 are numpy, training/nn.py). Stage 3 grows the net to 12 layers
# (`grow_denoise_net`: four conv-BN-ReLU blocks inserted that compute the identity, so it starts
# from stage 2's function) and trains all of it on larger patches (JAX, training/jaxnet.py).
DENOISE_START = {"depth": 8, "channels": 32, "batch": 16, "patch": 32}
DENOISE_NET = {"depth": 12, "channels": 32}
# Stage 3's new blocks go after these inner blocks of the 8-layer net (numbered 1..6).
GROW_AFTER = [2, 3, 4, 5]
DENOISE_STAGES = [
    {"iterations": 1500, "lr": 1e-3, "seed": 20261217, "photo_weight": "pixels", "sigma": "uniform",
     "batch": 16, "patch": 32, "depth": 8, "trainer": "numpy"},
    {"iterations": 600, "lr": 5e-4, "seed": 20261218, "photo_weight": "sqrt", "sigma": "mid",
     "batch": 16, "patch": 32, "depth": 8, "trainer": "numpy"},
    {"iterations": 1600, "lr": 4e-4, "seed": 20261219, "photo_weight": "sqrt", "sigma": "mid",
     "batch": 16, "patch": 40, "depth": 12, "trainer": "jax"},
]


def noise_sigmas(rng, n, rule):
    """Blind training noise levels over 0..0.2. `uniform`; `mid`: half uniform, half
    triangular with its mode at 0.1 (the middle of the range gets twice the density of the
    ends; 0 and 0.2 stay covered)."""
    if rule == "uniform":
        return rng.uniform(0, 0.2, size=n)
    uni = rng.uniform(0, 0.2, n)
    tri = rng.triangular(0, 0.1, 0.2, n)
    return np.where(rng.random(n) < 0.5, uni, tri)


def psnr(a, b):
    return float(10 * np.log10(1.0 / np.mean((a - b) ** 2)))


def run_plan(sess, img):
    return sess.run(None, {"input": np.ascontiguousarray(img[None, None], dtype=np.float32)})[0][0, 0]


# What the service runs (models/denoise.json "self_ensemble"; src/infer/image.rs): the mean over
# the first SELF_ENSEMBLE of the 8 symmetries of the pixel grid of T_k^-1(net(T_k(x))), T_k =
# k % 4 quarter turns (np.rot90) then, for k >= 4, a left-right mirror.
SELF_ENSEMBLE = 4


def dihedral(img, k):
    img = np.rot90(img, k % 4)
    return img[:, ::-1] if k >= 4 else img


def undo_dihedral(img, k):
    if k >= 4:
        img = img[:, ::-1]
    return np.rot90(img, -(k % 4))


def run_ensemble(sess, img, n=SELF_ENSEMBLE):
    acc = np.zeros(img.shape, np.float32)
    for k in range(n):
        acc += undo_dihedral(run_plan(sess, dihedral(img, k)), k)
    return acc * np.float32(1.0 / n)


def patch_batch(imgs, weights, rng, batch, patch, sigma_rule):
    """`batch` random patch x patch crops (photo drawn with probability `weights`, position
    uniform, then rot90 k times and a horizontal flip with probability 1/2), NHWC float32, and
    N(0, sigma^2) noise with one sigma per patch (`noise_sigmas`)."""
    xs = []
    for _ in range(batch):
        img = imgs[rng.choice(len(imgs), p=weights)]
        y0 = rng.integers(0, img.shape[0] - patch + 1)
        x0 = rng.integers(0, img.shape[1] - patch + 1)
        p = img[y0 : y0 + patch, x0 : x0 + patch]
        p = np.rot90(p, rng.integers(4))
        if rng.random() < 0.5:
            p = p[:, ::-1]
        xs.append(p)
    clean = np.stack(xs)[..., None].astype(np.float32)
    sig = noise_sigmas(rng, batch, sigma_rule).reshape(batch, 1, 1, 1).astype(np.float32)
    noise = (rng.standard_normal(clean.shape) * sig).astype(np.float32)
    return clean, noise


def photo_weights(imgs, rule):
    weights = np.array([i.size for i in imgs], float)
    if rule == "sqrt":
        weights = np.sqrt(weights)
    return weights / weights.sum()


def train_stage(net, imgs, stage, rng, label):
    """`stage["iterations"]` Adam steps (rate cosine-decayed from `stage["lr"]` to 0) on batches of
    random patches (`patch_batch`); the net predicts the noise (MSE). numpy or JAX gradients
    (`stage["trainer"]`); the same net, the same loss."""
    if stage["trainer"] == "jax":
        return train_stage_jax(net, imgs, stage, rng, label)
    iters = stage["iterations"]
    batch, patch, lr0 = stage["batch"], stage["patch"], stage["lr"]
    opt = nn.Adam(net, lr=lr0)
    weights = photo_weights(imgs, stage["photo_weight"])
    t0 = time.time()
    run = 0.0
    for it in range(iters):
        clean, noise = patch_batch(imgs, weights, rng, batch, patch, stage["sigma"])
        opt.lr = lr0 * 0.5 * (1 + np.cos(np.pi * it / iters))
        net.zero_grad()
        r = net.forward(clean + noise, train=True)
        diff = r - noise
        loss = float((diff**2).mean())
        net.backward((2 * diff / diff.size).astype(np.float32))
        opt.step()
        run = 0.98 * run + 0.02 * loss if it else loss
        if it % 100 == 99:
            el = time.time() - t0
            print(f"{label} iter {it + 1}/{iters}: loss {run:.2e} (noise rmse {np.sqrt(run):.4f}), {el:.0f} s, "
                  f"eta {el / (it + 1) * (iters - it - 1):.0f} s", flush=True)


CKPT = os.environ.get("FOVEA_DENOISE_CKPT", os.path.join(HERE, ".venv", "denoise-ckpt.onnx"))


def train_stage_jax(net, imgs, stage, rng, label):
    """As `train_stage`, the step compiled by XLA (training/jaxnet.py). Every 250 iterations the
    net so far is written to CKPT (ONNX) so an interrupted run leaves something to inspect."""
    import jaxnet

    iters = stage["iterations"]
    batch, patch, lr0 = stage["batch"], stage["patch"], stage["lr"]
    weights = photo_weights(imgs, stage["photo_weight"])
    train, runstats = jaxnet.params_of(net)
    m, v, t = jaxnet.adam_state(train)
    step = jaxnet.make_step(net)
    t0 = time.time()
    run = 0.0
    for it in range(iters):
        clean, noise = patch_batch(imgs, weights, rng, batch, patch, stage["sigma"])
        lr = np.float32(lr0 * 0.5 * (1 + np.cos(np.pi * it / iters)))
        train, runstats, m, v, t, loss = step(train, runstats, m, v, t, lr, clean + noise, noise)
        loss = float(loss)
        run = 0.98 * run + 0.02 * loss if it else loss
        if it % 100 == 99:
            el = time.time() - t0
            print(f"{label} iter {it + 1}/{iters}: loss {run:.2e} (noise rmse {np.sqrt(run):.4f}), {el:.0f} s, "
                  f"eta {el / (it + 1) * (iters - it - 1):.0f} s", flush=True)
        if it % 250 == 249:
            jaxnet.store(net, train, runstats)
            onnx.save(denoise_onnx(net), CKPT)
    jaxnet.store(net, train, runstats)


def grow_denoise_net(net, imgs, rng, after=GROW_AFTER):
    """A deeper net computing the same function (in inference) as `net`: after each inner block
    (conv-BN-ReLU) numbered in `after` (1-based), a new block whose conv is the identity (centre
    tap 1 on its own channel, bias 0) and whose batch-norm has gamma = sqrt(var + eps), beta =
    mean and running (mean, var) = the channel statistics of that block's input, measured on
    256 patches (40x40, noise as stage 3); the input is a ReLU output (>= 0), so the ReLU after
    it passes it unchanged. In training the batch statistics stand in for those, so the start
    is the identity up to their sampling error."""
    ch = net.layers[0].cout
    weights = photo_weights(imgs, "sqrt")
    clean, noise = patch_batch(imgs, weights, rng, 256, 40, "mid")
    x = clean + noise
    first, inner, last = net.layers[:2], [net.layers[2 + 3 * i : 5 + 3 * i] for i in range((len(net.layers) - 3) // 3)], net.layers[-1:]
    for layer in first:
        x = layer.forward(x, train=False)
    layers = list(first)
    for i, block in enumerate(inner, start=1):
        for layer in block:
            x = layer.forward(x, train=False)
        layers += block
        if i in after:
            conv = nn.Conv2d(rng, ch, ch, pad=1)
            conv.params["W"][:] = 0
            conv.params["W"][1, 1] = np.eye(ch, dtype=np.float32)
            bn = nn.BatchNorm(ch)
            mean, var = x.mean((0, 1, 2)), x.var((0, 1, 2))
            bn.mean, bn.var = mean.astype(np.float32), var.astype(np.float32)
            bn.params["gamma"] = np.sqrt(var + bn.eps).astype(np.float32)
            bn.params["beta"] = mean.astype(np.float32)
            layers += [conv, bn, nn.ReLU()]
    layers += last
    return nn.Sequential(layers)


def denoise_onnx(net):
    return export.to_onnx(net, (1, None, None), "residual", "denoise",
                          "Fovea DnCNN-style blind gray denoiser (sigma 0..0.2), training/train.py denoise")


def load_denoise_net(path):
    """The net of a denoise ONNX file this script wrote (conv{i}.W/b, bn{i}.scale/bias/mean/var)."""
    from onnx import numpy_helper

    init = {t.name: numpy_helper.to_array(t) for t in onnx.load(path).graph.initializer}
    depth = sum(1 for n in init if n.startswith("conv") and n.endswith(".W"))
    net = denoise_net(np.random.default_rng(0), depth, init["conv0.W"].shape[0])
    for i, layer in enumerate(net.layers):
        if isinstance(layer, nn.Conv2d):
            layer.params["W"] = np.ascontiguousarray(init[f"conv{i}.W"].transpose(2, 3, 1, 0)).astype(np.float32)
            layer.params["b"] = init[f"conv{i}.b"].astype(np.float32)
        elif isinstance(layer, nn.BatchNorm):
            layer.params["gamma"] = init[f"bn{i}.scale"].astype(np.float32)
            layer.params["beta"] = init[f"bn{i}.bias"].astype(np.float32)
            layer.mean = init[f"bn{i}.mean"].astype(np.float32)
            layer.var = init[f"bn{i}.var"].astype(np.float32)
    return net


def train_denoise(start=None, after_stage=0):
    """Stage 1 from the seed, then stages 2 and 3; or, with `start` (an ONNX file this script
    wrote at the end of stage `after_stage`, e.g. a committed model), the stages after it.
    Writes models/denoise.*."""
    imgs = training_photos()
    print(f"{len(imgs)} training photos, {sum(i.size for i in imgs) / 1e6:.1f} Mpixels")
    if start:
        net = load_denoise_net(start)
        print(f"stages 1..{after_stage}: weights from {start}")
    else:
        net = denoise_net(np.random.default_rng(DENOISE_STAGES[0]["seed"]), DENOISE_START["depth"],
                          DENOISE_START["channels"])
    for n, stage in enumerate(DENOISE_STAGES, start=1):
        if n <= after_stage:
            continue
        rng = np.random.default_rng(stage["seed"])
        if n == 1:
            denoise_net(rng, DENOISE_START["depth"], DENOISE_START["channels"])  # same draws as the net
        if stage["depth"] > len([layer for layer in net.layers if isinstance(layer, nn.Conv2d)]):
            net = grow_denoise_net(net, imgs, rng)
            print(f"stage {n}: grown to {stage['depth']} layers")
        train_stage(net, imgs, stage, rng, f"stage {n}")
    model = denoise_onnx(net)
    os.makedirs(MODELS, exist_ok=True)
    onnx.save(model, os.path.join(MODELS, "denoise.onnx"))
    evaluate_denoise(model, (start_note(after_stage) or f"read from {start} (--after-stage {after_stage})")
                     if start else "trained from the seed")


PEER = ("skimage.restoration.denoise_wavelet BayesShrink, soft, rescale_sigma; best of wavelet db1 "
        "(its default) and db4, each with the estimated and with the true sigma")


def bayes_shrink_psnr(noisy, clean):
    """The peer's PSNR, as favourable to it as the options allow (see PEER)."""
    from skimage.restoration import denoise_wavelet

    best = -np.inf
    for wavelet in ("db1", "db4"):
        for sigma in (None, 0.1):
            out = denoise_wavelet(noisy, method="BayesShrink", mode="soft", rescale_sigma=True,
                                  wavelet=wavelet, sigma=sigma)
            best = max(best, psnr(out, clean))
    return best


# Where a run that starts after stage N (`--after-stage N FILE`) gets FILE: the committed model
# at the end of that stage.
START_NOTES = {
    2: "the net of commit 4bb2270 (git show 4bb2270:models/denoise.onnx > FILE.onnx; "
       "python3 training/train.py denoise --after-stage 2 FILE.onnx)",
    3: "the net of commit d37694d (git show d37694d:models/denoise.onnx > FILE.onnx; "
       "python3 training/train.py denoise --after-stage 3 FILE.onnx)",
}


def start_note(after_stage):
    return f"stages 1..{after_stage}: " + START_NOTES[after_stage] if after_stage in START_NOTES else None


def evaluate_denoise(model, stage1_note=None, n_stages=None):
    """Measures `model` (the net after the first `n_stages` of DENOISE_STAGES, default all) and
    writes models/denoise.json, .metrics.json and the test fixture."""
    stages = DENOISE_STAGES[: n_stages or len(DENOISE_STAGES)]
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(7)
    rows = []
    for rel in HELD_OUT:
        clean = gray(os.path.join(DATA, rel))
        noisy = (clean + rng.standard_normal(clean.shape) * 0.1).astype(np.float32)
        row = {"photo": rel, "noisy": psnr(noisy, clean), "cnn": psnr(run_ensemble(sess, noisy), clean),
               "cnn_single": psnr(run_plan(sess, noisy), clean),
               "bayes_shrink": bayes_shrink_psnr(noisy, clean)}
        row["margin"] = row["cnn"] - row["bayes_shrink"]
        row["margin_single"] = row["cnn_single"] - row["bayes_shrink"]
        print(f"{rel}: noisy {row['noisy']:.2f} dB, cnn {row['cnn']:.2f} dB (x{SELF_ENSEMBLE}; alone "
              f"{row['cnn_single']:.2f}), BayesShrink {row['bayes_shrink']:.2f} dB, margin {row['margin']:+.2f} dB "
              f"(alone {row['margin_single']:+.2f})")
        rows.append(row)
    write_denoise_fixture(sess)
    write_json(os.path.join(MODELS, "denoise.json"), {
        "kind": "image",
        "description": "Blind gray denoiser for additive Gaussian noise, sigma 0 to 0.2 (of the 0..1 range)",
        "input": "input",
        "output": "output",
        "preprocessing": {"color": "gray", "scale": 1.0, "mean": [0.0], "std": [1.0]},
        "self_ensemble": SELF_ENSEMBLE,
    })
    write_json(os.path.join(MODELS, "denoise.metrics.json"), {
        "command": "python3 training/train.py denoise",
        "held_out": "the five bsds500-sample photos (gray = mean of R, G, B), never patched in training",
        "sigma": 0.1,
        "noise_seed": 7,
        "peer": PEER,
        "served": f"cnn, margin: the served answer, geometric self-ensemble over {SELF_ENSEMBLE} of the 8 "
                  "flips/rotations (models/denoise.json self_ensemble, run_ensemble); cnn_single, margin_single: "
                  "the model alone (/v2/models/denoise/infer)",
        "photos": rows,
        "min_margin_db": min(r["margin"] for r in rows),
        "mean_margin_db": sum(r["margin"] for r in rows) / len(rows),
        "min_margin_single_db": min(r["margin_single"] for r in rows),
        "acceptance": "issue 11: cnn at least 1 dB above the peer on each photo",
        "acceptance_met": bool(min(r["margin"] for r in rows) >= 1.0),
        "architecture": f"DnCNN-style: {DENOISE_NET['depth']} conv 3x3 layers, {DENOISE_NET['channels']} channels, "
                        f"batch-norm on the {DENOISE_NET['depth'] - 2} inner, predicts the noise (output = input - net(input)); "
                        f"receptive field {2 * DENOISE_NET['depth'] + 1}x{2 * DENOISE_NET['depth'] + 1}",
        "training_data": "random patches (size and batch per stage; rot90/flip) of the gray photos under "
                         "../shared/data " + ", ".join(TRAIN_DIRS)
                         + " (nearly flat or smaller than 64 px skipped); position uniform in the photo",
        "noise": "additive N(0, sigma^2) per patch",
        "optimiser": "Adam per stage (fresh moments), rate cosine-decayed from lr to 0, MSE on the predicted noise",
        "stages": [dict(s, photo_weight={"pixels": "photo drawn with probability ~ its pixels",
                                         "sqrt": "photo drawn with probability ~ sqrt(its pixels)"}[s["photo_weight"]],
                        sigma={"uniform": "sigma uniform in 0..0.2",
                               "mid": "sigma half uniform in 0..0.2, half triangular(0, 0.1, 0.2)"}[s["sigma"]])
                   for s in stages],
        "iterations": sum(s["iterations"] for s in stages),
        "growth": "stage 3 starts by inserting identity conv-BN-ReLU blocks after inner blocks " + str(GROW_AFTER) + " (grow_denoise_net)",
        **({"start_weights": stage1_note} if stage1_note else {}),
    })


def write_denoise_fixture(sess):
    """tests/data/denoise: 128x128 centre crops of two held-out photos (gray), the same crops
    with N(0, 0.1^2) noise (seed 11), f32 LE, and figures.json with the PSNR of BayesShrink (see
    PEER) and of the model under onnxruntime on each crop."""
    out = os.path.join(ROOT, "tests", "data", "denoise")
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(11)
    crops = []
    for rel in HELD_OUT[1:5:3]:  # 3063.jpg and 8068.jpg
        img = gray(os.path.join(DATA, rel))
        h, w = img.shape
        clean = img[(h - 128) // 2 : (h + 128) // 2, (w - 128) // 2 : (w + 128) // 2].astype(np.float32)
        noisy = (clean + rng.standard_normal(clean.shape) * 0.1).astype(np.float32)
        name = os.path.splitext(os.path.basename(rel))[0]
        clean.astype("<f4").tofile(os.path.join(out, f"{name}_clean_f32le.bin"))
        noisy.astype("<f4").tofile(os.path.join(out, f"{name}_noisy_f32le.bin"))
        crops.append({"name": name, "source": rel, "width": 128, "height": 128,
                      "noisy_psnr": psnr(noisy, clean),
                      "bayes_shrink_psnr": bayes_shrink_psnr(noisy, clean),
                      "cnn_psnr": psnr(run_plan(sess, noisy), clean),
                      "cnn_ensemble_psnr": psnr(run_ensemble(sess, noisy), clean)})
        print(f"fixture {name}: {crops[-1]}")
    write_json(os.path.join(out, "figures.json"), {
        "made_by": "python3 training/train.py denoise (write_denoise_fixture)",
        "sigma": 0.1, "noise_seed": 11, "self_ensemble": SELF_ENSEMBLE,
        "cnn": "cnn_psnr: the model alone under onnxruntime; cnn_ensemble_psnr: its self-ensemble (served)",
        "peer": PEER,
        "crops": crops})


# ---------------------------------------------------------------------------------------------


def gradcheck():
    rng = np.random.default_rng(0)
    net = nn.Sequential([nn.Conv2d(rng, 2, 3, pad=2, dil=2), nn.BatchNorm(3), nn.ReLU(), nn.MaxPool2(),
                         nn.Conv2d(rng, 3, 2, pad=1), nn.Flatten(), nn.Dense(rng, 2 * 2 * 2, 4)])
    for layer in net.layers:
        for n in layer.params:
            layer.params[n] = layer.params[n].astype(np.float64)
        layer.grads = {n: np.zeros_like(p) for n, p in layer.params.items()}
    x = rng.standard_normal((3, 4, 4, 2))
    labels = np.array([0, 3, 1])

    def loss_of():
        out = net.forward(x, train=True)
        return nn.softmax_xent(out, labels)

    net.zero_grad()
    _, g = loss_of()
    net.backward(g.astype(np.float64))
    worst = 0.0
    for layer in net.layers:
        for n, p in layer.params.items():
            num = np.zeros_like(p)
            for i in np.ndindex(p.shape):
                old = p[i]
                p[i] = old + 1e-5
                lp, _ = loss_of()
                p[i] = old - 1e-5
                lm, _ = loss_of()
                p[i] = old
                num[i] = (lp - lm) / 2e-5
            err = np.abs(num - layer.grads[n]).max() / max(np.abs(num).max(), np.abs(layer.grads[n]).max(), 1e-6)
            worst = max(worst, err)
            print(f"{type(layer).__name__}.{n}: relative error {err:.2e}")
    assert worst < 1e-4, worst


def jaxcheck():
    """JAX's gradients (training/jaxnet.py) against nn.py's backward on a small denoiser (4
    layers, 8 channels, training-mode batch-norm) and the same loss; and JAX's running
    statistics against nn.py's after one step."""
    import jax
    import jax.numpy as jnp

    import jaxnet

    rng = np.random.default_rng(3)
    net = denoise_net(rng, 4, 8)
    x = rng.random((3, 12, 12, 1)).astype(np.float32)
    noise = (rng.standard_normal(x.shape) * 0.1).astype(np.float32)
    train, run = jaxnet.params_of(net)
    net.zero_grad()
    r = net.forward(x + noise, train=True)
    net.backward((2 * (r - noise) / r.size).astype(np.float32))
    m, v, t = jaxnet.adam_state(train)
    # lr 0: the step leaves the weights and returns the loss; the gradients come from value_and_grad.
    step = jaxnet.make_step(net)
    _, run2, m2, _, _, loss = step(train, run, m, v, t, np.float32(0.0), x + noise, noise)
    worst = abs(float(loss) - float(((r - noise) ** 2).mean())) / float(((r - noise) ** 2).mean())
    # A conv bias just before a batch-norm has a gradient of exactly 0 in exact arithmetic
    # (the normalisation removes per-channel constants), so errors are relative to the largest
    # gradient entry of the net, not of that tensor.
    scale = max(float(np.abs(g).max()) for layer in net.layers for g in layer.grads.values())
    for layer, gm in zip(net.layers, m2):
        for k, g in layer.grads.items():
            gj = np.asarray(gm[k]) / 0.1  # m after one step = (1 - b1) * g
            err = np.abs(gj - g).max() / max(np.abs(g).max(), 1e-3 * scale)
            print(f"{type(layer).__name__}.{k}: relative error {err:.2e}")
            worst = max(worst, err)
    for layer, rj in zip(net.layers, run2):
        if rj is not None:
            worst = max(worst, float(np.abs(np.asarray(rj[0]) - layer.mean).max()),
                        float(np.abs(np.asarray(rj[1]) - layer.var).max() / np.abs(layer.var).max()))
    del jax, jnp
    print(f"worst {worst:.2e}")
    assert worst < 1e-3, worst


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "digits":
        train_digits()
    elif what == "denoise":
        # --after-stage N FILE: FILE is the net at the end of stage N (e.g. 2: the model of
        # commit 4bb2270, `git show 4bb2270:models/denoise.onnx`).
        if sys.argv[2:3] == ["--after-stage"]:
            train_denoise(sys.argv[4], int(sys.argv[3]))
        else:
            train_denoise()
    elif what == "denoise-eval":
        # denoise-eval [--stages N]: models/denoise.onnx is the net after the first N stages.
        n = int(sys.argv[3]) if sys.argv[2:3] == ["--stages"] else len(DENOISE_STAGES)
        evaluate_denoise(onnx.load(os.path.join(MODELS, "denoise.onnx")), start_note(n - 1), n)
    elif what == "gradcheck":
        gradcheck()
    elif what == "jaxcheck":
        jaxcheck()
    else:
        sys.exit(__doc__)
