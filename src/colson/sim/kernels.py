"""Compiled kernels of one crowd step, over whole batches.

Each kernel loops explicitly over environments b and pedestrians i. The step is split the way Gymnasium's
functional environments are: `human_velocities` (the pedestrians' policies, from the state at the start of the
step), `reward_and_outcome` (CrowdNav's checks, in its order), `transition` (integration), and `observe`.
Slow numpy twins of these live in tests/sim/reference.py.

The kernels take named groups rather than long positional lists, each group's fields defined once: `CrowdArrays`
(the arrays of a `CrowdState`), `SimConstants` (from `sim_constants`), and from the modules they belong to
`OrcaConstants`, `OrcaWork`, `ObstacleArrays` (orca.py) and `SocialForceConstants` (social_force.py). A group
crosses from Python into a kernel as the plain tuple of its fields (`tuple(group)`, `crowd_arrays(state)`) and is
named again on entry (`CrowdArrays(*crowd)`): numba types a NamedTuple argument in Python, field by field, which
cost more than the whole step at B = 1 (a step went from about 25 to 60 us), while a plain tuple takes its C
fast path. Compiled callees (`orca_velocity`, `sf_velocities`) get the NamedTuples themselves.

`transition` is the one kernel that writes into the state's arrays: the step advances a state in place.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from colson.sim.orca import ObstacleArrays, OrcaConstants, OrcaWork, orca_velocity
from colson.sim.social_force import SocialForceConstants, sf_velocities
from colson.sim.state import CrowdState, SimParams

RUNNING, SUCCESS, COLLISION, TIMEOUT = 0, 1, 2, 3
COL_NONE, COL_HUMAN, COL_WALL = 0, 1, 2


CrowdArrays = NamedTuple("CrowdArrays", [(f.name, np.ndarray) for f in dataclasses.fields(CrowdState)
                                          if f.name != "case"])
CrowdArrays.__doc__ = """The arrays of a `CrowdState` (all but the `case` bookkeeping; shapes and units there) that
the kernels read and `transition` advances; the same memory, not copies."""


_crowd_fields = operator.attrgetter(*CrowdArrays._fields)


def crowd_arrays(state: CrowdState) -> tuple:
    """`state`'s arrays in `CrowdArrays` order, as the plain tuple the kernels take (one C call, no copies)."""
    return _crowd_fields(state)


class SimConstants(NamedTuple):
    """The scalars of `SimParams` that the step and ORCA-robot kernels read."""

    dt: float
    """Time step (s)."""
    time_limit: float
    """Episode time limit (s)."""
    robot_radius: float
    """Robot radius (m)."""
    human_radius: float
    """Pedestrian radius (m)."""
    robot_v_pref: float
    """The ORCA robot's maximum speed (m/s)."""
    robot_visible: bool
    """Whether pedestrians see the robot."""
    use_sf: bool
    """Social-force pedestrians instead of ORCA ones."""
    radius_margin: float
    """ORCA's margin (m), added to every radius before `orca_velocity`."""
    robot_safety_space: float
    """The ORCA robot's extra margin (m)."""
    discomfort_dist: float
    """Separation (m) below which the discomfort penalty applies."""
    discomfort_scale: float
    """Penalty per metre inside discomfort_dist: penalty factor times dt (CrowdNav) or times 1 (Eq. 1)."""
    success_reward: float
    """Reward on reaching the goal."""
    collision_penalty: float
    """Reward on a collision."""


def sim_constants(params: SimParams) -> SimConstants:
    """The kernels' scalars from `params`, cast to float and bool so that one specialisation serves every run."""
    p = params
    return SimConstants(
        dt=float(p.dt), time_limit=float(p.time_limit), robot_radius=float(p.robot_radius),
        human_radius=float(p.human_radius), robot_v_pref=float(p.robot_v_pref), robot_visible=bool(p.robot_visible),
        use_sf=p.human_model == "sf", radius_margin=float(p.orca.radius_margin),
        robot_safety_space=float(p.orca.robot_safety_space), discomfort_dist=float(p.discomfort_dist),
        discomfort_scale=float(p.discomfort_penalty_factor * (p.dt if p.discomfort_dt_factor else 1.0)),
        success_reward=float(p.success_reward), collision_penalty=float(p.collision_penalty))


