"""The unguided reverse chain as one compiled loop (numba), each row on its own: one-robot latency, and
evaluation's row-exact path at every batch size (`colson.nets.compiled`).

At B = 1 the torch chain is dispatch-bound: about seven ops per step, each costing more in dispatch than in
arithmetic, 700 in all for T = 100. This kernel runs the same fused step as `BoundNoiseNet.fused_step`,

    h_0 = mish(rows[j] + x W_x),   h_l = mish(b_l + h_{l-1} W_l),
    x   <- clip(fast_x[j] x + fast_eps[j] (h_L W_out) + z_j, -1, 1)      (z_j: scaled noise plus offsets[j])

for all steps in one call, in float32 like the torch path. Results equal the torch chain to float32 rounding
(summation order differs); tests/nets/test_chain_kernel.py holds the torch path as its oracle. Training's
batched sampling hands it only batches up to `CHAIN_KERNEL_MAX_BATCH`: with more rows the BLAS-backed torch path
is faster, but rounds a row by its batch.
"""

from __future__ import annotations

import math
import weakref
from typing import NamedTuple

import numba as nb
import numpy as np

CHAIN_KERNEL_MAX_BATCH = 8
"""Largest batch the sampler hands to this kernel; bigger batches stay on torch's matmuls. On the 2-core
machine at one torch thread the kernel is still ahead at B = 16 (benchmarks/train_throughput.py without
--quick); 8 leaves a margin for faster BLAS."""


@nb.njit(cache=True, inline="always")
def _mish(v):
    # x tanh(softplus(x)) = x p / (p + 2) with p = e^x (e^x + 2): one exp instead of exp, log1p and tanh.
    # Above 20 mish is x to float32 precision (torch's softplus threshold), below -20 it is 0 to 1e-7.
    if v > 20.0:
        return v
    n = math.exp(max(v, -20.0))
    p = n * (n + 2.0)
    return v * p / (p + 2.0)


@nb.njit(cache=True, inline="always")
def _dense_mish(h, n_in, w, bias, out):
    """out[:n_out] = mish(bias + h[:n_in] W), input-major W (n_in, n_out): rows stream through the cache."""
    n_out = w.shape[1]
    out[:n_out] = bias
    for i in range(n_in):
        hi = h[i]
        for o in range(n_out):
            out[o] += hi * w[i, o]
    for o in range(n_out):
        out[o] = _mish(out[o])
    return n_out


@nb.njit(cache=True, parallel=True)
def _run(x, rows, w_x, weights, biases, w_out, fast_x, fast_eps, z, steps):
    """x (B, A) start, updated in place; rows (K, B, H0); z (K, B, A) in execution order; steps (K,) chain j.
    Each row runs its whole chain on one thread, so neither the batch nor the thread count changes it."""
    b_rows, a_dim = x.shape
    width = w_x.shape[1]
    for w in weights:
        width = max(width, w.shape[1])
    for b in nb.prange(b_rows):
        h = np.empty(width, np.float32)
        g = np.empty(width, np.float32)
        for r in range(steps.shape[0]):
            j = steps[r]
            n = _dense_mish(x[b], a_dim, w_x, rows[j, b], h)
            for layer in range(len(weights)):
                n = _dense_mish(h, n, weights[layer], biases[layer], g)
                h[:n] = g[:n]
            for i in range(a_dim):
                acc = np.float32(0.0)
                for k in range(n):
                    acc += h[k] * w_out[k, i]
                v = fast_x[j] * x[b, i] + fast_eps[j] * acc + z[r, b, i]
                x[b, i] = min(max(v, np.float32(-1.0)), np.float32(1.0))
    return x


class KernelWeights(NamedTuple):
    """A noise network's weights as the compiled chains take them: float32, C-contiguous, input-major."""

    w_x: np.ndarray
    """(A, H0) first-layer action weights."""
    weights: nb.typed.List
    """(H_in, H_out) of each hidden layer after the first."""
    weights_t: nb.typed.List
    """Their transposes (H_out, H_in), for backward passes (`colson.guidance.kernel`)."""
    biases: nb.typed.List
    """(H_out,) of each hidden layer after the first."""
    w_out: np.ndarray
    """(H_L, A) output weights."""
    b_out: np.ndarray
    """(A,) output bias."""


_PACKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def kernel_weights(net) -> KernelWeights:
    """`net`'s (a `colson.nets.denoiser.NoiseNet`) weights packed for the kernels, rebuilt only when a parameter
    has changed since (torch bumps a tensor's version at every in-place update: optimiser steps, load_state_dict,
    target updates; not writes through `.data`). Building the typed lists at every call cost about a tenth of a
    one-robot action."""
    params = [net.in_x.weight, *(t for layer in net.hidden for t in (layer.weight, layer.bias)), net.out.weight,
              net.out.bias]
    key = tuple(p._version for p in params)
    hit = _PACKED.get(net)
    if hit is not None and hit[0] == key:
        return hit[1]
    f32 = lambda t: np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)  # noqa: E731
    layers = list(net.hidden)

    def typed(arrays, kind):
        return nb.typed.List(arrays) if arrays else nb.typed.List.empty_list(kind)

    packed = KernelWeights(w_x=f32(net.in_x.weight.t()),
                           weights=typed([f32(layer.weight.t()) for layer in layers], nb.float32[:, ::1]),
                           weights_t=typed([f32(layer.weight) for layer in layers], nb.float32[:, ::1]),
                           biases=typed([f32(layer.bias) for layer in layers], nb.float32[::1]),
                           w_out=f32(net.out.weight.t()), b_out=f32(net.out.bias))
    _PACKED[net] = (key, packed)
    return packed


def run_chain(x: np.ndarray, rows: np.ndarray, net: KernelWeights, fast_x: np.ndarray, fast_eps: np.ndarray,
              z: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Run the fused unguided chain.

    Args:
        x: (B, A) x_K.
        rows: (K, B, H0) first-layer bias per chain position and row (time table + condition).
        net: the network's weights (`kernel_weights`); the output bias is folded into z.
        fast_x, fast_eps: (K,) folded step coefficients.
        z: (K, B, A) per-step noise scaled by sigma, plus fast_eps * output bias, in execution order.
        steps: (K,) int64 chain position of each execution step.

    Returns:
        (B, A) float32 actions x_0 in [-1, 1].
    """
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _run(f32(x).copy(), f32(rows), net.w_x, net.weights, net.biases, net.w_out, f32(fast_x), f32(fast_eps),
                f32(z), np.ascontiguousarray(steps, dtype=np.int64))
