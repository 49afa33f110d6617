"""The guided reverse chain as one compiled loop (numba), for one-robot latency.

The torch sampler (`colson.nets.schedule.sample`) back-propagates through the noise network with autograd at
each of the T steps: about 83 ms per action for one robot (benchmarks/guidance_latency.py), a third of the
0.25 s control period, nearly all of it op dispatch. Here the same steps run per row in one call, with the
backward pass through the network and the costs' gradients written out (x the iterate, k its chain position,
s0 = sqrt(abar_k), s1 = sqrt(1 - abar_k)):

    forward   p_0 = rows[k] + x W_x,  p_l = b_l + mish(p_{l-1}) W_l,  eps = mish(p_L) W_out + b_out
    (S1)      x0 = (x - s1 eps) / s0
    cost      g = sum_j w_j dJ_j/dx0                                      (closed forms below)
    backward  d_L = (W_out g) * mish'(p_L),  d_{l-1} = (W_l d_l) * mish'(p_{l-1}),  J_eps^T g = W_x d_0
    (S2)      x0 <- clip(x0, -1, 1) - sigma^g_k (g - s1 J_eps^T g) / s0  (the full derivative d x0 / d x;
                                                                       x0 left as it is where the shift is 0)
    (S3, S4)  x <- clip(coef_x0 x0 + coef_xk x + sigma_k z, -1, 1)

Cost gradients, with v = action_to_velocity(x0) (Eq. (0) of `colson.guidance.costs`) and u = v_pref x0:

    dv/dx0 = v_pref I if |u| <= v_pref, else v_pref^2 (I - u u^T / |u|^2) / |u|
    J_c:  dJ/dv = -2 dt (off - dt v),  off = p^i_{t-1} - p^r_t
    J_w:  a = v_before - dt v, c and xi of Eqs. (2)-(3), dc/da = v_before / den - (v_before . a) |v_before| a
          / (|a| den^2), den = |v_before| |a| + eps;
          dJ/da = -(|xi| + 1) dc/da - c sign(xi) a / |a|     (c <= 0)
                  exp(-xi^2) (dc/da - 2 c xi a / |a|)         (c > 0, approaching)
                  0                                          (moving away);   dJ/dv = -dt dJ/da

Each row is computed on its own, so a case's actions are the same bits whatever its batch or worker: a
one-robot ROS 2 node and a 500-case evaluation play a case alike. (Its network condition comes from the
row-exact encoder, `colson.nets.compiled`; the torch sampler's own chain still rounds differently between batch
sizes.) Network arithmetic is float32 like torch's, the costs and the backward pass
float64; actions equal the torch sampler's to float32 rounding (tests/guidance/test_kernel.py holds it as the
oracle), which guided rollouts amplify into other episodes (docs/DESIGN.md, "Guided sampler"). It is the default
(`GuidedDiffusionRobot(sampler="compiled")`, `colson eval --guided-sampler`): 45x the torch sampler's speed for
one robot, 1.1x at 256 rows.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import torch

from colson.guidance.costs import WALL_EPS, WALL_TERM
from colson.nets.schedule import sample


@nb.njit(cache=True, inline="always")
def _mish_keep(v):
    """(mish(v), e), e = exp(max(v, -20)) kept for `_mish_grad_from` (1.0 where v > 20, where neither uses it).
    The operations of the unguided kernel's mish (`colson.nets.chain_kernel`): x p / (p + 2), p = e (e + 2)."""
    if v > 20.0:
        return v, 1.0
    e = math.exp(max(v, -20.0))
    p = e * (e + 2.0)
    return v * p / (p + 2.0), e


@nb.njit(cache=True, inline="always")
def _mish_grad_from(v, e):
    """d mish / dv = p / (p + 2) + v 4 e (e + 1) / (p + 2)^2 from the exp that `_mish_keep` kept (1 above 20)."""
    if v > 20.0:
        return 1.0
    p = e * (e + 2.0)
    return p / (p + 2.0) + v * 4.0 * e * (e + 1.0) / ((p + 2.0) * (p + 2.0))


@nb.njit(cache=True, inline="always")
def _velocity(x0a, x0b, v_pref):
    """v = action_to_velocity(x0) and the symmetric dv/dx0 as (va, vb, j00, j01, j11)."""
    ua, ub = v_pref * x0a, v_pref * x0b
    n = math.sqrt(ua * ua + ub * ub)
    if n <= v_pref:
        return ua, ub, v_pref, 0.0, v_pref
    s = v_pref / n
    ea, eb = ua / n, ub / n
    f = v_pref * s
    return ua * s, ub * s, f * (1.0 - ea * ea), -f * ea * eb, f * (1.0 - eb * eb)


