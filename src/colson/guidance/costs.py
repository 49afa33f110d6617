"""Guidance costs of COLSON's Algorithms 2 (static obstacles) and 3 (companion), as sampler cost functions.

Paper: K. Matsumoto, Y. Tomita, Y. Hyodo, R. Kurazume, "COLSON: Controllable Learning-Based Social Navigation
via Diffusion-Based Reinforcement Learning", Section "Approach", Algorithms 2 and 3.

Each cost is a function of the denoiser's clean-action estimate x0_hat (B, 2), in the normalised action box
[-1, 1]^2 (the raw estimate, which may lie outside; the sampler clips only the x0_hat it shifts). The paper treats
the action as a velocity, so every cost first maps it to the velocity the robot would move with this step, as the
executed action is mapped (`colson.algos.common.action_to_command`, then the simulator's move), by the policy's
kinematics (`ActionMap`). Holonomic (`colson.algos.common.action_to_velocity`):

    (0)  v = v_pref * x0_hat, clipped radially to |v| <= v_pref                                  (m/s)
         (or each component to +-v_pref where SimParams.holonomic_limit is box)

Unicycle, theta the robot's world heading before the step (`world_heading`), rho the maximum rotation, a = x0_hat
clipped to the box: speed s = v_pref (a_0 + 1) / 2, heading change rho a_1, applied before the move:

    (0u) v = s (cos phi, sin phi),  phi = theta + rho a_1                                         (m/s)

Wall cost J_w (Algorithm 2), p^r_t the robot's position, p^w the nearest wall point, d_r the robot radius:

    (1) v_before = p^w - p^r_t,    v_after = p^w - (p^r_t + dt v)
    (2) c  = (v_before . v_after) / (|v_before| |v_after| + eps)
    (3) xi = |v_after| - d_r
    (4) J_w = 0                      if v_before . v <  0 and c > 0   (moving away, not crossing p^w)
              c exp(-xi^2)           if v_before . v >= 0 and c > 0   (approaching: peaks where the robot would
                                                                        touch the wall, |v_after| = d_r)
              -c (|xi| + 1)          if c <= 0                         (the step would cross over p^w)

The paper writes v_before . x0_hat in (4); under (0) v is a positive multiple of x0_hat, so the sign test is the
same; under (0u) the action is no velocity and v itself is tested.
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
The compiled guided chain (`colson.guidance.kernel`) takes each cost's gradient in v written out, one row at a
time (`Cost.grad_v`; the chain applies dv/dx0 of (0) or (0u) itself, `colson.guidance.kernel`):

    (6) J_c:  dJ/dv = -2 dt (off - dt v),  off = p^i_{t-1} - p^r_t
    (7) J_w:  a = v_before - dt v, c and xi of Eqs. (2)-(3), den = |v_before| |a| + eps,
              dc/da = v_before / den - (v_before . a) |v_before| a / (|a| den^2);
              dJ/da = -(|xi| + 1) dc/da - c sign(xi) a / |a|     (c <= 0)
                      exp(-xi^2) (dc/da - 2 c xi a / |a|)         (c > 0, approaching)
                      0                                          (moving away);   dJ/dv = -dt dJ/da

`COSTS` registers each cost under its name: the observation input it reads, the scenarios that have it, the
torch cost and the compiled gradient. A new cost is an entry there and its two functions, in this file, whose
source the compiled chain's cache is keyed on (docs/DESIGN.md, "Extending colson").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import numba as nb
import numpy as np
import torch

from colson.algos.common import action_to_velocity
from colson.guidance import Term, parse_guidance
from colson.nets.schedule import GuidanceTerm
from colson.sim.state import (HALLWAY_SCENARIOS, KINEMATICS, MAX_SPEED, TARGET_SCENARIOS, Observation,
                              SimParams, check_array)

CostFn = Callable[[torch.Tensor, int], torch.Tensor]
"""cost_fn(x0_hat (B, 2), k) -> (B,) cost, k the chain position (unused: the paper guides every step alike)."""

WALL_EPS = 1e-8
"""eps of Eq. (2); the paper does not give it. It only guards 0 / 0 when the robot stands on p^w."""


class ActionMap(NamedTuple):
    """How a cost maps x0_hat to the velocity it scores: Eq. (0) (holonomic) or (0u) (unicycle)."""

    v_pref: float
    """The action's speed scale (m/s)."""
    max_rotation: float | None = None
    """rho of (0u), the heading change at a_1 = 1 (rad); None for holonomic kinematics."""
    heading: np.ndarray | None = None
    """(B,) float64 world heading theta before the step, for (0u): unicycle rows steer relative to it."""
    box: bool = False
    """Holonomic only: v bounded to the box |v_x|, |v_y| <= v_pref instead of the disc (SimParams.holonomic_limit)."""

    @property
    def unicycle(self) -> bool:
        return self.max_rotation is not None

    def velocity_fn(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """x0_hat (B, 2) -> v (B, 2), differentiable; the heading is converted once per dtype and device."""
        if not self.unicycle:
            limit = "box" if self.box else "disc"
            return lambda x0_hat: action_to_velocity(x0_hat, self.v_pref, limit)
        v_pref, rho, heading64 = self.v_pref, self.max_rotation, torch.as_tensor(self.heading, dtype=torch.float64)
        cache: dict = {}

        def velocity(x0_hat: torch.Tensor) -> torch.Tensor:
            key = (x0_hat.dtype, x0_hat.device)
            if key not in cache:
                cache[key] = heading64.to(x0_hat)
            a = x0_hat.clamp(-1.0, 1.0)  # action_to_command clips to the box; outside it the gradient is 0
            speed = v_pref * (a[..., 0] + 1.0) / 2.0
            phi = cache[key] + rho * a[..., 1]
            return torch.stack([speed * torch.cos(phi), speed * torch.sin(phi)], -1)

        return velocity


def world_heading(obs: Observation, kinematics: str) -> np.ndarray | None:
    """(B,) float64 world heading theta of a unicycle robot, from its observation: the feature robot[:, 4] is
    theta minus the goal's direction (`colson.sim.state.heading_feature`), which robot[:, 0:2] gives back. None
    for holonomic kinematics, whose velocity does not depend on it. A non-finite row becomes 0 (the policy
    refuses such a row itself)."""
    if kinematics == "holonomic":
        return None
    robot = np.asarray(obs.robot, dtype=np.float64)
    theta = robot[:, 4] + np.arctan2(robot[:, 1], robot[:, 0])
    return np.where(np.isfinite(theta), theta, 0.0)


def _action_map(v_pref, action: ActionMap | None) -> ActionMap:
    if action is None:
        return ActionMap(float(v_pref))
    if action.v_pref != v_pref:
        raise ValueError(f"v_pref {v_pref!r} and action.v_pref {action.v_pref!r} differ")
    return action


class KernelTerm(NamedTuple):
    """A cost's inputs as the compiled guided chain takes them: a torch cost's `cost_fn.kernel_term`."""

    name: str
    """The cost's key in COSTS, which picks its `Cost.grad_v`."""
    data: np.ndarray
    """(B, D) float64 per-row input of `grad_v` (v_before for J_w, p^i_{t-1} - p^r_t for J_c)."""
    mask: np.ndarray
    """(B,) bool: the rows that have the input; the others get no gradient."""
    consts: np.ndarray
    """(P,) float64 constants of `grad_v` ((d_r, dt) for J_w, (dt,) for J_c)."""
    action: ActionMap
    """The mapping of x0_hat to v, (0) or (0u), whose dv/dx0 the chain applies."""


@dataclass(frozen=True)
class Cost:
    """One guidance cost, as the rest of colson knows it."""

    input: str
    """The `colson.sim.state.Observation` field it reads: (B, 2) world points, a NaN row where a case has none
    (those rows cost 0 with a zero gradient)."""
    needs: str
    """What that input is, in errors: "walls"."""
    scenarios: tuple[str, ...]
    """The scenarios whose cases have the input; a positive weight elsewhere is refused before any episode
    (`colson.api.check_guidance_applies`)."""
    torch_cost: Callable[[np.ndarray, np.ndarray, SimParams, ActionMap], CostFn]
    """(robot_pos (B, 2), input (B, 2), sim params, action map) -> cost_fn(x0_hat (B, 2), k) -> (B,),
    differentiable, mapping x0_hat through the `ActionMap` ((0) or (0u)) first, with its compiled inputs as
    `cost_fn.kernel_term` (a `KernelTerm`)."""
    grad_v: Callable
    """dJ/dv of one row, compiled (numba, inline): (data (D,), consts (P,), va, vb) -> (dJ/dva, dJ/dvb), data and
    consts as the kernel_term holds them; what the compiled guided chain (`colson.guidance.kernel`) runs."""


def _rows(points) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 2) points -> (float64 points with NaN rows replaced by 0, (B,) bool mask of finite rows)."""
    p = torch.as_tensor(points).to(torch.float64)
    if p.ndim != 2 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (B, 2); got {tuple(p.shape)}")
    ok = torch.isfinite(p).all(dim=-1)  # (B,)
    return torch.where(ok.unsqueeze(-1), p, torch.zeros_like(p)), ok


def wall_cost(robot_pos, wall_point, robot_radius: float, dt: float, v_pref: float,
              eps: float = WALL_EPS, action: ActionMap | None = None) -> CostFn:
    """J_w of Algorithm 2, Eqs. (0)-(4) of the module docstring.

    Args:
        robot_pos: (B, 2) p^r_t, world frame (m); numpy or torch.
        wall_point: (B, 2) p^w, the nearest point over all walls; NaN rows (no walls) cost 0.
        robot_radius: d_r (m).
        dt: env step (s): the displacement of one step is dt v.
        v_pref: action scale (m/s), as in `action_to_velocity`.
        eps: the denominator guard of Eq. (2).
        action: the mapping of x0_hat to v (default: Eq. (0) at v_pref); its v_pref must be v_pref.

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
    action = _action_map(v_pref, action)
    velocity = action.velocity_fn()
    cache: dict = {}

    def cost_fn(x0_hat: torch.Tensor, k: int) -> torch.Tensor:
        key = (x0_hat.dtype, x0_hat.device)
        if key not in cache:
            cache[key] = (v_before64.to(x0_hat), has_wall.to(x0_hat.device))
        v_before, mask = cache[key]
        v = velocity(x0_hat)  # (B, 2), Eq. (0) or (0u)
        v_after = v_before - dt * v  # p^w - (p^r + dt v), Eq. (1)
        n_before = torch.linalg.vector_norm(v_before, dim=-1)  # (B,)
        n_after = torch.linalg.vector_norm(v_after, dim=-1)  # vector_norm has a zero (not NaN) gradient at 0
        c = (v_before * v_after).sum(-1) / (n_before * n_after + eps)  # Eq. (2)
        xi = n_after - robot_radius  # Eq. (3)
        towards = (v_before * v).sum(-1) >= 0
        j_w = torch.where(c <= 0, -c * (xi.abs() + 1.0),  # Eq. (4), third case
                          torch.where(towards, c * torch.exp(-xi.square()), torch.zeros_like(c)))
        return torch.where(mask, j_w, torch.zeros_like(j_w))

    cost_fn.kernel_term = KernelTerm("wall", v_before64.numpy(), has_wall.numpy(),
                                     np.array([robot_radius, dt], np.float64), action)
    return cost_fn


