"""Row-exact forward passes: the crowd encoder and the policies' MLPs compiled per row (numba).

Torch's CPU matmuls pick their kernels, and so their summation order, by the shape of the whole batch: one row
rounds differently among 1, 7 or 256 rows, and a closed-loop rollout grows that last bit into another episode.
Evaluation therefore computes every row on its own, with one fixed operation order, so that a case's actions
are the same bits whatever its batch, its worker or the cases beside it:

    encoder   x_r = w_r(s^r), x_i = w_h(s^i) for the real pedestrians only   (1 + n, E), ReLU MLPs
              A = row-softmax(X W_a X^T),  H_{l+1} = ReLU((A H_l) W_l) + H_l,  c = H_L[0]
    dense     y = act(b + x W)                     W input-major (F_in, F_out), summed over F_in in order

Padded pedestrian slots are left out rather than masked: their attention weight is exactly 0 in the torch
module, so the function is the same and a row does not depend on how many slots its batch pads to. Arithmetic
is float32 as torch's (exp in float64, rounded once), without fused multiply-adds (numba does not contract
without fastmath), so results do not depend on the CPU's vector width; they equal the torch modules to float32
rounding (tests/nets/test_compiled.py holds those as the oracle). Rows run in parallel (`prange`), each on one
thread from start to end, so the thread count does not change them either.
"""

from __future__ import annotations

import math
import weakref
from typing import NamedTuple

import numba as nb
import numpy as np
import torch
from torch import nn

from colson.nets import mish_mlp
from colson.nets.gnn import CrowdGNN
from colson.nets.mish_mlp import copy_into, mish

ACT_NONE, ACT_RELU, ACT_MISH, ACT_TANH = 0, 1, 2, 3
"""Activation codes of a packed layer."""


@nb.njit(cache=True, inline="always")
def _act(v, kind):
    if kind == ACT_RELU:
        return max(v, np.float32(0.0))
    if kind == ACT_MISH:  # the chain kernels' Mish (`colson.nets.mish_mlp`)
        return np.float32(mish(v))
    if kind == ACT_TANH:
        return np.float32(math.tanh(v))
    return v


@nb.njit(cache=True, inline="always")
def _dense(x, n_in, w, bias, n_out, kind, out):
    """out[:n_out] = act(bias + x[:n_in] W[:n_in, :n_out]); returns n_out."""
    for o in range(n_out):
        out[o] = bias[o]
    for i in range(n_in):
        xi = x[i]
        for o in range(n_out):
            out[o] += xi * w[i, o]
    for o in range(n_out):
        out[o] = _act(out[o], kind)
    return n_out


@nb.njit(cache=True, inline="always")
def _mlp_into(x, n_in, weights, biases, widths, kinds, a, b):
    """The layer stack on x[:n_in]; the result is in a[:n] (a, b: scratch of the widest layer). Returns n."""
    copy_into(a, x, n_in)
    n = n_in
    for layer in range(weights.shape[0]):
        n = _dense(a, n, weights[layer], biases[layer], widths[layer], kinds[layer], b)
        copy_into(a, b, n)
    return n


class MLPWeights(NamedTuple):
    """A stack of dense layers as the kernels take it: float32, C-contiguous, input-major."""

    weights: np.ndarray
    """(L, I, O) each layer's (F_in, F_out) in the corner of a zero block as wide as the widest (one array type
    whatever the layers: typed lists cost seconds of compiling per process)."""
    biases: np.ndarray
    """(L, O) each layer's (F_out,) bias, zero-padded (zeros for a layer without bias)."""
    widths: np.ndarray
    """(L,) int64 each layer's F_out."""
    kinds: np.ndarray
    """(L,) int64 activation code after each layer."""

    @property
    def width(self) -> int:
        """The widest input or output, the scratch size."""
        return max(self.weights.shape[1:])


class EncoderWeights(NamedTuple):
    """A `CrowdGNN`'s weights for `encode_rows`."""

    robot: MLPWeights
    human: MLPWeights
    w_a: np.ndarray
    """(E, E) attention bilinear form."""
    w_gcn: np.ndarray
    """(L, E, E) graph-convolution weights."""


def _f32(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)


