"""The noise network's Mish MLP compiled per row (numba): the forward pass that keeps its pre-activations, and the
vector-Jacobian product through it. Both chain kernels run eps_theta through these functions: the unguided chain
(`colson.nets.chain_kernel`) the forward pass, the guided chain (`colson.guidance.kernel`) forward and backward.

They mirror the trunk of `colson.nets.denoiser.NoiseNet`, the first layer's condition and time parts folded by the
caller into a per-row bias (`BoundNoiseNet.bias`), x the iterate:

    forward   p_0 = bias + x W_x,   p_l = b_l + mish(p_{l-1}) W_l  (l = 1..L),   eps = mish(p_L) W_out + b_out
    backward  d_L = (W_out g) * mish'(p_L),   d_{l-1} = (W_l d_l) * mish'(p_{l-1}),   J^T g = W_x d_0

with J = d eps / d x and g the cotangent of eps. mish(v) = v tanh(softplus(v)) is computed as v p / (p + 2),
p = e (e + 2), e = exp(v): one exp instead of exp, log1p and tanh; above 20 it is v to float32 precision (torch's
softplus threshold), below -20 its exp is clamped (|mish| < 1e-7 there), and mish'(v) = p / (p + 2)
+ v 4 e (e + 1) / (p + 2)^2 reuses the forward's e.

The forward pass is float32 like torch's (each exp in float64, rounded once where it is stored), each layer summed
over its inputs in order; the backward pass is float64. That operation order is part of evaluation's results
(`colson report --verify` re-runs the shipped result files bit for bit): an edit that reorders a sum changes them.
`pack` refuses a network that is not this trunk (`check_noise_net`), so an architecture change fails there
instead of computing another function.

numba keys a cached kernel on its own file only. A cached kernel that inlines these functions closes over
`sources_digest(mish_mlp)`, so that an edit here recompiles it instead of reusing its stale machine code.
"""

from __future__ import annotations

import hashlib
import math
import weakref
from pathlib import Path
from typing import NamedTuple

import numba as nb
import numpy as np
from torch import nn


@nb.njit(cache=True, inline="always")
def mish_exp(v):
    """(mish(v), e) with e = exp(max(v, -20)) kept for `mish_grad` (1.0 above 20, where neither uses it)."""
    if v > 20.0:
        return v, 1.0
    e = math.exp(max(v, -20.0))
    p = e * (e + 2.0)
    return v * p / (p + 2.0), e


@nb.njit(cache=True, inline="always")
def mish(v):
    return mish_exp(v)[0]


@nb.njit(cache=True, inline="always")
def mish_grad(v, e):
    """d mish / dv at v from the e that `mish_exp` kept (1 above 20)."""
    if v > 20.0:
        return 1.0
    p = e * (e + 2.0)
    return p / (p + 2.0) + v * 4.0 * e * (e + 1.0) / ((p + 2.0) * (p + 2.0))


@nb.njit(cache=True, inline="always")
def copy_into(dst, src, n):
    """dst[:n] = src[:n] as a loop: numba compiles an array-to-slice assignment together with a formatted
    shape-mismatch message, about 15 s of the first run's compile (`benchmarks/cold_start.py`)."""
    for i in range(n):
        dst[i] = src[i]


@nb.njit(cache=True, inline="always")
def scratch(w_x, weights):
    """One row's buffers (pre, ex, sizes, h, acc, d, d_in) for `forward` and `vjp`, sized by the widest layer."""
    width = max(w_x.shape[1], weights.shape[2])
    layers = weights.shape[0] + 1
    return (np.empty((layers, width), np.float32), np.empty((layers, width), np.float64),
            np.empty(layers, np.int64), np.empty(width, np.float32), np.empty(width, np.float32),
            np.empty(width, np.float64), np.empty(width, np.float64))


@nb.njit(cache=True, inline="always")
def _dense_mish(x, n_in, w, bias, n_out, h, acc, pre, ex, layer, keep):
    """h[:n_out] = mish(bias + x[:n_in] W[:n_in, :n_out]), W input-major (each row streams through the cache
    once); returns n_out. x may be h itself: every input is read before the first output is written."""
    copy_into(acc, bias, n_out)
    for i in range(n_in):
        xi = x[i]
        for o in range(n_out):
            acc[o] += xi * w[i, o]
    for o in range(n_out):
        if keep:
            pre[layer, o] = acc[o]
            h[o], ex[layer, o] = mish_exp(acc[o])
        else:
            h[o] = mish(acc[o])
    return n_out


@nb.njit(cache=True, inline="always")
def forward(x, bias, w_x, weights, biases, widths, pre, ex, sizes, h, acc, keep):
    """mish(p_L) of one row into h[:n]; returns n. With keep (a constant: inlined, the other branch is compiled
    away), each p_l goes to pre[l] and its exp to ex[l] for `vjp`; the unguided chain, which has no backward
    pass, is about a tenth faster without those stores. x (A,) float32, bias (H0,) float32; w_x and weights
    input-major; the scratch from `scratch`."""
    n = _dense_mish(x, x.shape[0], w_x, bias, w_x.shape[1], h, acc, pre, ex, 0, keep)
    sizes[0] = n
    for layer in range(weights.shape[0]):
        n = _dense_mish(h, n, weights[layer], biases[layer], widths[layer], h, acc, pre, ex, layer + 1, keep)
        sizes[layer + 1] = n
    return n


