"""Guidance costs of COLSON's Algorithms 2 (static obstacles) and 3 (companion), as sampler cost functions.

Paper: K. Matsumoto, Y. Tomita, Y. Hyodo, R. Kurazume, "COLSON: Controllable Learning-Based Social Navigation
via Diffusion-Based Reinforcement Learning", Section "Approach", Algorithms 2 and 3.

Each cost is a function of the denoiser's clean-action estimate x0_hat (B, 2), in the normalised action box
[-1, 1]^2 (the raw estimate, which may lie outside; the sampler clips only the x0_hat it shifts). The paper treats
the action as a velocity, so every cost first maps it the way the executed action is mapped
(`colson.algos.common.action_to_velocity`):

    (0) v = v_pref * x0_hat, clipped radially to |v| <= v_pref                                   (m/s)

Wall cost J_w (Algorithm 2), p^r_t the robot's position, p^w the nearest wall point, d_r the robot radius:

    (1) v_before = p^w - p^r_t,    v_after = p^w - (p^r_t + dt v)
    (2) c  = (v_before . v_after) / (|v_before| |v_after| + eps)
    (3) xi = |v_after| - d_r
    (4) J_w = 0                      if v_before . v <  0 and c > 0   (moving away, not crossing p^w)
              c exp(-xi^2)           if v_before . v >= 0 and c > 0   (approaching: peaks where the robot would
                                                                        touch the wall, |v_after| = d_r)
              -c (|xi| + 1)          if c <= 0                         (the step would cross over p^w)

The paper writes v_before . x0_hat in (4); v is a positive multiple of x0_hat, so the sign test is the same.
With several walls only one p^w enters: the observation gives the nearest point over all wall segments
(`colson.sim.kernels.nearest_wall_point`), which is what the algorithm's single input p^w names. It keeps the
cost local: one step moves the robot at most v_pref dt (0.25 m), so only the nearest wall can be reached, while
a sum over walls would add exp(-xi^2) terms from walls out of reach (0.06 at 2 m) and steer by them. The price:
where two walls are equally near (a corridor's centre line) p^w jumps from one to the other.

Companion cost J_c (Algorithm 3), p^i_{t-1} the target pedestrian's position one step ago:

    (5) J_c = || p^i_{t-1} - (p^r_t + dt v) ||^2

Algorithm 3's formula prints p^i_t, but its input line and the text both name the previous position p^i_{t-1}
("the position of the pedestrian from the previous step"); that is what is implemented.

Rows without the relevant input (NaN p^w: no walls; NaN p^i_{t-1}: no companion target) cost exactly 0 with an
exactly zero gradient: their inputs are replaced by finite placeholders before any arithmetic and the cost is
masked afterwards, so no NaN reaches autograd (0 * NaN would leak into the row's gradient otherwise).

The sampler (`colson.nets.schedule.sample`) lowers sum_w w J by x0_hat <- x0_hat - sigma^g_k grad_{x_k} sum_w w J.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from colson.algos.common import action_to_velocity
from colson.guidance import GUIDANCE_NAMES
from colson.nets.schedule import GuidanceTerm
from colson.sim.state import MAX_SPEED, Observation, SimParams, check_array

CostFn = Callable[[torch.Tensor, int], torch.Tensor]
"""cost_fn(x0_hat (B, 2), k) -> (B,) cost, k the chain position (unused: the paper guides every step alike)."""

WALL_EPS = 1e-8
"""eps of Eq. (2); the paper does not give it. It only guards 0 / 0 when the robot stands on p^w."""

WALL_TERM, COMPANION_TERM = 0, 1
"""Kinds of `cost_fn.kernel_term`, the cost's inputs as `colson.guidance.kernel` takes them:
(kind, (B, 2) float64 v_before or p^i_{t-1} - p^r_t, (B,) bool mask, robot radius, dt, v_pref)."""


def _rows(points) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 2) points -> (float64 points with NaN rows replaced by 0, (B,) bool mask of finite rows)."""
    p = torch.as_tensor(points).to(torch.float64)
    if p.ndim != 2 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (B, 2); got {tuple(p.shape)}")
    ok = torch.isfinite(p).all(dim=-1)  # (B,)
    return torch.where(ok.unsqueeze(-1), p, torch.zeros_like(p)), ok