@nb.njit(cache=True, inline="always")
def wall_grad_v(data, consts, va, vb):
    """dJ_w/dv at velocity v, Eq. (7); data = v_before, consts = (d_r, dt)."""
    wa, wb = data[0], data[1]
    radius, dt = consts[0], consts[1]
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


def companion_cost(robot_pos, target_prev_pos, dt: float, v_pref: float, action: ActionMap | None = None) -> CostFn:
    """J_c of Algorithm 3, Eq. (5) of the module docstring.

    Args:
        robot_pos: (B, 2) p^r_t, world frame (m).
        target_prev_pos: (B, 2) p^i_{t-1}, the target pedestrian one step ago; NaN rows (no target) cost 0.
        dt: env step (s).
        v_pref: action scale (m/s).
        action: the mapping of x0_hat to v (default: Eq. (0) at v_pref); its v_pref must be v_pref.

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
    action = _action_map(v_pref, action)
    velocity = action.velocity_fn()
    cache: dict = {}

    def cost_fn(x0_hat: torch.Tensor, k: int) -> torch.Tensor:
        key = (x0_hat.dtype, x0_hat.device)
        if key not in cache:
            cache[key] = (offset64.to(x0_hat), has_target.to(x0_hat.device))
        offset, mask = cache[key]
        v = velocity(x0_hat)  # (B, 2), Eq. (0) or (0u)
        j_c = (offset - dt * v).square().sum(-1)  # Eq. (5)
        return torch.where(mask, j_c, torch.zeros_like(j_c))

    cost_fn.kernel_term = KernelTerm("companion", offset64.numpy(), has_target.numpy(), np.array([dt], np.float64),
                                     action)
    return cost_fn


@nb.njit(cache=True, inline="always")
def companion_grad_v(data, consts, va, vb):
    """dJ_c/dv at velocity v, Eq. (6); data = p^i_{t-1} - p^r_t, consts = (dt,)."""
    dt = consts[0]
    ra, rb = data[0] - dt * va, data[1] - dt * vb
    return -2.0 * dt * ra, -2.0 * dt * rb


COSTS = MappingProxyType({
    "wall": Cost(input="wall_point", needs="walls", scenarios=HALLWAY_SCENARIOS,
                 torch_cost=lambda pr, pw, sim, act: wall_cost(pr, pw, sim.robot_radius, sim.dt, act.v_pref,
                                                                 action=act),
                 grad_v=wall_grad_v),
    "companion": Cost(input="target_prev_pos", needs="a companion target", scenarios=TARGET_SCENARIOS,
                      torch_cost=lambda pr, pt, sim, act: companion_cost(pr, pt, sim.dt, act.v_pref, action=act),
                      grad_v=companion_grad_v),
})
"""The guidance costs by name (`colson.guidance.COSTS`), in the order the compiled chain numbers them. Read-only:
a cost is added here, beside its functions (module docstring)."""


class GuidanceTerms(list):
    """`build_guidance`'s (cost_fn, weight) list: the sampler runs it through `compiled_chain` where
    `colson.nets.schedule.runs_compiled` picks the compiled guided chain (row-exact binds)."""

    def compiled_chain(self, eps_fn, schedule, shape, **kwargs):
        from colson.guidance.kernel import guided_chain  # which imports this module

        return guided_chain(eps_fn, schedule, shape, guidance=self, **kwargs)


def weighted_cost(guidance: Sequence[GuidanceTerm], actions) -> np.ndarray:
    """sum_j w_j J_j of final actions (B, 2), in action units as the costs take x0_hat: what a best-of-N guided
    policy (`colson.guidance.rollout.GuidedDiffusionRobot`, samples > 1) ranks its chains by."""
    a = torch.as_tensor(np.asarray(actions, dtype=np.float64))
    total = torch.zeros(a.shape[0], dtype=torch.float64)
    with torch.no_grad():
        for cost_fn, weight in guidance:
            total += weight * cost_fn(a, 0)
    return total.numpy()


def build_guidance(terms: Iterable, obs: Observation, params: SimParams, v_pref: float | None = None, *,
                   kinematics: str | None = None, max_rotation: float | None = None) -> GuidanceTerms:
    """Turn guidance terms into the sampler's (cost_fn, weight) list for one observation batch.

    Zero-weight terms are dropped, so all-zero weights give an empty list and the sampler's unguided fast path
    (bit-identical to sampling without guidance). A term with a positive weight is kept even when no row of
    this batch has its input: which sampler path a row takes then depends on the policy's terms only, never on
    the other rows of the batch.

    Args:
        terms: `Term`s from `colson.guidance.parse_guidance` (taken as checked: this runs at every step), or
            (name, weight) pairs, which are parsed; names may repeat (their costs add).
        obs: the batch; uses robot_pos and the inputs of the terms' costs (`Cost.input`).
        params: the simulator's parameters: dt, robot_radius and holonomic_limit.
        v_pref: the policy's action scale (default params.robot_v_pref); it must match the mapping applied to
            the sampled action, so pass the policy's own.
        kinematics: the policy's (default params.kinematics): holonomic costs see Eq. (0), unicycle ones (0u)
            with each row's world heading (`world_heading`).
        max_rotation: the unicycle policy's rho (default params.max_rotation).

    Returns:
        the (cost_fn, weight) list, a `GuidanceTerms`.

    Raises:
        ValueError: an unknown name or a negative or non-finite weight; a robot position that is not finite or
            beyond MAX_COORD (1e4 m); a cost's input that is inf or beyond MAX_COORD (a row of NaN, none, is
            allowed); a v_pref that is not a finite number in (0, MAX_SPEED]; an unknown kinematics, or a
            unicycle max_rotation that is not a finite number > 0.
    """
    if not isinstance(params, SimParams):
        raise TypeError(f"params must be a SimParams; got {type(params).__name__}")
    v_pref = params.robot_v_pref if v_pref is None else v_pref
    if isinstance(v_pref, bool) or not isinstance(v_pref, (int, float, np.floating, np.integer)) \
            or not 0 < v_pref <= MAX_SPEED:
        raise ValueError(f"v_pref must be a finite number in (0, {MAX_SPEED:g}] m/s; got {v_pref!r}")
    v_pref = float(v_pref)
    kinematics = params.kinematics if kinematics is None else kinematics
    if kinematics not in KINEMATICS:
        raise ValueError(f"kinematics must be one of {', '.join(KINEMATICS)}; got {kinematics!r}")
    terms = tuple(terms)
    if not all(type(t) is Term and t.weight is not None for t in terms):
        terms = parse_guidance(terms, weights={})
    active = [t for t in terms if t.weight > 0]
    if active:  # the guidance inputs, once per call
        b = np.shape(obs.robot)[0]  # B, the observation's rows
        check_array("obs.robot_pos", obs.robot_pos, (b, 2))
        used = {t.name for t in active}
        for field in dict.fromkeys(cost.input for name, cost in COSTS.items() if name in used):  # each input once
            check_array(f"obs.{field}", getattr(obs, field), (b, 2), nan_rows=True)
    out = GuidanceTerms()
    if not active:
        return out
    if kinematics == "holonomic":
        action = ActionMap(v_pref, box=params.holonomic_limit == "box")
    else:
        rho = params.max_rotation if max_rotation is None else max_rotation
        if isinstance(rho, bool) or not isinstance(rho, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(rho) and rho > 0):
            raise ValueError(f"max_rotation must be a finite number > 0 rad; got {rho!r}")
        action = ActionMap(v_pref, float(rho), world_heading(obs, kinematics))
    for name, weight in active:
        cost = COSTS[name]
        out.append((cost.torch_cost(obs.robot_pos, getattr(obs, cost.input), params, action), weight))
    return out
