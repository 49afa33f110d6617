"""The guided reverse chain as one compiled loop (numba), for one-robot latency.

The torch sampler (`colson.nets.schedule.sample`) back-propagates through the noise network with autograd at
each of the T steps: about 83 ms per action for one robot (benchmarks/guidance_latency.py), a third of the
0.25 s control period, nearly all of it op dispatch. Here the same steps run per row in one call, with the
backward pass through the network and the costs' gradients written out (x the iterate, k its chain position,
s0 = sqrt(abar_k), s1 = sqrt(1 - abar_k)):

    forward   eps = eps_theta(x, k), keeping its pre-activations       (`colson.nets.mish_mlp.forward`)
    (S1)      x0 = (x - s1 eps) / s0
    cost      g = sum_j w_j dJ_j/dx0 = sum_j w_j (dv/dx0)^T dJ_j/dv       (dJ_j/dv: `Cost.grad_v` of COSTS)
    backward  J_eps^T g, J_eps = d eps / d x                             (`colson.nets.mish_mlp.vjp`)
    (S2)      x0 <- clip(x0, -1, 1) - sigma^g_k (g - s1 J_eps^T g) / s0  (the full derivative d x0 / d x;
                                                                       x0 left as it is where the shift is 0)
    (S3, S4)  x <- clip(coef_x0 x0 + coef_xk x + sigma_k z, -1, 1)

with v the term's `costs.ActionMap` of x0. Holonomic, v = action_to_velocity(x0) (Eq. (0) of
`colson.guidance.costs`), u = v_pref x0:

    dv/dx0 = v_pref I if |u| <= v_pref, else v_pref^2 (I - u u^T / |u|^2) / |u|     (disc)
    dv/dx0 = v_pref diag(c_0, c_1), v = clip(u, -v_pref, v_pref)                     (box, SimParams.holonomic_limit)

Unicycle, Eq. (0u): v = s (cos phi, sin phi), s = v_pref (a_0 + 1) / 2, phi = theta + rho a_1, a = clip(x0, -1, 1),
c_i = 1 where -1 <= x0_i <= 1 and 0 outside (the clip's derivative, as torch.clamp's):

    dv/dx0 = [[ c_0 v_pref cos(phi) / 2,  -c_1 rho s sin(phi) ],
              [ c_0 v_pref sin(phi) / 2,   c_1 rho s cos(phi) ]]      (not symmetric; g = (dv/dx0)^T dJ/dv)

Each cost's gradient comes from the registry (`colson.guidance.costs.COSTS`): the kernel dispatches on the
term's position in it, and refuses a kind it does not hold. Its cache is keyed on the sources of
`colson.nets.mish_mlp` and `colson.guidance.costs`, whose functions it inlines, so a new or edited cost
recompiles it.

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

from colson.guidance import costs
from colson.guidance.costs import COSTS
from colson.nets import mish_mlp
from colson.nets.mish_mlp import forward, output, scratch, vjp
from colson.nets.schedule import sample


@nb.njit(cache=True, inline="always")
def _velocity(x0a, x0b, v_pref, rotation, heading):
    """v of x0 and dv/dx0 as (va, vb, j00, j01, j10, j11), j_ij = dv_i/dx0_j: Eq. (0) (holonomic) where rotation
    is NaN (the disc) or +inf (the box), else Eq. (0u) with rho = rotation and theta = heading."""
    if rotation == math.inf:  # the box: each component clipped, as torch.clamp (its derivative 1 on the bounds)
        ua, ub = v_pref * x0a, v_pref * x0b
        ca = v_pref if -v_pref <= ua <= v_pref else 0.0
        cb = v_pref if -v_pref <= ub <= v_pref else 0.0
        return min(max(ua, -v_pref), v_pref), min(max(ub, -v_pref), v_pref), ca, 0.0, 0.0, cb
    if rotation != rotation:  # NaN: holonomic, j symmetric
        ua, ub = v_pref * x0a, v_pref * x0b
        n = math.sqrt(ua * ua + ub * ub)
        if n <= v_pref:
            return ua, ub, v_pref, 0.0, 0.0, v_pref
        s = v_pref / n
        ea, eb = ua / n, ub / n
        f = v_pref * s
        j01 = -f * ea * eb
        return ua * s, ub * s, f * (1.0 - ea * ea), j01, j01, f * (1.0 - eb * eb)
    a0, a1 = min(max(x0a, -1.0), 1.0), min(max(x0b, -1.0), 1.0)
    speed = v_pref * (a0 + 1.0) / 2.0
    phi = heading + rotation * a1
    cos, sin = math.cos(phi), math.sin(phi)
    c0 = 0.5 * v_pref if -1.0 <= x0a <= 1.0 else 0.0
    c1 = rotation * speed if -1.0 <= x0b <= 1.0 else 0.0
    return speed * cos, speed * sin, c0 * cos, -c1 * sin, c0 * sin, c1 * cos


def _dispatch(grads, first: int = 0):
    """dJ/dv of cost number `kind` (COSTS order) as nested compiled branches over the registry's gradients; a
    kind past the last one raises (`guided_chain` refuses it first, naming the allowed costs)."""
    grad = grads[0]
    rest = _dispatch(grads[1:], first + 1) if len(grads) > 1 else None
    if rest is None:
        @nb.njit(inline="always")
        def last(kind, data, consts, va, vb):
            if kind != first:
                raise ValueError("unknown guidance cost kind")
            return grad(data, consts, va, vb)

        return last

    @nb.njit(inline="always")
    def pick(kind, data, consts, va, vb):
        if kind == first:
            return grad(data, consts, va, vb)
        return rest(kind, data, consts, va, vb)

    return pick


_cost_grad_v = _dispatch(tuple(cost.grad_v for cost in COSTS.values()))


@nb.njit(inline="always")
def _guidance_grad(b, x0a, x0b, kinds, term_w, data, masks, consts, v_prefs, rotations, headings):
    """g = sum_t w_t dJ_t/dx0 of row b at x0, its rows without a term's input left out."""
    ga, gb = 0.0, 0.0
    for t in range(kinds.shape[0]):
        if not masks[t, b]:
            continue
        va, vb, j00, j01, j10, j11 = _velocity(x0a, x0b, v_prefs[t], rotations[t], headings[t, b])
        gva, gvb = _cost_grad_v(kinds[t], data[t, b], consts[t], va, vb)
        ga += term_w[t] * (j00 * gva + j10 * gvb)  # (dv/dx0)^T dJ/dv
        gb += term_w[t] * (j01 * gva + j11 * gvb)
    return ga, gb