def wall_cost(robot_pos, wall_point, robot_radius: float, dt: float, v_pref: float,
              eps: float = WALL_EPS) -> CostFn:
    """J_w of Algorithm 2, Eqs. (0)-(4) of the module docstring.

    Args:
        robot_pos: (B, 2) p^r_t, world frame (m); numpy or torch.
        wall_point: (B, 2) p^w, the nearest point over all walls; NaN rows (no walls) cost 0.
        robot_radius: d_r (m).
        dt: env step (s): the displacement of one step is dt v.
        v_pref: action scale (m/s), as in `action_to_velocity`.
        eps: the denominator guard of Eq. (2).

    Returns:
        cost_fn(x0_hat (B, 2), k) -> (B,) J_w, differentiable in x0_hat and finite everywhere.
    """
    pr, ok_r = _rows(robot_pos)
    pw, ok_w = _rows(wall_point)
    if pr.shape != pw.shape:
        raise ValueError(f"robot_pos and wall_point must have the same (B, 2) shape; got {tuple(pr.shape)}, "
                         f"{tuple(pw.shape)}")
    has_wall = ok_r & ok_w  # (B,)
    # Placeholder wall 1 m ahead of the robot for masked rows: keeps every norm and quotient finite there.
    pw = torch.where(has_wall.unsqueeze(-1), pw, pr + torch.tensor([1.0, 0.0], dtype=torch.float64))
    v_before64 = pw - pr  # (B, 2), Eq. (1)
    cache: dict = {}

    def cost_fn(x0_hat: torch.Tensor, k: int) -> torch.Tensor:
        key = (x0_hat.dtype, x0_hat.device)
        if key not in cache:
            cache[key] = (v_before64.to(x0_hat), has_wall.to(x0_hat.device))
        v_before, mask = cache[key]
        v = action_to_velocity(x0_hat, v_pref)  # (B, 2), Eq. (0)
        v_after = v_before - dt * v  # p^w - (p^r + dt v), Eq. (1)
        n_before = torch.linalg.vector_norm(v_before, dim=-1)  # (B,)
        n_after = torch.linalg.vector_norm(v_after, dim=-1)  # vector_norm has a zero (not NaN) gradient at 0
        c = (v_before * v_after).sum(-1) / (n_before * n_after + eps)  # Eq. (2)
        xi = n_after - robot_radius  # Eq. (3)
        towards = (v_before * v).sum(-1) >= 0
        j_w = torch.where(c <= 0, -c * (xi.abs() + 1.0),  # Eq. (4), third case
                          torch.where(towards, c * torch.exp(-xi.square()), torch.zeros_like(c)))
        return torch.where(mask, j_w, torch.zeros_like(j_w))

    cost_fn.kernel_term = (WALL_TERM, v_before64.numpy(), has_wall.numpy(), float(robot_radius), float(dt),
                           float(v_pref))
    return cost_fn


def companion_cost(robot_pos, target_prev_pos, dt: float, v_pref: float) -> CostFn:
    """J_c of Algorithm 3, Eq. (5) of the module docstring.

    Args:
        robot_pos: (B, 2) p^r_t, world frame (m).
        target_prev_pos: (B, 2) p^i_{t-1}, the target pedestrian one step ago; NaN rows (no target) cost 0.
        dt: env step (s).
        v_pref: action scale (m/s).

    Returns:
        cost_fn(x0_hat (B, 2), k) -> (B,) J_c (m^2).
    """
    pr, ok_r = _rows(robot_pos)
    pt, ok_t = _rows(target_prev_pos)
    if pr.shape != pt.shape:
        raise ValueError(f"robot_pos and target_prev_pos must have the same (B, 2) shape; got {tuple(pr.shape)}, "
                         f"{tuple(pt.shape)}")
    has_target = ok_r & ok_t
    offset64 = torch.where(has_target.unsqueeze(-1), pt - pr, torch.zeros_like(pr))  # (B, 2) p^i_{t-1} - p^r_t
    cache: dict = {}

    def cost_fn(x0_hat: torch.Tensor, k: int) -> torch.Tensor:
        key = (x0_hat.dtype, x0_hat.device)
        if key not in cache:
            cache[key] = (offset64.to(x0_hat), has_target.to(x0_hat.device))
        offset, mask = cache[key]
        v = action_to_velocity(x0_hat, v_pref)  # (B, 2), Eq. (0)
        j_c = (offset - dt * v).square().sum(-1)  # Eq. (5)
        return torch.where(mask, j_c, torch.zeros_like(j_c))

    cost_fn.kernel_term = (COMPANION_TERM, offset64.numpy(), has_target.numpy(), 0.0, float(dt), float(v_pref))
    return cost_fn


