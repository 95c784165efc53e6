"""A small numpy autograd for sequential CNNs: just what the two built-in models need.

Activations are NHWC float32 inside (so im2col is a concatenation along the last axis);
the ONNX export (export.py) converts the weights to ONNX's NCHW/OIHW conventions.

Every layer has `forward(x, train)` (caching what its backward needs) and `backward(dy)`
returning dx and accumulating its parameter gradients in `self.grads` (same keys as
`self.params`). The reference check of each backward is `python3 training/train.py gradcheck`
(finite differences in float64).
"""
import numpy as np


class Conv2d:
    """3x3 (or kxk) convolution, stride 1, zero padding `pad`, dilation `dil`, bias.

    y[n, i, j, o] = b[o] + sum_{ky, kx, c} x[n, i + ky*dil - pad, j + kx*dil - pad, c] * W[ky, kx, c, o]
    (cross-correlation, as ONNX Conv defines it).
    """

    def __init__(self, rng, cin, cout, k=3, pad=1, dil=1):
        std = np.sqrt(2.0 / (cin * k * k))  # He initialisation (ReLU nets)
        self.k, self.pad, self.dil, self.cin, self.cout = k, pad, dil, cin, cout
        self.params = {
            "W": (rng.standard_normal((k, k, cin, cout)) * std).astype(np.float32),
            "b": np.zeros(cout, np.float32),
        }
        self.grads = {n: np.zeros_like(p) for n, p in self.params.items()}

    def _cols(self, xp, h, w):
        """im2col: cols[n, i, j, (ky*k + kx)*c + ci] = xp[n, i + ky*dil, j + kx*dil, ci], one
        contiguous copy of a strided view (several times faster than concatenating k*k slices)."""
        k, d = self.k, self.dil
        n, c = xp.shape[0], xp.shape[3]
        s0, s1, s2, s3 = xp.strides
        view = np.lib.stride_tricks.as_strided(
            xp, (n, h, w, k, k, c), (s0, s1, s2, s1 * d, s2 * d, s3), writeable=False)
        return np.ascontiguousarray(view).reshape(n, h, w, k * k * c)

    def forward(self, x, train):
        n, h, w, c = x.shape
        p, k, d = self.pad, self.k, self.dil
        ho, wo = h + 2 * p - d * (k - 1), w + 2 * p - d * (k - 1)
        xp = np.pad(x, ((0, 0), (p, p), (p, p), (0, 0)))
        cols = self._cols(xp, ho, wo).reshape(n * ho * wo, k * k * c)
        wm = self.params["W"].reshape(k * k * c, self.cout)
        y = cols @ wm + self.params["b"]
        if train:
            self.cache = (x.shape, xp.shape, cols, ho, wo)
        return y.reshape(n, ho, wo, self.cout)

    def backward(self, dy):
        (n, h, w, c), xps, cols, ho, wo = self.cache
        k, d, p = self.k, self.dil, self.pad
        dy2 = dy.reshape(-1, self.cout)
        self.grads["W"] += (cols.T @ dy2).reshape(self.params["W"].shape)
        self.grads["b"] += dy2.sum(0)
        dcols = (dy2 @ self.params["W"].reshape(k * k * c, self.cout).T).reshape(n, ho, wo, k * k, c)
        dxp = np.zeros(xps, dcols.dtype)
        for t, (ky, kx) in enumerate((a, b) for a in range(k) for b in range(k)):
            dxp[:, ky * d : ky * d + ho, kx * d : kx * d + wo, :] += dcols[:, :, :, t, :]
        self.cache = None
        return dxp[:, p : p + h, p : p + w, :]


class BatchNorm:
    """Per-channel batch normalisation over N, H, W; running statistics (momentum 0.1, as
    PyTorch) for inference, where y = (x - mean) / sqrt(var + eps) * gamma + beta."""

    def __init__(self, c, eps=1e-5, momentum=0.1):
        self.eps, self.momentum = eps, momentum
        self.params = {"gamma": np.ones(c, np.float32), "beta": np.zeros(c, np.float32)}
        self.grads = {n: np.zeros_like(p) for n, p in self.params.items()}
        self.mean = np.zeros(c, np.float32)
        self.var = np.ones(c, np.float32)

    def forward(self, x, train):
        if not train:
            return (x - self.mean) / np.sqrt(self.var + self.eps) * self.params["gamma"] + self.params["beta"]
        axes = (0, 1, 2)
        mu = x.mean(axes)
        var = x.var(axes)
        m = x.size // x.shape[-1]
        self.mean = (1 - self.momentum) * self.mean + self.momentum * mu
        self.var = (1 - self.momentum) * self.var + self.momentum * var * m / max(m - 1, 1)
        inv = 1.0 / np.sqrt(var + self.eps)
        xh = (x - mu) * inv
        self.cache = (xh, inv)
        return xh * self.params["gamma"] + self.params["beta"]

    def backward(self, dy):
        xh, inv = self.cache
        axes = (0, 1, 2)
        self.grads["gamma"] += (dy * xh).sum(axes)
        self.grads["beta"] += dy.sum(axes)
        g = dy * self.params["gamma"]
        dx = inv * (g - g.mean(axes) - xh * (g * xh).mean(axes))
        self.cache = None
        return dx.astype(dy.dtype)


