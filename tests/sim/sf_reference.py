"""Slow, obvious numpy twin of `colson.sim.social_force.sf_velocities`, the test oracle.

Written as plainly as possible: whole (n, n) arrays of relative
positions, three potential evaluations, the forward difference, the field-of-view weight, a sum over b in index
order, the Euler step and the cap. This form is bit-identical to the `socialforce` 0.1.0 package.
It adds the kernel's two documented guards (e = 0 at the goal, no cap at zero speed) and its wall term, written
independently here, vectorised over agents and segments.
"""

from __future__ import annotations

import math

import numpy as np


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1])


def reference_velocities(P, V, G, *, tau=0.5, u0=1.0, v0=10.0, sigma=0.3, speed_cap_factor=1.3, fov_deg=200.0,
                         out_of_view_weight=0.5, h=1e-3, wall_u0=10.0, wall_range=0.2, dt=0.25, segments=None):
    """New (n, 2) velocities of all rows of the (n, 2) arrays P, V, G."""
    P, V, G = (np.asarray(x, dtype=np.float64) for x in (P, V, G))
    n = P.shape[0]
    diag = np.eye(n, dtype=bool)
    to_goal = G - P
    dist = _norm(to_goal)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(dist[:, None] > 0, to_goal / dist[:, None], 0.0)  # (n, 2)
    L = dt * _norm(V)  # (n,)
    D = L[:, None] * e  # (n, 2)

    def pot(R):  # R (n, n, 2): R[a, b] = r_a - r_b
        Q = R - D[None, :, :]
        rad = (_norm(R) + _norm(Q)) ** 2 - (L ** 2)[None, :]
        rad[diag] = 0
        return v0 * np.exp(-(0.5 * np.sqrt(rad)) / sigma)

    R = P[:, None, :] - P[None, :, :]  # (n, n, 2)
    base = pot(R)
    Gx = (pot(R + np.array([h, 0.0])) - base) / h
    Gy = (pot(R + np.array([0.0, h])) - base) / h
    Gx[diag] = 0
    Gy[diag] = 0
    cos_half_fov = math.cos(fov_deg / 2 / 180 * math.pi)
    w = np.where(e[:, None, 0] * Gx + e[:, None, 1] * Gy > np.sqrt(Gx * Gx + Gy * Gy) * cos_half_fov,
                 1.0, out_of_view_weight)
    w[diag] = 0
    pair = np.zeros((n, 2))
    for b in range(n):
        pair = pair + w[:, b, None] * -np.stack([Gx[:, b], Gy[:, b]], axis=-1)
    F = (1.0 / tau) * (u0 * e - V) + pair

    if segments is not None and len(segments):
        S = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        A, B = S[:, 0], S[:, 1]  # (S, 2)
        U = B - A
        len2 = np.sum(U * U, axis=-1)  # (S,)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(len2 > 0, np.sum((P[:, None] - A[None]) * U[None], axis=-1) / len2, 0.0)  # (n, S)
        t = np.clip(t, 0.0, 1.0)
        closest = A[None] + t[..., None] * U[None]  # (n, S, 2)
        off = P[:, None] - closest
        d = _norm(off)  # (n, S)
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(d > 0, wall_u0 * np.exp(-d / wall_range) / (wall_range * d), 0.0)
        # Like the package's boundary term: the segment forces are summed first, then added to F.
        wall = np.zeros((n, 2))
        for s in range(S.shape[0]):
            wall = wall + k[:, s, None] * off[:, s]
        F = F + wall

    W = V + dt * F
    nw = _norm(W)
    with np.errstate(divide="ignore"):
        scale = np.minimum(1.0, speed_cap_factor * u0 / nw)
    return W * scale[:, None]