@nb.njit(cache=True, inline="always")
def _wall_grad_v(wa, wb, va, vb, radius, dt):
    """dJ_w/dv at velocity v for v_before = (wa, wb); see the module docstring."""
    aa, ab = wa - dt * va, wb - dt * vb
    n_b = math.sqrt(wa * wa + wb * wb)
    n_a = math.sqrt(aa * aa + ab * ab)
    dot = wa * aa + wb * ab
    den = n_b * n_a + WALL_EPS
    c = dot / den
    xi = n_a - radius
    ua, ub = (aa / n_a, ab / n_a) if n_a > 0.0 else (0.0, 0.0)  # d|a|/da; zero at 0, like vector_norm
    dca = wa / den - dot * n_b * ua / (den * den)
    dcb = wb / den - dot * n_b * ub / (den * den)
    if c <= 0.0:
        sgn = 1.0 if xi > 0.0 else (-1.0 if xi < 0.0 else 0.0)
        ga = -(abs(xi) + 1.0) * dca - c * sgn * ua
        gb = -(abs(xi) + 1.0) * dcb - c * sgn * ub
    elif wa * va + wb * vb >= 0.0:
        e = math.exp(-xi * xi)
        ga = e * (dca - 2.0 * c * xi * ua)
        gb = e * (dcb - 2.0 * c * xi * ub)
    else:
        return 0.0, 0.0
    return -dt * ga, -dt * gb


@nb.njit(cache=True)
def _run(x, rows, w_x, weights, weights_t, biases, w_out, b_out, s0, s1, sig_g, coef_x0, coef_xk, z, steps,
         kinds, term_w, vecs, masks, radius, dts, v_prefs):
    """x (B, 2) x_K, updated in place; rows (K, B, H0); weights (H_in, H_out) and weights_t, their transposes;
    z (K, B, 2) scaled noise in execution order; steps (K,); per term t: kinds[t], term_w[t], vecs (T, B, 2),
    masks (T, B), radius, dts, v_prefs (T,)."""
    n_rows = x.shape[0]
    n_hidden = len(weights)
    width = w_x.shape[1]
    for w in weights:
        width = max(width, w.shape[1])
    pre = np.empty((n_hidden + 1, width), np.float32)  # pre-activations p_l, kept for the backward pass
    ex = np.empty((n_hidden + 1, width), np.float64)  # and their exps
    sizes = np.empty(n_hidden + 1, np.int64)
    h = np.empty(width, np.float32)
    acc = np.empty(width, np.float32)
    d = np.empty(width, np.float64)
    d_in = np.empty(width, np.float64)
    for r in range(steps.shape[0]):
        j = steps[r]
        for b in range(n_rows):
            n = w_x.shape[1]
            for o in range(n):
                p = rows[j, b, o] + x[b, 0] * w_x[0, o] + x[b, 1] * w_x[1, o]
                pre[0, o] = p
                h[o], ex[0, o] = _mish_keep(p)
            sizes[0] = n
            for layer in range(n_hidden):
                w = weights[layer]
                n_out = w.shape[1]
                acc[:n_out] = biases[layer]
                for i in range(n):
                    hi = h[i]
                    for o in range(n_out):
                        acc[o] += hi * w[i, o]
                for o in range(n_out):
                    pre[layer + 1, o] = acc[o]
                    h[o], ex[layer + 1, o] = _mish_keep(acc[o])
                n = n_out
                sizes[layer + 1] = n
            e0, e1 = b_out[0], b_out[1]
            for k in range(n):
                e0 += h[k] * w_out[k, 0]
                e1 += h[k] * w_out[k, 1]
            x0a = (x[b, 0] - s1[j] * e0) / s0[j]  # (S1)
            x0b = (x[b, 1] - s1[j] * e1) / s0[j]
            ga, gb = 0.0, 0.0  # sum_t w_t dJ_t/dx0
            for t in range(kinds.shape[0]):
                if not masks[t, b]:
                    continue
                va, vb, j00, j01, j11 = _velocity(x0a, x0b, v_prefs[t])
                if kinds[t] == WALL_TERM:
                    gva, gvb = _wall_grad_v(vecs[t, b, 0], vecs[t, b, 1], va, vb, radius[t], dts[t])
                else:
                    ra, rb = vecs[t, b, 0] - dts[t] * va, vecs[t, b, 1] - dts[t] * vb
                    gva, gvb = -2.0 * dts[t] * ra, -2.0 * dts[t] * rb
                ga += term_w[t] * (j00 * gva + j01 * gvb)
                gb += term_w[t] * (j01 * gva + j11 * gvb)
            if ga != 0.0 or gb != 0.0:  # a zero cost gradient has a zero backward pass: skip it (moving away,
                # no wall or target) and leave x0 unclipped, as the unguided step has it
                for k in range(n):  # backward: d_L
                    mg = _mish_grad_from(pre[n_hidden, k], ex[n_hidden, k])
                    d[k] = (w_out[k, 0] * ga + w_out[k, 1] * gb) * mg
                for layer in range(n_hidden - 1, -1, -1):
                    # d_in = W d, each d_in[i] summed over o in order; o outermost so that the n_in sums advance
                    # side by side (contiguous in W^T) instead of one long dependent chain each.
                    wt = weights_t[layer]
                    n_in, n_out = sizes[layer], sizes[layer + 1]
                    d_in[:n_in] = 0.0
                    for o in range(n_out):
                        do = d[o]
                        for i in range(n_in):
                            d_in[i] += wt[o, i] * do
                    for i in range(n_in):
                        d[i] = d_in[i] * _mish_grad_from(pre[layer, i], ex[layer, i])
                jt0, jt1 = 0.0, 0.0  # J_eps^T g
                for k in range(sizes[0]):
                    jt0 += w_x[0, k] * d[k]
                    jt1 += w_x[1, k] * d[k]
                sa = sig_g[j] * (ga - s1[j] * jt0) / s0[j]  # (S2), on the box-clipped x0 where guidance acts
                sb = sig_g[j] * (gb - s1[j] * jt1) / s0[j]
                if sa != 0.0 or sb != 0.0:
                    x0a = min(max(x0a, -1.0), 1.0) - sa
                    x0b = min(max(x0b, -1.0), 1.0) - sb
            ma = coef_x0[j] * x0a + coef_xk[j] * x[b, 0] + z[r, b, 0]  # (S3) + (S4)
            mb = coef_x0[j] * x0b + coef_xk[j] * x[b, 1] + z[r, b, 1]
            x[b, 0] = min(max(ma, -1.0), 1.0)
            x[b, 1] = min(max(mb, -1.0), 1.0)
    return x