def pack_mlp(layers: list[tuple[nn.Linear, int]]) -> MLPWeights:
    """(Linear, activation code) pairs -> `MLPWeights`."""
    ws, bs, kinds = [], [], []
    for lin, kind in layers:
        if not isinstance(lin, nn.Linear):
            raise TypeError(f"expected nn.Linear layers; got {type(lin).__name__}")
        ws.append(_f32(lin.weight.t()))
        bs.append(_f32(lin.bias) if lin.bias is not None else np.zeros(lin.out_features, np.float32))
        kinds.append(kind)
    weights, _, biases = mish_mlp.stack_layers(ws, bs)
    return MLPWeights(weights, biases, np.array([w.shape[1] for w in ws], np.int64), np.array(kinds, np.int64))


def sequential_layers(seq: nn.Sequential) -> list[tuple[nn.Linear, int]]:
    """The (Linear, activation) pairs of a Sequential of Linear layers each optionally followed by ReLU, Mish or
    Tanh. Any other module is refused, so an architecture change fails loudly here instead of computing another
    function."""
    from colson.nets.denoiser import Mish

    acts = {nn.ReLU: ACT_RELU, Mish: ACT_MISH, nn.Tanh: ACT_TANH}
    out: list[tuple[nn.Linear, int]] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            out.append((m, ACT_NONE))
        elif type(m) in acts and out and out[-1][1] == ACT_NONE:
            out[-1] = (out[-1][0], acts[type(m)])
        else:
            raise TypeError(f"cannot compile a {type(m).__name__} in this position of {seq}")
    return out


def pack_encoder(enc: CrowdGNN) -> EncoderWeights:
    if not isinstance(enc, CrowdGNN):
        raise TypeError(f"expected a CrowdGNN; got {type(enc).__name__}")
    return EncoderWeights(robot=pack_mlp(sequential_layers(enc.w_r)), human=pack_mlp(sequential_layers(enc.w_h)),
                          w_a=_f32(enc.w_a), w_gcn=np.ascontiguousarray(np.stack([_f32(w) for w in enc.w_gcn])))


@nb.njit(cache=True, inline="always")
def _matmul(a, b, rows):
    """(rows, K) x (K, F) -> (rows, F) float32 from the first `rows` rows of a, summed over K in order."""
    out = np.zeros((rows, b.shape[1]), np.float32)
    for i in range(rows):
        for p in range(b.shape[0]):
            v = a[i, p]
            for q in range(b.shape[1]):
                out[i, q] += v * b[p, q]
    return out


@nb.njit
def _encode_row(robot, humans, mask, rw, rb, rs, rk, hw, hb, hs, hk, w_a, w_gcn, width, out):
    """One row of the encoder (module docstring) into out (E,)."""
    e = w_a.shape[0]
    n = 0
    for i in range(mask.shape[0]):
        if mask[i]:
            n += 1
    a = np.empty(width, np.float32)
    b = np.empty(width, np.float32)
    x = np.empty((1 + n, e), np.float32)  # node embeddings, robot first, real pedestrians in slot order
    _mlp_into(robot, robot.shape[0], rw, rb, rs, rk, a, b)
    copy_into(x[0], a, e)
    k = 1
    for i in range(mask.shape[0]):
        if mask[i]:
            _mlp_into(humans[i], humans.shape[1], hw, hb, hs, hk, a, b)
            copy_into(x[k], a, e)
            k += 1
    m = 1 + n
    u = _matmul(x, w_a, m)  # X W_a
    attn = np.empty((m, m), np.float32)
    for i in range(m):
        top = -np.inf
        for j in range(m):
            s = np.float32(0.0)
            for q in range(e):
                s += u[i, q] * x[j, q]
            attn[i, j] = s
            top = max(top, s)
        total = np.float32(0.0)
        for j in range(m):
            v = np.float32(math.exp(attn[i, j] - top))
            attn[i, j] = v
            total += v
        for j in range(m):
            attn[i, j] = attn[i, j] / total
    h = x
    layers = w_gcn.shape[0]
    for layer in range(layers):
        rows = 1 if layer == layers - 1 else m  # the readout needs the robot node of the last layer only
        nh = _matmul(_matmul(attn, h, rows), w_gcn[layer], rows)  # (A H) W_l
        for i in range(rows):
            for q in range(e):
                nh[i, q] = max(nh[i, q], np.float32(0.0)) + h[i, q]
        h = nh
    copy_into(out, h[0], e)


def _compile_encode(inlined: str):
    # _encode_row is not cached itself: it is compiled into this kernel's cache, keyed on mish_mlp's source
    @nb.njit(cache=True, parallel=True)
    def encode(robot, humans, mask, rw, rb, rs, rk, hw, hb, hs, hk, w_a, w_gcn, width, out):
        inlined  # noqa: B018  (keys the cache on mish_mlp's source, see mish_mlp.sources_digest)
        for r in nb.prange(robot.shape[0]):
            _encode_row(robot[r], humans[r], mask[r], rw, rb, rs, rk, hw, hb, hs, hk, w_a, w_gcn, width, out[r])
        return out

    return encode


