"""Social-force pedestrians (Helbing & Molnar 1995) as the paper's Table II runs them, plus wall repulsion.

Helbing, D. and Molnar, P. (1995), "Social force model for pedestrian dynamics", Phys. Rev. E 51, 4282. The
variant here is the one behind COLSON's Table II: RGL's `CentralizedSocialForce` on the `socialforce` 0.1.0
package (ChanganVR/socialforce), reproduced case by case (tests/sim/test_reproduction.py); the numbers in
brackets name the steps of that model. For agent a, with
the state at the start of the step (a Jacobi update) and dt = 0.25 s:

1. e_a = (g_a - r_a) / |g_a - r_a|                                   desired direction (3.1)
2. F0_a = (1/tau) (u0 e_a - v_a), tau = 0.5 s, u0 = 1 m/s            relaxation (3.2)
3. L_b = dt |v_b|, q = r_ab - L_b e_b,
   b(r_ab) = 0.5 sqrt((|r_ab| + |q|)^2 - L_b^2),
   V_ab = v0 exp(-b / sigma), v0 = 10, sigma = 0.3 m                 elliptical potential (3.3)
4. G_ab = forward difference of V_ab in r_ab, h = 1e-3 m; f_ab = -G  pair force (3.4)
5. w_ab = 1 if e_a . G_ab > |G_ab| cos(100 deg), else 0.5            field of view, 2 phi = 200 deg (3.5)
6. F_a = F0_a + sum_b w_ab f_ab (b in index order) [+ wall force]    total force (3.7)
7. v_a' = w * min(1, 1.3 u0 / |w|), w = v_a + dt F_a                 Euler step and speed cap (3.7)

The caller moves the agents (r_a' = r_a + v_a' dt). Norms are sqrt(x*x + y*y) and every expression keeps the
package's operation order, so the only difference from the package is the 1-ulp spread between libm's exp and
numpy's (section 7), which the finite difference amplifies to under 1e-9 m per 5-human episode.

The wall term is our extension for the corridor scenario; RGL never passes a boundary (3.6).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from colson.sim.state import SocialForceParams


class SocialForceConstants(NamedTuple):
    """The model's constants as `sf_velocities` reads them, built once by `sf_constants`."""

    tau: float
    """Relaxation time (s)."""
    u0: float
    """Desired speed (m/s), the same for every agent."""
    v0: float
    """Pedestrian potential strength (m^2/s^2)."""
    sigma: float
    """Pedestrian potential range (m)."""
    speed_cap: float
    """Speed limit (m/s), speed_cap_factor * u0."""
    cos_half_fov: float
    """cos of half the field of view (cos(100 deg) for 200 deg)."""
    out_of_view_weight: float
    """Weight of a pair force from outside the field of view."""
    h: float
    """Forward-difference step (m) on the relative position."""
    wall_u0: float
    """Wall potential strength (m^2/s^2)."""
    wall_range: float
    """Wall potential range (m)."""
    dt: float
    """Time step (s), also the horizon of b's projected step."""


@numba.njit(cache=True)
def _desired_direction(pos, goal, i):
    """Unit vector from agent i to its goal; (0, 0) at the goal instead of the package's 0/0 = NaN."""
    dx = goal[i, 0] - pos[i, 0]
    dy = goal[i, 1] - pos[i, 1]
    norm = math.sqrt(dx * dx + dy * dy)
    if norm == 0.0:
        return 0.0, 0.0
    return dx / norm, dy / norm


@numba.njit(cache=True)
def _pair_potential(rx, ry, dbx, dby, lb2, v0, sigma):
    """V_ab at relative position (rx, ry), b's projected step (dbx, dby) and its squared length lb2 (3.3)."""
    qx = rx - dbx
    qy = ry - dby
    s = math.sqrt(rx * rx + ry * ry) + math.sqrt(qx * qx + qy * qy)
    rad = s * s - lb2
    # Only rounding makes this negative (a exactly on b's projected step); the package would return NaN.
    if rad < 0.0:
        rad = 0.0
    return v0 * math.exp(-(0.5 * math.sqrt(rad)) / sigma)