def _compile(inlined: str):
    @nb.njit(cache=True)
    def run(x, rows, w_x, weights, weights_t, biases, widths, w_out, b_out, s0, s1, sig_g, coef_x0, coef_xk, z,
            steps, kinds, term_w, data, masks, consts, v_prefs, rotations, headings):
        """x (B, 2) x_K, updated in place; rows (K, B, H0); weights, weights_t, biases and widths the hidden
        layers (`colson.nets.mish_mlp.MishMLPWeights`); z (K, B, 2) scaled noise in execution order; steps (K,);
        per term t: kinds[t] (its place in COSTS), term_w[t], data (T, B, D), masks (T, B), consts (T, P),
        v_prefs (T,), rotations (T,) (NaN: holonomic), headings (T, B)."""
        inlined  # noqa: B018  (keys the cache on the inlined files' sources, see mish_mlp.sources_digest)
        pre, ex, sizes, h, acc, d, d_in = scratch(w_x, weights)
        g = np.empty(2, np.float64)
        jt = np.empty(2, np.float64)
        for r in range(steps.shape[0]):
            j = steps[r]
            for b in range(x.shape[0]):
                n = forward(x[b], rows[j, b], w_x, weights, biases, widths, pre, ex, sizes, h, acc, True)
                e0 = output(h, n, w_out, 0, b_out[0])
                e1 = output(h, n, w_out, 1, b_out[1])
                x0a = (x[b, 0] - s1[j] * e0) / s0[j]  # (S1)
                x0b = (x[b, 1] - s1[j] * e1) / s0[j]
                ga, gb = _guidance_grad(b, x0a, x0b, kinds, term_w, data, masks, consts, v_prefs, rotations,
                                        headings)
                if ga != 0.0 or gb != 0.0:  # a zero cost gradient has a zero backward pass: skip it (moving
                    # away, no wall or target) and leave x0 unclipped, as the unguided step has it
                    g[0], g[1] = ga, gb
                    vjp(g, w_out, w_x, weights_t, pre, ex, sizes, d, d_in, jt)  # J_eps^T g
                    sa = sig_g[j] * (ga - s1[j] * jt[0]) / s0[j]  # (S2), on the box-clipped x0 where it acts
                    sb = sig_g[j] * (gb - s1[j] * jt[1]) / s0[j]
                    if sa != 0.0 or sb != 0.0:
                        x0a = min(max(x0a, -1.0), 1.0) - sa
                        x0b = min(max(x0b, -1.0), 1.0) - sb
                ma = coef_x0[j] * x0a + coef_xk[j] * x[b, 0] + z[r, b, 0]  # (S3) + (S4)
                mb = coef_x0[j] * x0b + coef_xk[j] * x[b, 1] + z[r, b, 1]
                x[b, 0] = min(max(ma, -1.0), 1.0)
                x[b, 1] = min(max(mb, -1.0), 1.0)
        return x

    @nb.njit(cache=True)
    def grads(x0, kinds, term_w, data, masks, consts, v_prefs, rotations, headings, out):
        """out (B, 2) = the cost gradient `run` shifts by, at x0 (B, 2), for `cost_gradient`."""
        inlined  # noqa: B018
        for b in range(x0.shape[0]):
            out[b, 0], out[b, 1] = _guidance_grad(b, x0[b, 0], x0[b, 1], kinds, term_w, data, masks, consts,
                                                  v_prefs, rotations, headings)
        return out

    return run, grads