def guided_chain(eps_fn, schedule, shape, *, noise=None, generator=None, guidance=None, noise_scale: float = 1.0,
                 return_x0_hats: bool = False, dtype: torch.dtype = torch.float32, on_guided_step=None,
                 live_rows: int | None = None):
    """`colson.nets.schedule.sample` with the guided steps compiled; the same arguments and result.

    Unguided calls (no terms) go to `sample` itself. eps_fn must be a `colson.nets.denoiser.BoundNoiseNet` and
    every term a cost of `colson.guidance.costs` (they carry `kernel_term`); per-step diagnostics
    (return_x0_hats, on_guided_step) are the torch sampler's only. live_rows: sample only the first rows; the
    others are padding of the caller's (see `colson.guidance.rollout`) and come back NaN.
    """
    if not guidance:
        return sample(eps_fn, schedule, shape, noise=noise, generator=generator, noise_scale=noise_scale,
                      return_x0_hats=return_x0_hats, dtype=dtype, on_guided_step=on_guided_step)
    if return_x0_hats or on_guided_step is not None:
        raise ValueError("the compiled guided chain has no per-step diagnostics; use colson.nets.schedule.sample")
    if not hasattr(eps_fn, "kernel_weights"):
        raise ValueError("the compiled guided chain needs the noise network's weights (a BoundNoiseNet, from "
                         "NoiseNet.bind); use colson.nets.schedule.sample for other eps functions")
    if shape[1] != 2:
        raise ValueError(f"the compiled guided chain takes 2-D actions; got action_dim {shape[1]}")
    if any(not hasattr(fn, "kernel_term") for fn, _ in guidance):
        raise ValueError("the compiled guided chain takes only colson.guidance.costs terms (wall_cost, "
                         "companion_cost); use colson.nets.schedule.sample for other costs")
    num = schedule.num_steps
    live = shape[0] if live_rows is None else int(live_rows)
    if not 0 <= live <= shape[0]:
        raise ValueError(f"live_rows must be in 0..{shape[0]}; got {live_rows}")
    if noise is None:
        noise = torch.randn((num + 1, *shape), generator=generator, dtype=dtype)
    elif noise.shape != (num + 1, *shape):
        raise ValueError(f"noise must have shape {(num + 1, *shape)}; got {tuple(noise.shape)}")
    steps = torch.arange(num - 1, -1, -1)
    scaled = noise[1:] * (schedule.sigmas[steps] * noise_scale).view(num, 1, 1).to(noise.dtype)  # (K, B, 2)
    abar = schedule.alphas_bar.to(torch.float64)
    kinds, vecs, masks, radius, dts, v_prefs = zip(*(fn.kernel_term for fn, _ in guidance))
    weights = [w for _, w in guidance]
    net = eps_fn.kernel_weights()
    f32 = lambda t: np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)  # noqa: E731
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    out = np.full(shape, np.nan, np.float32)
    out[:live] = _run(f32(noise[0, :live]).copy(), f32(eps_fn.bias[:, :live]), net.w_x, net.weights, net.weights_t,
                      net.biases, net.w_out, net.b_out, f64(abar.sqrt()), f64((1.0 - abar).sqrt()),
                      f64(schedule.guidance_sigmas), f64(schedule.coef_x0), f64(schedule.coef_xk),
                      f32(scaled[:, :live]), np.ascontiguousarray(steps.numpy()), np.asarray(kinds, np.int64),
                      f64(weights), f64(np.stack(vecs)[:, :live]), np.ascontiguousarray(np.stack(masks)[:, :live]),
                      f64(radius), f64(dts), f64(v_prefs))
    return torch.from_numpy(out).to(dtype)