@njit(cache=True)
def point_to_segment_dist(x1, y1, x2, y2, x3, y3):
    """Distance from (x3, y3) to the segment (x1, y1)-(x2, y2), as CrowdNav's utils compute it."""
    px = x2 - x1
    py = y2 - y1
    if px == 0.0 and py == 0.0:
        return math.sqrt((x3 - x1) * (x3 - x1) + (y3 - y1) * (y3 - y1))
    u = ((x3 - x1) * px + (y3 - y1) * py) / (px * px + py * py)
    if u > 1.0:
        u = 1.0
    elif u < 0.0:
        u = 0.0
    x = x1 + u * px
    y = y1 + u * py
    return math.sqrt((x - x3) * (x - x3) + (y - y3) * (y - y3))


@njit(cache=True)
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def segment_segment_dist(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between segments AB and CD (0 when they cross)."""
    r_x, r_y = bx - ax, by - ay
    s_x, s_y = dx - cx, dy - cy
    den = _cross(r_x, r_y, s_x, s_y)
    if den != 0.0:
        t = _cross(cx - ax, cy - ay, s_x, s_y) / den
        u = _cross(cx - ax, cy - ay, r_x, r_y) / den
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            return 0.0
    d = point_to_segment_dist(cx, cy, dx, dy, ax, ay)
    d = min(d, point_to_segment_dist(cx, cy, dx, dy, bx, by))
    d = min(d, point_to_segment_dist(ax, ay, bx, by, cx, cy))
    return min(d, point_to_segment_dist(ax, ay, bx, by, dx, dy))


@njit(cache=True)
def nearest_wall_point(px, py, segments):
    """Nearest point to (px, py) over all wall segments (S, 2, 2); NaN when S == 0."""
    best = np.inf
    bx = np.nan
    by = np.nan
    for s in range(segments.shape[0]):
        x1, y1 = segments[s, 0, 0], segments[s, 0, 1]
        x2, y2 = segments[s, 1, 0], segments[s, 1, 1]
        ex, ey = x2 - x1, y2 - y1
        den = ex * ex + ey * ey
        u = 0.0 if den == 0.0 else ((px - x1) * ex + (py - y1) * ey) / den
        u = min(max(u, 0.0), 1.0)
        qx, qy = x1 + u * ex, y1 + u * ey
        d = (qx - px) * (qx - px) + (qy - py) * (qy - py)
        if d < best:
            best, bx, by = d, qx, qy
    return bx, by


@njit(cache=True)
def clip_actions(actions, v_pref, max_rotation, holonomic, box, out):
    """Bound actions: holonomic velocities radially to v_pref (or, `box`, each component to +-v_pref); unicycle
    speed to [-v_pref, v_pref], rotation to +-max.

    Raises on a non-finite action rather than letting NaN run into the crowd.
    """
    for b in range(actions.shape[0]):
        ax, ay = actions[b, 0], actions[b, 1]
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError("actions must be finite; got NaN or inf")
        if holonomic and not box:
            speed = math.sqrt(ax * ax + ay * ay)
            if speed > v_pref:
                ax = ax / speed * v_pref
                ay = ay / speed * v_pref
        elif holonomic:
            ax = min(max(ax, -v_pref), v_pref)
            ay = min(max(ay, -v_pref), v_pref)
        else:
            ax = min(max(ax, -v_pref), v_pref)
            ay = min(max(ay, -max_rotation), max_rotation)
        out[b, 0] = ax
        out[b, 1] = ay


@njit(cache=True)
def robot_velocity(actions, theta, holonomic, vel_out, theta_out):
    """World-frame velocity the robot executes this step, and its heading after the step."""
    for b in range(actions.shape[0]):
        if holonomic:
            vel_out[b, 0] = actions[b, 0]
            vel_out[b, 1] = actions[b, 1]
            theta_out[b] = theta[b]
        else:
            th = (theta[b] + actions[b, 1]) % (2.0 * math.pi)
            vel_out[b, 0] = actions[b, 0] * math.cos(th)
            vel_out[b, 1] = actions[b, 0] * math.sin(th)
            theta_out[b] = th


@njit(cache=True)
def human_velocities(b0, b1, crowd, sim, orca, sf, obstacles, segments, out):
    """New pedestrian velocities out[b0:b1] (B, N, 2) from the state at the start of the step.

    Agents are the pedestrians in index order, then the robot when it is visible (for ORCA the order only
    breaks ties; for social force it is the model's summation order). The robot enters with its last velocity.
    `crowd.human_speed` (B, N) is each pedestrian's ORCA maximum speed (v_pref; the companion target walks
    slower). Rows b0..b1-1 get their own scratch buffers, so row ranges can run on different threads.

    Args:
        b0, b1: the rows (environments) to compute.
        crowd: `CrowdArrays` fields (a plain tuple, as every group below; see the module docstring).
        sim: `SimConstants` fields.
        orca: `OrcaConstants` fields.
        sf: `SocialForceConstants` fields.
        obstacles: `ObstacleArrays` fields of the walls.
        segments: (S, 2, 2) float64 wall edges.
        out: (B, N, 2) float64; padded slots get 0.
    """
    crowd, sim, orca = CrowdArrays(*crowd), SimConstants(*sim), OrcaConstants(*orca)
    sf, obstacles = SocialForceConstants(*sf), ObstacleArrays(*obstacles)
    human_pos, human_vel, human_goal, human_mask = crowd.human_pos, crowd.human_vel, crowd.human_goal, crowd.human_mask
    N = human_pos.shape[1]
    pos = np.empty((N + 1, 2))
    vel = np.empty((N + 1, 2))
    goal = np.empty((N + 1, 2))
    rad = np.empty(N + 1)
    spd = np.empty(N + 1)
    idx = np.empty(N + 1, np.int64)
    res = np.empty((N + 1, 2))
    size = obstacles.point.shape[0] + orca.max_neighbors
    work = OrcaWork(np.empty((2 * size, 4), np.float32), np.empty(size, np.int64), np.empty(size, np.float32))
    for b in range(b0, b1):
        m = np.int64(0)  # not 0: see orca_robot_actions
        for i in range(N):
            if human_mask[b, i]:
                pos[m, 0], pos[m, 1] = human_pos[b, i, 0], human_pos[b, i, 1]
                vel[m, 0], vel[m, 1] = human_vel[b, i, 0], human_vel[b, i, 1]
                goal[m, 0], goal[m, 1] = human_goal[b, i, 0], human_goal[b, i, 1]
                rad[m] = sim.human_radius + sim.radius_margin
                spd[m] = crowd.human_speed[b, i]
                idx[m] = i
                m += 1
            else:
                out[b, i, 0] = 0.0
                out[b, i, 1] = 0.0
        nh = m
        if sim.robot_visible:
            pos[m, 0], pos[m, 1] = crowd.robot_pos[b, 0], crowd.robot_pos[b, 1]
            vel[m, 0], vel[m, 1] = crowd.robot_vel[b, 0], crowd.robot_vel[b, 1]
            goal[m, 0], goal[m, 1] = crowd.robot_goal[b, 0], crowd.robot_goal[b, 1]
            rad[m] = sim.robot_radius + sim.radius_margin
            m += 1
        if sim.use_sf:
            sf_velocities(pos, vel, goal, m, segments, sf, res)
        else:
            for k in range(nh):
                # CrowdNav: preferred velocity toward the goal, capped at unit length (not v_pref)
                gx = goal[k, 0] - pos[k, 0]
                gy = goal[k, 1] - pos[k, 1]
                sp = math.sqrt(gx * gx + gy * gy)
                if sp > 1.0:
                    gx /= sp
                    gy /= sp
                vx, vy = orca_velocity(k, pos, vel, rad, m, gx, gy, spd[k], obstacles, orca, work)
                res[k, 0] = vx
                res[k, 1] = vy
        for k in range(nh):
            out[b, idx[k], 0] = res[k, 0]
            out[b, idx[k], 1] = res[k, 1]


@njit(cache=True, parallel=True)
def human_velocities_parallel(crowd, sim, orca, sf, obstacles, segments, num_chunks, out):
    """`human_velocities` over all B rows in `num_chunks` contiguous chunks of environments, one per thread."""
    B = CrowdArrays(*crowd).human_pos.shape[0]
    chunks = max(1, min(B, num_chunks))
    for c in numba.prange(chunks):
        human_velocities(c * B // chunks, (c + 1) * B // chunks, crowd, sim, orca, sf, obstacles, segments, out)


@njit(cache=True)
def orca_robot_actions(crowd, sim, orca, obstacles, work, out):
    """The ORCA robot policy (CrowdNav's `policy/orca.py`): it sees every pedestrian, visible or not.

    Args:
        crowd: `CrowdArrays` fields (plain tuples, as in `human_velocities`).
        sim: `SimConstants` fields (radii, margins, robot_v_pref).
        orca: `OrcaConstants` fields.
        obstacles: `ObstacleArrays` fields of the walls.
        work: `OrcaWork` fields, sized for them.
        out: (B, 2) float64 world-frame velocities.
    """
    crowd, sim, orca = CrowdArrays(*crowd), SimConstants(*sim), OrcaConstants(*orca)
    obstacles, work = ObstacleArrays(*obstacles), OrcaWork(*work)
    human_pos, human_vel, human_mask = crowd.human_pos, crowd.human_vel, crowd.human_mask
    B, N = human_pos.shape[0], human_pos.shape[1]
    pos = np.empty((N + 1, 2))
    vel = np.empty((N + 1, 2))
    rad = np.empty(N + 1)
    for b in range(B):
        # pedestrians first, the robot last: the robot is not its own neighbour, so its row only has to come
        # after theirs to keep their tie order. The count starts as np.int64(0), not 0: type inference would
        # first see `me` as the literal 0 and compile orca_velocity once more for Literal[int](0), which costs
        # as much as the int64 one on a cold cache.
        m = np.int64(0)
        for i in range(N):
            if human_mask[b, i]:
                pos[m, 0], pos[m, 1] = human_pos[b, i, 0], human_pos[b, i, 1]
                vel[m, 0], vel[m, 1] = human_vel[b, i, 0], human_vel[b, i, 1]
                rad[m] = sim.human_radius + sim.radius_margin + sim.robot_safety_space
                m += 1
        pos[m, 0], pos[m, 1] = crowd.robot_pos[b, 0], crowd.robot_pos[b, 1]
        vel[m, 0], vel[m, 1] = crowd.robot_vel[b, 0], crowd.robot_vel[b, 1]
        rad[m] = sim.robot_radius + sim.radius_margin + sim.robot_safety_space
        me = m
        m += 1
        gx = crowd.robot_goal[b, 0] - crowd.robot_pos[b, 0]
        gy = crowd.robot_goal[b, 1] - crowd.robot_pos[b, 1]
        sp = math.sqrt(gx * gx + gy * gy)
        if sp > 1.0:
            gx /= sp
            gy /= sp
        vx, vy = orca_velocity(me, pos, vel, rad, m, gx, gy, sim.robot_v_pref, obstacles, orca, work)
        out[b, 0] = vx
        out[b, 1] = vy


@njit(cache=True)
def reward_and_outcome(crowd, robot_step_vel, segments, sim, reward, outcome, collision_kind, dmin_out, danger):
    """CrowdNav's checks in its order: timeout, collision, success, discomfort.

    The collision test is the closest approach over the step of each pedestrian's *previous* velocity against
    the robot's commanded velocity (not the post-step positions); walls are tested on the robot's swept
    segment. `sim.discomfort_scale` is 0.5 * dt by default (the code the paper ran), 0.5 for the paper's Eq. 1.

    Args:
        crowd: `CrowdArrays` fields at the start of the step (a plain tuple, as in `human_velocities`).
        robot_step_vel: (B, 2) float64 velocity the robot executes this step.
        segments: (S, 2, 2) float64 wall edges.
        sim: `SimConstants` fields.
        reward, outcome, collision_kind, dmin_out, danger: (B,) outputs, float64, int8, int8, float64, bool.
    """
    crowd, sim = CrowdArrays(*crowd), SimConstants(*sim)
    time, robot_pos, robot_goal = crowd.time, crowd.robot_pos, crowd.robot_goal
    human_pos, human_vel, human_mask = crowd.human_pos, crowd.human_vel, crowd.human_mask
    dt, robot_radius, human_radius = sim.dt, sim.robot_radius, sim.human_radius
    discomfort_dist = sim.discomfort_dist
    B, N = human_pos.shape[0], human_pos.shape[1]
    for b in range(B):
        rx, ry = robot_pos[b, 0], robot_pos[b, 1]
        ax, ay = robot_step_vel[b, 0], robot_step_vel[b, 1]
        dmin = np.inf
        hit = COL_NONE
        for i in range(N):
            if not human_mask[b, i]:
                continue
            px = human_pos[b, i, 0] - rx
            py = human_pos[b, i, 1] - ry
            ex = px + (human_vel[b, i, 0] - ax) * dt
            ey = py + (human_vel[b, i, 1] - ay) * dt
            d = point_to_segment_dist(px, py, ex, ey, 0.0, 0.0) - human_radius - robot_radius
            if d < 0.0:
                hit = COL_HUMAN
                dmin = d
                break
            if d < dmin:
                dmin = d
        if hit == COL_NONE:
            nx, ny = rx + ax * dt, ry + ay * dt
            for s in range(segments.shape[0]):
                d = segment_segment_dist(rx, ry, nx, ny, segments[s, 0, 0], segments[s, 0, 1],
                                         segments[s, 1, 0], segments[s, 1, 1])
                if d < robot_radius:
                    hit = COL_WALL
                    break
        gx = rx + ax * dt - robot_goal[b, 0]
        gy = ry + ay * dt - robot_goal[b, 1]
        reached = math.sqrt(gx * gx + gy * gy) < robot_radius
        dmin_out[b] = dmin
        danger[b] = False
        collision_kind[b] = COL_NONE
        if time[b] >= sim.time_limit - 1.0:
            reward[b] = 0.0
            outcome[b] = TIMEOUT
        elif hit != COL_NONE:
            reward[b] = sim.collision_penalty
            outcome[b] = COLLISION
            collision_kind[b] = hit
        elif reached:
            reward[b] = sim.success_reward
            outcome[b] = SUCCESS
        elif dmin < discomfort_dist:
            reward[b] = (dmin - discomfort_dist) * sim.discomfort_scale
            outcome[b] = RUNNING
            danger[b] = True
        else:
            reward[b] = 0.0
            outcome[b] = RUNNING


@njit(cache=True)
def transition(crowd, robot_step_vel, new_theta, new_human_vel, dt):
    """Integrate one step in place: p += v_new * dt for robot and pedestrians, then time += dt.

    The companion target's position before the move becomes `target_prev_pos` (p^i_{t-1} of Algorithm 3).
    Writes into the arrays of `crowd` (`CrowdArrays` fields, the `CrowdState`'s own arrays) rather than new
    ones: a step then allocates nothing of size B x N.
    """
    crowd = CrowdArrays(*crowd)
    robot_pos, robot_vel, robot_theta, time = crowd.robot_pos, crowd.robot_vel, crowd.robot_theta, crowd.time
    human_pos, human_vel, human_mask = crowd.human_pos, crowd.human_vel, crowd.human_mask
    target, target_prev_pos = crowd.target, crowd.target_prev_pos
    B, N = human_pos.shape[0], human_pos.shape[1]
    for b in range(B):
        if target[b] >= 0:
            target_prev_pos[b, 0] = human_pos[b, target[b], 0]
            target_prev_pos[b, 1] = human_pos[b, target[b], 1]
        robot_pos[b, 0] += robot_step_vel[b, 0] * dt
        robot_pos[b, 1] += robot_step_vel[b, 1] * dt
        robot_vel[b, 0] = robot_step_vel[b, 0]
        robot_vel[b, 1] = robot_step_vel[b, 1]
        robot_theta[b] = new_theta[b]
        for i in range(N):
            if human_mask[b, i]:
                human_pos[b, i, 0] += new_human_vel[b, i, 0] * dt
                human_pos[b, i, 1] += new_human_vel[b, i, 1] * dt
                human_vel[b, i, 0] = new_human_vel[b, i, 0]
                human_vel[b, i, 1] = new_human_vel[b, i, 1]
        time[b] += dt


@njit(cache=True)
def observe(crowd, segments, robot_out, humans_out, wall_out):
    """Policy features: robot (B, 5) and pedestrians (B, N, 4), world-aligned and robot-centred.

    `crowd` holds the `CrowdArrays` fields (a plain tuple); `wall_out` (B, 2) gets the nearest wall point.
    """
    crowd = CrowdArrays(*crowd)
    robot_pos, robot_vel, robot_goal = crowd.robot_pos, crowd.robot_vel, crowd.robot_goal
    human_pos, human_vel, human_mask = crowd.human_pos, crowd.human_vel, crowd.human_mask
    B, N = human_pos.shape[0], human_pos.shape[1]
    for b in range(B):
        rx, ry = robot_pos[b, 0], robot_pos[b, 1]
        vx, vy = robot_vel[b, 0], robot_vel[b, 1]
        robot_out[b, 0] = robot_goal[b, 0] - rx
        robot_out[b, 1] = robot_goal[b, 1] - ry
        robot_out[b, 2] = vx
        robot_out[b, 3] = vy
        robot_out[b, 4] = crowd.robot_theta[b]
        for i in range(N):
            if human_mask[b, i]:
                humans_out[b, i, 0] = human_pos[b, i, 0] - rx
                humans_out[b, i, 1] = human_pos[b, i, 1] - ry
                humans_out[b, i, 2] = human_vel[b, i, 0] - vx
                humans_out[b, i, 3] = human_vel[b, i, 1] - vy
            else:
                for f in range(4):
                    humans_out[b, i, f] = 0.0
        wx, wy = nearest_wall_point(rx, ry, segments)
        wall_out[b, 0] = wx
        wall_out[b, 1] = wy