@numba.njit(cache=True)
def _wall_force(px, py, segments, wall_u0, wall_range):
    """Repulsion -grad U of U = wall_u0 exp(-d / wall_range), d the distance to each segment's closest point."""
    fx = 0.0
    fy = 0.0
    for s in range(segments.shape[0]):
        ax = segments[s, 0, 0]
        ay = segments[s, 0, 1]
        ux = segments[s, 1, 0] - ax
        uy = segments[s, 1, 1] - ay
        len2 = ux * ux + uy * uy
        t = 0.0
        if len2 > 0.0:
            t = ((px - ax) * ux + (py - ay) * uy) / len2
            t = min(1.0, max(0.0, t))
        dx = px - (ax + t * ux)
        dy = py - (ay + t * uy)
        d = math.sqrt(dx * dx + dy * dy)
        # grad d = (r - c) / d wherever d > 0 (the closest point's own motion drops out); on the wall the
        # direction is undefined and the segment pushes nothing.
        if d > 0.0:
            k = wall_u0 * math.exp(-d / wall_range) / (wall_range * d)
            fx += k * dx
            fy += k * dy
    return fx, fy


@numba.njit(cache=True)
def sf_velocities(pos, vel, goal, n, segments, sf, out):
    """New velocities of the first n agents after one social-force step (module docstring, steps 1-7).

    Callable from other njit kernels: the crowd simulator calls it once per environment with the humans first
    and the robot appended last when it is visible, then discards the robot's row (as RGL's CentralizedSocialForce
    does). It allocates nothing and reads only the step's initial state, so `out` must not alias `pos`, `vel` or `goal`.

    Two guards leave the reference path untouched. An agent exactly at its goal gets e = 0 rather than NaN
    (NaN would spread to every agent through the ellipse and the field of view), so it relaxes to rest and
    still shapes the others' potentials as a circular one. A zero pre-cap velocity returns 0, as the
    package's min(1, inf) does.

    Walls replace the sampled-boundary closest point of the package's `PedSpacePotential` (the nearest
    *sample point* of each boundary polyline) with the closest point of each segment, its
    projection clamped to the ends, so the push does not depend on how densely a wall is sampled. The force
    carries no field-of-view weight; the segments' forces are summed in order, then added to F after the
    pair sum, where the package adds its boundary term. It is the analytic gradient, not the pair term's
    forward difference: no reference has to be matched, a difference step of h = 1e-3 would cross the wall
    (and the kink of d at 0) for agents within h of it, and it costs one exp instead of three. With zero
    segments the wall branch is skipped, so the result is bit-identical to the no-wall model.

    Args:
        pos: (M, 2) float64 positions r, M >= n.
        vel: (M, 2) float64 velocities v at the start of the step.
        goal: (M, 2) float64 goals g.
        n: number of leading rows that are agents.
        segments: (S, 2, 2) float64 wall edge endpoints (`Walls.segments`); S may be 0.
        sf: `SocialForceConstants`, from `sf_constants`.
        out: (M, 2) float64, rows 0..n-1 receive the new velocities.
    """
    tau, u0, v0, sigma, dt, h = sf.tau, sf.u0, sf.v0, sf.sigma, sf.dt, sf.h
    inv_tau = 1.0 / tau
    has_walls = segments.shape[0] > 0
    for a in range(n):
        eax, eay = _desired_direction(pos, goal, a)
        sx = 0.0
        sy = 0.0
        for b in range(n):
            # The self term is exactly zero (G_aa = w_aa = 0).
            if b == a:
                continue
            # Recomputed per pair instead of cached per row so the kernel needs no scratch buffer.
            ebx, eby = _desired_direction(pos, goal, b)
            lb = dt * math.sqrt(vel[b, 0] * vel[b, 0] + vel[b, 1] * vel[b, 1])
            dbx = lb * ebx
            dby = lb * eby
            lb2 = lb * lb
            rx = pos[a, 0] - pos[b, 0]
            ry = pos[a, 1] - pos[b, 1]
            base = _pair_potential(rx, ry, dbx, dby, lb2, v0, sigma)
            gx = (_pair_potential(rx + h, ry, dbx, dby, lb2, v0, sigma) - base) / h
            gy = (_pair_potential(rx, ry + h, dbx, dby, lb2, v0, sigma) - base) / h
            # Strict '>', tested on the gradient G (not the force, not r_b - r_a) against e_a (3.5).
            w = sf.out_of_view_weight
            if eax * gx + eay * gy > math.sqrt(gx * gx + gy * gy) * sf.cos_half_fov:
                w = 1.0
            sx += w * -gx
            sy += w * -gy
        fx = inv_tau * (u0 * eax - vel[a, 0]) + sx
        fy = inv_tau * (u0 * eay - vel[a, 1]) + sy
        if has_walls:
            wfx, wfy = _wall_force(pos[a, 0], pos[a, 1], segments, sf.wall_u0, sf.wall_range)
            fx += wfx
            fy += wfy
        wx = vel[a, 0] + dt * fx
        wy = vel[a, 1] + dt * fy
        norm = math.sqrt(wx * wx + wy * wy)
        scale = 1.0
        if norm > 0.0:
            scale = min(1.0, sf.speed_cap / norm)
        out[a, 0] = wx * scale
        out[a, 1] = wy * scale