_encode = _compile_encode(mish_mlp.sources_digest(mish_mlp))


def encode_rows(w: EncoderWeights, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(B, 5), (B, N, 4), (B, N) -> (B, E) float32 robot-node embeddings, each row on its own."""
    robot = np.ascontiguousarray(robot, dtype=np.float32)
    humans = np.ascontiguousarray(humans, dtype=np.float32)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    width = max(w.robot.width, w.human.width, w.w_a.shape[0])
    out = np.empty((robot.shape[0], w.w_a.shape[0]), np.float32)
    return _encode(robot, humans, mask, *w.robot, *w.human, w.w_a, w.w_gcn, width, out)


def _compile_mlp(inlined: str):
    @nb.njit(cache=True, parallel=True)
    def mlp(x, weights, biases, widths, kinds, width, out):
        inlined  # noqa: B018  (keys the cache on mish_mlp's source, see mish_mlp.sources_digest)
        for r in nb.prange(x.shape[0]):
            a = np.empty(width, np.float32)
            b = np.empty(width, np.float32)
            n = _mlp_into(x[r], x.shape[1], weights, biases, widths, kinds, a, b)
            copy_into(out[r], a, n)
        return out

    return mlp


_mlp = _compile_mlp(mish_mlp.sources_digest(mish_mlp))


def mlp_rows(w: MLPWeights, x: np.ndarray) -> np.ndarray:
    """(B, F_in) -> (B, F_out) float32, each row on its own."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    out = np.empty((x.shape[0], int(w.widths[-1])), np.float32)
    return _mlp(x, w.weights, w.biases, w.widths, w.kinds, max(w.width, x.shape[1]), out)


_PACKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def packed(module: nn.Module, pack):
    """`pack(module)`, rebuilt only when one of its parameters has changed in place since (torch bumps a
    tensor's version at every optimiser step and load_state_dict)."""
    key = tuple(p._version for p in module.parameters())
    cache = _PACKED.setdefault(module, {})
    hit = cache.get(pack)
    if hit is None or hit[0] != key:
        hit = cache[pack] = (key, pack(module))
    return hit[1]


def encoder_rows(enc: CrowdGNN, robot, humans, mask) -> np.ndarray:
    """`encode_rows` with `enc`'s weights (packed once per parameter version)."""
    return encode_rows(packed(enc, pack_encoder), robot, humans, mask)


def _pack_gaussian_head(actor) -> MLPWeights:
    head = (actor.mean_head, ACT_TANH if actor.cfg.tanh_mean else ACT_NONE)
    return pack_mlp([*sequential_layers(actor.body), head])


def gaussian_mean_rows(actor, robot, humans, mask) -> np.ndarray:
    """(B, A) float32 mean actions of a `colson.nets.gaussian.GaussianActor`, each row on its own."""
    return mlp_rows(packed(actor, _pack_gaussian_head), encoder_rows(actor.encoder, robot, humans, mask))


def _pack_critic_head(critic) -> MLPWeights:
    return pack_mlp(sequential_layers(critic.head))


def critic_rows(critic, robot, humans, mask, action: np.ndarray, repeats: int = 1) -> np.ndarray:
    """(B repeats,) Q(s, a) of a `colson.nets.critic.Critic`, row b repeats + j scoring state b's action
    action[b repeats + j]; each row on its own."""
    c = encoder_rows(critic.encoder, robot, humans, mask)
    if repeats != 1:
        c = np.repeat(c, repeats, axis=0)  # (B repeats, E)
    x = np.concatenate([c, np.asarray(action, np.float32)], axis=1)  # (B repeats, E + A)
    return mlp_rows(packed(critic, _pack_critic_head), x)[:, 0]


def _pack_condition(eps_net) -> MLPWeights:
    return pack_mlp([(eps_net.in_c, ACT_NONE)])


def condition_rows(actor, robot, humans, mask) -> np.ndarray:
    """(B, H0) float32 W_c c, the condition's part of a `DiffusionActor` noise network's first layer
    (`colson.nets.denoiser.NoiseNet`), each row on its own."""
    return mlp_rows(packed(actor.eps_net, _pack_condition), encoder_rows(actor.encoder, robot, humans, mask))
