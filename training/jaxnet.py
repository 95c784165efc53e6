"""The denoiser's training step in JAX (CPU jaxlib from PyPI): the same network as
`train.denoise_net` (nn.Conv2d / nn.BatchNorm / nn.ReLU, NHWC, weights (ky, kx, cin, cout)),
with gradients from `jax.grad` and the whole step (forward, backward, Adam) compiled once by
XLA. The weights go back into an `nn.Sequential` for the ONNX export (export.py), so the served
graph is exactly the one nn.py describes.

Conventions as nn.py: convolution is cross-correlation with zero padding 1 (3x3, stride 1);
batch-norm in training normalises with the batch's mean and biased variance over N, H, W
(eps 1e-5) and updates running statistics with momentum 0.1 and the unbiased variance
(PyTorch's rule); Adam (b1 0.9, b2 0.999, eps 1e-8) with bias correction.
"""
import numpy as np

import jax
import jax.numpy as jnp
from jax import lax

import nn

EPS = 1e-5
MOMENTUM = 0.1


def params_of(net):
    """(trainable, running): trainable = list per layer of dicts of jnp arrays; running = list
    per layer of (mean, var) for batch-norm layers (None elsewhere)."""
    train, run = [], []
    for layer in net.layers:
        train.append({k: jnp.asarray(v) for k, v in layer.params.items()})
        run.append((jnp.asarray(layer.mean), jnp.asarray(layer.var)) if isinstance(layer, nn.BatchNorm) else None)
    return train, run


def store(net, train, run):
    """Writes trainable weights and running statistics back into the nn.Sequential."""
    for layer, p, r in zip(net.layers, train, run):
        for k in layer.params:
            layer.params[k] = np.asarray(p[k], np.float32)
        if r is not None:
            layer.mean, layer.var = np.asarray(r[0], np.float32), np.asarray(r[1], np.float32)


def make_step(net, b1=0.9, b2=0.999, eps=1e-8):
    kinds = [type(layer).__name__ for layer in net.layers]
    pads = [getattr(layer, "pad", 0) for layer in net.layers]
    dils = [getattr(layer, "dil", 1) for layer in net.layers]

    def forward(train, x):
        stats = []
        for kind, p, pad, dil in zip(kinds, train, pads, dils):
            if kind == "Conv2d":
                x = lax.conv_general_dilated(x, p["W"], (1, 1), [(pad, pad), (pad, pad)],
                                             rhs_dilation=(dil, dil),
                                             dimension_numbers=("NHWC", "HWIO", "NHWC")) + p["b"]
                stats.append(None)
            elif kind == "BatchNorm":
                mu = x.mean((0, 1, 2))
                var = ((x - mu) ** 2).mean((0, 1, 2))
                x = (x - mu) * lax.rsqrt(var + EPS) * p["gamma"] + p["beta"]
                stats.append((mu, var))
            elif kind == "ReLU":
                x = jnp.maximum(x, 0)
                stats.append(None)
            else:
                raise TypeError(kind)
        return x, stats

    def loss_fn(train, noisy, noise):
        r, stats = forward(train, noisy)
        return jnp.mean((r - noise) ** 2), stats

    @jax.jit
    def step(train, run, m, v, t, lr, noisy, noise):
        (loss, stats), g = jax.value_and_grad(loss_fn, has_aux=True)(train, noisy, noise)
        t = t + 1
        m = jax.tree_util.tree_map(lambda a, b: b1 * a + (1 - b1) * b, m, g)
        v = jax.tree_util.tree_map(lambda a, b: b2 * a + (1 - b2) * b * b, v, g)
        c1, c2 = 1 - b1**t, 1 - b2**t
        train = jax.tree_util.tree_map(lambda p, a, b: p - lr * (a / c1) / (jnp.sqrt(b / c2) + eps), train, m, v)
        n = noisy.shape[0] * noisy.shape[1] * noisy.shape[2]
        new_run = []
        for r, s in zip(run, stats):
            if r is None:
                new_run.append(None)
            else:
                new_run.append(((1 - MOMENTUM) * r[0] + MOMENTUM * s[0],
                                (1 - MOMENTUM) * r[1] + MOMENTUM * s[1] * n / max(n - 1, 1)))
        return train, new_run, m, v, t, loss

    return step


def adam_state(train):
    zeros = jax.tree_util.tree_map(jnp.zeros_like, train)
    return zeros, jax.tree_util.tree_map(jnp.zeros_like, train), jnp.asarray(0.0, jnp.float32)