_run, _grads = _compile(mish_mlp.sources_digest(mish_mlp, costs))


def _terms(guidance, live: int) -> tuple:
    """The kernels' per-term arrays (kinds, weights, data, masks, consts, v_prefs, rotations, headings) of the
    first `live` rows; a holonomic term's rotation is NaN on the disc, +inf on the box (`_velocity`)."""
    names = tuple(COSTS)
    terms = []
    for fn, _ in guidance:
        term = getattr(fn, "kernel_term", None)
        if term is None:
            raise ValueError("the compiled guided chain takes only the costs of colson.guidance.COSTS (their "
                             "cost_fn carries kernel_term); use colson.nets.schedule.sample for other costs")
        if term.name not in COSTS:
            raise ValueError(f"compiled guided chain: unknown guidance cost kind {term.name!r} (kernel_term.name); "
                             f"allowed: {', '.join(names)}")
        terms.append(term)
    width = max(t.data.shape[1] for t in terms)
    n_consts = max(len(t.consts) for t in terms)
    data = np.zeros((len(terms), live, width), np.float64)  # (T, B, D), padded with zeros
    consts = np.zeros((len(terms), n_consts), np.float64)  # (T, P)
    headings = np.zeros((len(terms), live), np.float64)  # (T, B), read by unicycle terms only
    for i, t in enumerate(terms):
        data[i, :, :t.data.shape[1]] = t.data[:live]
        consts[i, :len(t.consts)] = t.consts
        if t.action.unicycle:
            headings[i] = t.action.heading[:live]
    return (np.array([names.index(t.name) for t in terms], np.int64),
            np.ascontiguousarray([w for _, w in guidance], dtype=np.float64), data,
            np.ascontiguousarray(np.stack([t.mask for t in terms])[:, :live]), consts,
            np.array([t.action.v_pref for t in terms], np.float64),
            np.array([t.action.max_rotation if t.action.unicycle else np.inf if t.action.box else np.nan
                      for t in terms], np.float64), headings)


def cost_gradient(guidance, x0) -> np.ndarray:
    """(B, 2) float64 sum_j w_j dJ_j/dx0 at clean actions x0 (B, 2), as the compiled chain computes it (its rows
    without a term's input get none of it): the compiled gradients' check against autograd."""
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    if not guidance:
        return np.zeros_like(x0)
    return _grads(x0, *_terms(guidance, x0.shape[0]), np.zeros_like(x0))


def guided_chain(eps_fn, schedule, shape, *, noise=None, generator=None, guidance=None, noise_scale: float = 1.0,
                 return_x0_hats: bool = False, dtype: torch.dtype = torch.float32, on_guided_step=None,
                 live_rows: int | None = None):
    """`colson.nets.schedule.sample` with the guided steps compiled; the same arguments and result.

    Unguided calls (no terms) go to `sample` itself. eps_fn must be a `colson.nets.denoiser.BoundNoiseNet` and
    every term a cost of COSTS (its cost_fn carries `kernel_term`; another kind is refused); per-step diagnostics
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
    num = schedule.num_steps
    live = shape[0] if live_rows is None else int(live_rows)
    if not 0 <= live <= shape[0]:
        raise ValueError(f"live_rows must be in 0..{shape[0]}; got {live_rows}")
    terms = _terms(guidance, live)
    if noise is None:
        noise = torch.randn((num + 1, *shape), generator=generator, dtype=dtype)
    elif noise.shape != (num + 1, *shape):
        raise ValueError(f"noise must have shape {(num + 1, *shape)}; got {tuple(noise.shape)}")
    steps = torch.arange(num - 1, -1, -1)
    scaled = noise[1:] * (schedule.sigmas[steps] * noise_scale).view(num, 1, 1).to(noise.dtype)  # (K, B, 2)
    abar = schedule.alphas_bar.to(torch.float64)
    net = eps_fn.kernel_weights()
    f32 = lambda t: np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)  # noqa: E731
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    out = np.full(shape, np.nan, np.float32)
    out[:live] = _run(f32(noise[0, :live]).copy(), f32(eps_fn.bias[:, :live]), net.w_x, net.weights, net.weights_t,
                      net.biases, net.widths, net.w_out, net.b_out, f64(abar.sqrt()), f64((1.0 - abar).sqrt()),
                      f64(schedule.guidance_sigmas), f64(schedule.coef_x0), f64(schedule.coef_xk),
                      f32(scaled[:, :live]), np.ascontiguousarray(steps.numpy()), *terms)
    return torch.from_numpy(out).to(dtype)