def weighted_cost(guidance: Sequence[GuidanceTerm], actions) -> np.ndarray:
    """sum_j w_j J_j of final actions (B, 2), in action units as the costs take x0_hat: what a best-of-N guided
    policy (`colson.guidance.rollout.GuidedDiffusionRobot`, samples > 1) ranks its chains by."""
    a = torch.as_tensor(np.asarray(actions, dtype=np.float64))
    total = torch.zeros(a.shape[0], dtype=torch.float64)
    with torch.no_grad():
        for cost_fn, weight in guidance:
            total += weight * cost_fn(a, 0)
    return total.numpy()


def check_term(name: str, weight) -> tuple[str, float]:
    """Validate one (name, weight) guidance term; returns it with the weight as a float."""
    try:
        weight = float(weight)
    except (TypeError, ValueError):
        raise ValueError(f"guidance weight must be a number; got {weight!r} for {name!r}") from None
    if name not in GUIDANCE_NAMES:
        raise ValueError(f"guidance must be one of {', '.join(GUIDANCE_NAMES)}; got {name!r}")
    if not (np.isfinite(weight) and weight >= 0):
        raise ValueError(f"guidance weight must be a finite number >= 0; got {weight!r} for {name!r}")
    return name, weight


def build_guidance(terms: Sequence[tuple[str, float]], obs: Observation, params: SimParams,
                   v_pref: float | None = None) -> list[GuidanceTerm]:
    """Turn parsed guidance terms into the sampler's (cost_fn, weight) list for one observation batch.

    Zero-weight terms are dropped, so all-zero weights give an empty list and the sampler's unguided fast path
    (bit-identical to sampling without guidance). A term with a positive weight is kept even when no row of
    this batch has a wall or a target: which sampler path a row takes then depends on the policy's terms
    only, never on the other rows of the batch.

    Args:
        terms: ('wall' | 'companion', weight >= 0) pairs, as `colson.api.parse_guidance` returns them; names
            may repeat (their costs add).
        obs: the batch; uses robot_pos, wall_point and target_prev_pos.
        params: the simulator's parameters: dt and robot_radius.
        v_pref: the policy's action scale (default params.robot_v_pref); it must match the mapping applied to
            the sampled action, so pass the policy's own.

    Returns:
        list of (cost_fn, weight).

    Raises:
        ValueError: an unknown name or a negative or non-finite weight; a robot position that is not finite or
            beyond MAX_COORD (1e4 m); a wall point or target position that is inf or beyond MAX_COORD (a row of
            NaN, none, is allowed); a v_pref that is not a finite number in (0, MAX_SPEED].
    """
    if not isinstance(params, SimParams):
        raise TypeError(f"params must be a SimParams; got {type(params).__name__}")
    v_pref = params.robot_v_pref if v_pref is None else v_pref
    if isinstance(v_pref, bool) or not isinstance(v_pref, (int, float, np.floating, np.integer)) \
            or not 0 < v_pref <= MAX_SPEED:
        raise ValueError(f"v_pref must be a finite number in (0, {MAX_SPEED:g}] m/s; got {v_pref!r}")
    v_pref = float(v_pref)
    terms = [check_term(name, weight) for name, weight in terms]
    if any(weight > 0 for _, weight in terms):  # the guidance inputs, once per call
        b = np.shape(obs.robot)[0]  # B, the observation's rows
        check_array("obs.robot_pos", obs.robot_pos, (b, 2))
        if any(name == "wall" and weight > 0 for name, weight in terms):
            check_array("obs.wall_point", obs.wall_point, (b, 2), nan_rows=True)
        if any(name == "companion" and weight > 0 for name, weight in terms):
            check_array("obs.target_prev_pos", obs.target_prev_pos, (b, 2), nan_rows=True)
    out: list[GuidanceTerm] = []
    for name, weight in terms:
        name, weight = check_term(name, weight)
        if weight == 0:
            continue
        if name == "wall":
            fn = wall_cost(obs.robot_pos, obs.wall_point, params.robot_radius, params.dt, v_pref)
        else:
            fn = companion_cost(obs.robot_pos, obs.target_prev_pos, params.dt, v_pref)
        out.append((fn, weight))
    return out