class ReLU:
    params = {}
    grads = {}

    def forward(self, x, train):
        if train:
            self.mask = x > 0
        return np.maximum(x, 0)

    def backward(self, dy):
        return dy * self.mask


class MaxPool2:
    """2x2 max-pool, stride 2 (H and W even)."""

    params = {}
    grads = {}

    def forward(self, x, train):
        n, h, w, c = x.shape
        r = x.reshape(n, h // 2, 2, w // 2, 2, c)
        y = r.max((2, 4))
        if train:
            # First maximum of each window only (ties: one gradient path, as the max is).
            flat = r.transpose(0, 1, 3, 5, 2, 4).reshape(n, h // 2, w // 2, c, 4)
            idx = flat.argmax(-1)
            self.cache = (x.shape, idx)
        return y

    def backward(self, dy):
        (n, h, w, c), idx = self.cache
        onehot = np.zeros((n, h // 2, w // 2, c, 4), dy.dtype)
        np.put_along_axis(onehot, idx[..., None], 1.0, axis=-1)
        g = onehot * dy[..., None]
        g = g.reshape(n, h // 2, w // 2, c, 2, 2).transpose(0, 1, 4, 2, 5, 3)
        return g.reshape(n, h, w, c)


class Flatten:
    """NHWC -> (N, H*W*C); export.py permutes the next Dense layer's rows to ONNX's NCHW order."""

    params = {}
    grads = {}

    def forward(self, x, train):
        self.shape = x.shape
        return x.reshape(x.shape[0], -1)

    def backward(self, dy):
        return dy.reshape(self.shape)


class Dense:
    """y = x @ W + b (ONNX Gemm with transB = 0)."""

    def __init__(self, rng, nin, nout):
        std = np.sqrt(2.0 / nin)
        self.params = {
            "W": (rng.standard_normal((nin, nout)) * std).astype(np.float32),
            "b": np.zeros(nout, np.float32),
        }
        self.grads = {n: np.zeros_like(p) for n, p in self.params.items()}

    def forward(self, x, train):
        if train:
            self.x = x
        return x @ self.params["W"] + self.params["b"]

    def backward(self, dy):
        self.grads["W"] += self.x.T @ dy
        self.grads["b"] += dy.sum(0)
        return dy @ self.params["W"].T


class Sequential:
    def __init__(self, layers):
        self.layers = layers

    def forward(self, x, train=False):
        for layer in self.layers:
            x = layer.forward(x, train)
        return x

    def backward(self, dy):
        for layer in reversed(self.layers):
            dy = layer.backward(dy)
        return dy

    def zero_grad(self):
        for layer in self.layers:
            for g in layer.grads.values():
                g[...] = 0


class Adam:
    """Adam (Kingma & Ba) with decoupled weight decay on conv/dense weights only."""

    def __init__(self, net, lr=1e-3, b1=0.9, b2=0.999, eps=1e-8, wd=0.0):
        self.net, self.lr, self.b1, self.b2, self.eps, self.wd = net, lr, b1, b2, eps, wd
        self.t = 0
        self.m = [{n: np.zeros_like(p) for n, p in l.params.items()} for l in net.layers]
        self.v = [{n: np.zeros_like(p) for n, p in l.params.items()} for l in net.layers]

    def step(self):
        self.t += 1
        c1, c2 = 1 - self.b1**self.t, 1 - self.b2**self.t
        for layer, m, v in zip(self.net.layers, self.m, self.v):
            for n, p in layer.params.items():
                g = layer.grads[n]
                m[n] = self.b1 * m[n] + (1 - self.b1) * g
                v[n] = self.b2 * v[n] + (1 - self.b2) * g * g
                if self.wd and n == "W":
                    p -= self.lr * self.wd * p
                p -= (self.lr * (m[n] / c1) / (np.sqrt(v[n] / c2) + self.eps)).astype(p.dtype)


def softmax_xent(logits, labels):
    """Mean cross-entropy of softmax(logits) against integer labels, and its gradient."""
    z = logits - logits.max(1, keepdims=True)
    e = np.exp(z)
    p = e / e.sum(1, keepdims=True)
    n = logits.shape[0]
    loss = -np.log(p[np.arange(n), labels] + 1e-12).mean()
    g = p.copy()
    g[np.arange(n), labels] -= 1
    return loss, (g / n).astype(logits.dtype)