@nb.njit(cache=True, inline="always")
def output(h, n, w_out, i, start):
    """start + h[:n] W_out[:, i], summed in order: eps_i with start = b_out[i] (or 0 where a caller folds the
    output bias into its own sums)."""
    acc = start
    for k in range(n):
        acc += h[k] * w_out[k, i]
    return acc


@nb.njit(cache=True, inline="always")
def vjp(g, w_out, w_x, weights_t, pre, ex, sizes, d, d_in, out):
    """out[:A] = J^T g, float64, at the row `forward` last ran on; g (A,) float64, d and d_in scratch.

    weights_t[l] is weights[l] transposed, (H_out, H_in): each d_in[i] is summed over o in order, o outermost, so
    that the n_in sums advance side by side along contiguous rows instead of one long dependent chain each."""
    top = weights_t.shape[0]
    for k in range(sizes[top]):  # d_L
        s = w_out[k, 0] * g[0]
        for i in range(1, g.shape[0]):
            s += w_out[k, i] * g[i]
        d[k] = s * mish_grad(pre[top, k], ex[top, k])
    for layer in range(top - 1, -1, -1):  # d_{l-1} = (W_l d_l) * mish'(p_{l-1})
        wt = weights_t[layer]
        n_in, n_out = sizes[layer], sizes[layer + 1]
        d_in[:n_in] = 0.0
        for o in range(n_out):
            do = d[o]
            for i in range(n_in):
                d_in[i] += wt[o, i] * do
        for i in range(n_in):
            d[i] = d_in[i] * mish_grad(pre[layer, i], ex[layer, i])
    for i in range(out.shape[0]):  # W_x d_0
        s = 0.0
        for k in range(sizes[0]):
            s += w_x[i, k] * d[k]
        out[i] = s


class MishMLPWeights(NamedTuple):
    """A `NoiseNet`'s trunk as the kernels take it: float32, C-contiguous, input-major."""

    w_x: np.ndarray
    """(A, H0) first-layer action weights."""
    weights: np.ndarray
    """(L, H_in, H_out) the hidden layers after the first, each in the corner [:n_in, :n_out] of a zero block as
    wide as the widest (one array type whatever the layers: typed lists cost seconds of compiling per process)."""
    weights_t: np.ndarray
    """(L, H_out, H_in) their transposes, for `vjp`."""
    biases: np.ndarray
    """(L, H_out) their biases, zero-padded alike."""
    widths: np.ndarray
    """(L,) int64 each hidden layer's n_out."""
    w_out: np.ndarray
    """(H_L, A) output weights."""
    b_out: np.ndarray
    """(A,) output bias."""


_NOISE_NET_CHILDREN = ("time_mlp", "in_x", "in_t", "in_c", "hidden", "out", "act")
"""NoiseNet's submodules; time_mlp, in_t and in_c make the per-row bias, which torch computes."""


def check_noise_net(net) -> None:
    """Refuse a network that these kernels would compute wrongly: they mirror exactly NoiseNet's trunk,
    in_x (Linear, no bias) -> act -> [hidden[l] (Linear) -> act]... -> out (Linear), act = Mish, widths chained.

    Raises:
        TypeError: another module type, an extra submodule, another activation, a missing or extra bias, or
            widths that do not chain, naming the part.
    """
    from colson.nets.denoiser import Mish, NoiseNet

    where = "the compiled Mish MLP (colson.nets.mish_mlp)"
    if not isinstance(net, NoiseNet):
        raise TypeError(f"{where} mirrors a NoiseNet; got {type(net).__name__}")
    extra = [f"{k} ({type(m).__name__})" for k, m in net.named_children() if k not in _NOISE_NET_CHILDREN]
    if extra:
        raise TypeError(f"{where} computes in_x -> act -> hidden... -> out; NoiseNet has other submodules: "
                        f"{', '.join(extra)}")
    if type(net.act) is not Mish:
        raise TypeError(f"{where} computes Mish activations; NoiseNet.act is {type(net.act).__name__}")

    def linear(m, name: str, bias: bool, n_in: int | None):
        if type(m) is not nn.Linear:
            raise TypeError(f"{where}: NoiseNet.{name} must be an nn.Linear; got {type(m).__name__}")
        if (m.bias is not None) != bias:
            raise TypeError(f"{where}: NoiseNet.{name} must have {'a' if bias else 'no'} bias")
        if n_in is not None and m.in_features != n_in:
            raise TypeError(f"{where}: NoiseNet.{name} takes {m.in_features} inputs; the layer before it gives "
                            f"{n_in}")
        return m.out_features

    if type(net.hidden) is not nn.ModuleList:
        raise TypeError(f"{where}: NoiseNet.hidden must be an nn.ModuleList of nn.Linear; got "
                        f"{type(net.hidden).__name__}")
    width = linear(net.in_x, "in_x", False, None)
    for i, layer in enumerate(net.hidden):
        width = linear(layer, f"hidden[{i}]", True, width)
    if linear(net.out, "out", True, width) != net.in_x.in_features:
        raise TypeError(f"{where}: NoiseNet.out gives {net.out.out_features} outputs for {net.in_x.in_features} "
                        f"action inputs")


_PACKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def stack_layers(weights: list[np.ndarray], biases: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F_in, F_out) float32 layers and their (F_out,) biases -> zero-padded (L, I, O) weights, (L, O, I)
    transposes and (L, O) biases, I and O the widest (at least 1, so that no layer gives empty blocks)."""
    wide_in = max([w.shape[0] for w in weights], default=1)
    wide_out = max([w.shape[1] for w in weights], default=1)
    w3 = np.zeros((len(weights), wide_in, wide_out), np.float32)
    b2 = np.zeros((len(weights), wide_out), np.float32)
    for k, (w, b) in enumerate(zip(weights, biases)):
        w3[k, :w.shape[0], :w.shape[1]] = w
        b2[k, :b.shape[0]] = b
    return w3, np.ascontiguousarray(w3.transpose(0, 2, 1)), b2


def pack(net) -> MishMLPWeights:
    """`net`'s (a `colson.nets.denoiser.NoiseNet`) trunk packed for the kernels, checked (`check_noise_net`) and
    rebuilt only when a submodule or a parameter has changed since (torch bumps a tensor's version at every
    in-place update: optimiser steps, load_state_dict, target updates; not writes through `.data`). Building the
    typed lists at every call cost about a tenth of a one-robot action."""
    try:
        layers = (net.in_x, *net.hidden, net.out)
        key = (tuple(net._modules.values()), layers,
               tuple(p._version for m in layers for p in m._parameters.values() if p is not None))
    except (AttributeError, TypeError):  # not a NoiseNet's trunk at all: say what is wrong
        check_noise_net(net)
        raise
    hit = _PACKED.get(net)
    if hit is not None and hit[0] == key:
        return hit[1]
    check_noise_net(net)
    f32 = lambda t: np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)  # noqa: E731
    layers = list(net.hidden)

    weights, weights_t, biases = stack_layers([f32(layer.weight.t()) for layer in layers],
                                              [f32(layer.bias) for layer in layers])
    packed = MishMLPWeights(w_x=f32(net.in_x.weight.t()), weights=weights, weights_t=weights_t, biases=biases,
                            widths=np.array([layer.out_features for layer in layers], np.int64),
                            w_out=f32(net.out.weight.t()), b_out=f32(net.out.bias))
    _PACKED[net] = (key, packed)
    return packed


@nb.njit(cache=True, parallel=True)
def _eps_rows(x, bias, w_x, weights, biases, widths, weights_t, w_out, b_out, g, eps, jtg):
    for b in nb.prange(x.shape[0]):
        pre, ex, sizes, h, acc, d, d_in = scratch(w_x, weights)
        n = forward(x[b], bias[b], w_x, weights, biases, widths, pre, ex, sizes, h, acc, True)
        for i in range(eps.shape[1]):
            eps[b, i] = output(h, n, w_out, i, b_out[i])
        if g.shape[0]:
            vjp(g[b], w_out, w_x, weights_t, pre, ex, sizes, d, d_in, jtg[b])
    return eps, jtg


def eps_rows(net: MishMLPWeights, x: np.ndarray, bias: np.ndarray, g: np.ndarray | None = None):
    """eps of each row, and with a cotangent g its vector-Jacobian product J^T g, on the kernels' functions.

    Args:
        net: the packed trunk (`pack`).
        x: (B, A) iterates.
        bias: (B, H0) the first layer's other parts (time and condition, with the bias).
        g: optional (B, A) cotangents of eps.

    Returns:
        (B, A) float32 eps; with g also (B, A) float64 J^T g, J = d eps / d x of each row.
    """
    x = np.ascontiguousarray(x, dtype=np.float32)
    rows, dim = x.shape
    grads = np.zeros((0, dim)) if g is None else np.ascontiguousarray(g, dtype=np.float64)
    eps, jtg = _eps_rows(x, np.ascontiguousarray(bias, dtype=np.float32), net.w_x, net.weights, net.biases,
                         net.widths, net.weights_t, net.w_out, net.b_out, grads, np.empty((rows, dim), np.float32),
                         np.empty((rows if g is not None else 0, dim), np.float64))
    return eps if g is None else (eps, jtg)


def sources_digest(*modules) -> str:
    """A digest of the modules' source files, for a cached kernel that inlines their njit functions to close over
    (numba keys its cache on the kernel's own file and closure, not on the files it calls into)."""
    digest = hashlib.sha256()
    for module in modules:
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()
