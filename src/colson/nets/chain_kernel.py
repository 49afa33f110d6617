"""The unguided reverse chain as one compiled loop (numba), each row on its own: one-robot latency, and
evaluation's row-exact path at every batch size (`colson.nets.compiled`).

At B = 1 the torch chain is dispatch-bound: about seven ops per step, each costing more in dispatch than in
arithmetic, 700 in all for T = 100. This kernel runs the same fused step as `BoundNoiseNet.fused_step`,

    h_0 = mish(rows[j] + x W_x),   h_l = mish(b_l + h_{l-1} W_l)        (`colson.nets.mish_mlp.forward`)
    x   <- clip(fast_x[j] x + fast_eps[j] (h_L W_out) + z_j, -1, 1)      (z_j: scaled noise plus offsets[j])

for all steps in one call, in float32 like the torch path. Results equal the torch chain to float32 rounding
(summation order differs); tests/nets/test_chain_kernel.py holds the torch path as its oracle. Training's
batched sampling hands it only batches up to `CHAIN_KERNEL_MAX_BATCH`: with more rows the BLAS-backed torch path
is faster, but rounds a row by its batch.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from colson.nets import mish_mlp
from colson.nets.mish_mlp import MishMLPWeights, forward, output, scratch

CHAIN_KERNEL_MAX_BATCH = 8
"""Largest batch the sampler hands to this kernel; bigger batches stay on torch's matmuls. On the 2-core
machine at one torch thread the kernel is still ahead at B = 16 (benchmarks/train_throughput.py without
--quick); 8 leaves a margin for faster BLAS."""


def _compile(inlined: str):
    @nb.njit(cache=True, parallel=True)
    def run(x, rows, w_x, weights, biases, widths, w_out, fast_x, fast_eps, z, steps):
        """x (B, A) start, updated in place; rows (K, B, H0); z (K, B, A) in execution order; steps (K,) chain
        j. Each row runs its whole chain on one thread, so neither the batch nor the thread count changes it."""
        inlined  # noqa: B018  (keys the cache on mish_mlp's source, see mish_mlp.sources_digest)
        b_rows, a_dim = x.shape
        for b in nb.prange(b_rows):
            pre, ex, sizes, h, acc, _, _ = scratch(w_x, weights)
            for r in range(steps.shape[0]):
                j = steps[r]
                n = forward(x[b], rows[j, b], w_x, weights, biases, widths, pre, ex, sizes, h, acc, False)
                for i in range(a_dim):
                    # the output bias is in z: fast_eps (h W_out + b_out) = fast_eps h W_out + (fast_eps b_out)
                    v = fast_x[j] * x[b, i] + fast_eps[j] * output(h, n, w_out, i, np.float32(0.0)) + z[r, b, i]
                    x[b, i] = min(max(v, np.float32(-1.0)), np.float32(1.0))
        return x

    return run


_run = _compile(mish_mlp.sources_digest(mish_mlp))


def run_chain(x: np.ndarray, rows: np.ndarray, net: MishMLPWeights, fast_x: np.ndarray, fast_eps: np.ndarray,
              z: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Run the fused unguided chain.

    Args:
        x: (B, A) x_K.
        rows: (K, B, H0) first-layer bias per chain position and row (time table + condition).
        net: the network's weights (`colson.nets.mish_mlp.pack`); the output bias is folded into z.
        fast_x, fast_eps: (K,) folded step coefficients.
        z: (K, B, A) per-step noise scaled by sigma, plus fast_eps * output bias, in execution order.
        steps: (K,) int64 chain position of each execution step.

    Returns:
        (B, A) float32 actions x_0 in [-1, 1].
    """
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _run(f32(x).copy(), f32(rows), net.w_x, net.weights, net.biases, net.widths, net.w_out, f32(fast_x),
                f32(fast_eps), f32(z), np.ascontiguousarray(steps, dtype=np.int64))