def sf_constants(params: SocialForceParams, dt: float) -> SocialForceConstants:
    """The kernel's constants for `params` and the time step `dt`, all cast to float (one specialisation).

    Computed the way the package does (cos(200 / 2 / 180 * pi), 1.3 * u0) so the constants match to the bit;
    that cosine is -0.1736481776669303, one ulp from the -0.17364817766693033 (cos of exactly 100 deg).
    """
    p = params
    return SocialForceConstants(
        tau=float(p.tau), u0=float(p.desired_speed), v0=float(p.v0), sigma=float(p.sigma),
        speed_cap=float(p.speed_cap_factor * p.desired_speed), cos_half_fov=math.cos(p.fov_deg / 2 / 180 * math.pi),
        out_of_view_weight=float(p.out_of_view_weight), h=float(p.fd_step), wall_u0=float(p.wall_u0),
        wall_range=float(p.wall_range), dt=float(dt))


_NO_SEGMENTS = np.zeros((0, 2, 2), dtype=np.float64)


def social_force_velocities(pos: np.ndarray, vel: np.ndarray, goal: np.ndarray, params: SocialForceParams,
                            dt: float, segments: np.ndarray | None = None,
                            out: np.ndarray | None = None) -> np.ndarray:
    """Python entry point to `sf_velocities` for one group of agents (all rows are agents).

    Casts every input to the kernel's single signature (C-contiguous float64 arrays, float scalars), so calls
    from Python never trigger a second compilation.

    Args:
        pos: (n, 2) positions.
        vel: (n, 2) velocities at the start of the step.
        goal: (n, 2) goals.
        params: the model's constants.
        dt: time step (s).
        segments: (S, 2, 2) wall edges, or None for no walls.
        out: optional (n, 2) float64 C-contiguous buffer, not aliasing the inputs.

    Returns:
        (n, 2) float64 new velocities (`out` when given).
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    vel = np.ascontiguousarray(vel, dtype=np.float64)
    goal = np.ascontiguousarray(goal, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2 or vel.shape != pos.shape or goal.shape != pos.shape:
        raise ValueError(f"pos, vel and goal must share an (n, 2) shape; got {pos.shape}, {vel.shape}, {goal.shape}")
    segs = _NO_SEGMENTS if segments is None else np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    if out is None:
        out = np.empty_like(pos)
    elif out.shape != pos.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape {pos.shape}")
    elif any(np.may_share_memory(out, x) for x in (pos, vel, goal)):
        raise ValueError("out must not share memory with pos, vel or goal (the update reads the initial state)")
    sf_velocities(pos, vel, goal, pos.shape[0], segs, sf_constants(params, dt), out)
    return out
