"""Compiled kernels of one crowd step, over whole batches.

Each kernel loops explicitly over environments b and pedestrians i. The step is split the way Gymnasium's
functional environments are: `human_velocities` (the pedestrians' policies, from the state at the start of the
step), `reward_and_outcome` (CrowdNav's checks, in its order), `transition` (integration), and `observe`.
Slow numpy twins of these live in tests/sim/reference.py.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit

from colson.sim.orca import orca_velocity
from colson.sim.social_force import sf_velocities

RUNNING, SUCCESS, COLLISION, TIMEOUT = 0, 1, 2, 3
COL_NONE, COL_HUMAN, COL_WALL = 0, 1, 2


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
def clip_actions(actions, v_pref, max_rotation, holonomic, out):
    """Bound actions: holonomic speeds radially to v_pref; unicycle speed to [-v_pref, v_pref], rotation to +-max.

    Raises on a non-finite action rather than letting NaN run into the crowd.
    """
    for b in range(actions.shape[0]):
        ax, ay = actions[b, 0], actions[b, 1]
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError("actions must be finite; got NaN or inf")
        if holonomic:
            speed = math.sqrt(ax * ax + ay * ay)
            if speed > v_pref:
                ax = ax / speed * v_pref
                ay = ay / speed * v_pref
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
def _human_velocities_rows(b0, b1, human_pos, human_vel, human_goal, human_mask, robot_pos, robot_vel,
                           robot_goal, robot_visible, use_sf, human_radius, robot_radius, human_speed,
                     radius_margin, neighbor_dist, max_neighbors, time_horizon, time_horizon_obst, dt,
                     obst_point, obst_dir, obst_next, obst_prev, obst_convex, obst_tree, segments,
                     sf_tau, sf_u0, sf_v0, sf_sigma, sf_cap, sf_cos_half_fov, sf_out_weight, sf_h,
                     sf_wall_u0, sf_wall_range, out):
    """Rows b0..b1-1 of `human_velocities`, with their own scratch buffers."""
    N = human_pos.shape[1]
    pos = np.empty((N + 1, 2))
    vel = np.empty((N + 1, 2))
    goal = np.empty((N + 1, 2))
    rad = np.empty(N + 1)
    spd = np.empty(N + 1)
    idx = np.empty(N + 1, np.int64)
    res = np.empty((N + 1, 2))
    size = obst_point.shape[0] + max_neighbors
    work_lines = np.empty((2 * size, 4), np.float32)
    work_idx = np.empty(size, np.int64)
    work_dist = np.empty(size, np.float32)
    for b in range(b0, b1):
        m = 0
        for i in range(N):
            if human_mask[b, i]:
                pos[m, 0], pos[m, 1] = human_pos[b, i, 0], human_pos[b, i, 1]
                vel[m, 0], vel[m, 1] = human_vel[b, i, 0], human_vel[b, i, 1]
                goal[m, 0], goal[m, 1] = human_goal[b, i, 0], human_goal[b, i, 1]
                rad[m] = human_radius + radius_margin
                spd[m] = human_speed[b, i]
                idx[m] = i
                m += 1
            else:
                out[b, i, 0] = 0.0
                out[b, i, 1] = 0.0
        nh = m
        if robot_visible:
            pos[m, 0], pos[m, 1] = robot_pos[b, 0], robot_pos[b, 1]
            vel[m, 0], vel[m, 1] = robot_vel[b, 0], robot_vel[b, 1]
            goal[m, 0], goal[m, 1] = robot_goal[b, 0], robot_goal[b, 1]
            rad[m] = robot_radius + radius_margin
            m += 1
        if use_sf:
            sf_velocities(pos, vel, goal, m, segments, sf_tau, sf_u0, sf_v0, sf_sigma, sf_cap,
                          sf_cos_half_fov, sf_out_weight, sf_h, sf_wall_u0, sf_wall_range, dt, res)
        else:
            for k in range(nh):
                # CrowdNav: preferred velocity toward the goal, capped at unit length (not v_pref)
                gx = goal[k, 0] - pos[k, 0]
                gy = goal[k, 1] - pos[k, 1]
                sp = math.sqrt(gx * gx + gy * gy)
                if sp > 1.0:
                    gx /= sp
                    gy /= sp
                vx, vy = orca_velocity(k, pos, vel, rad, m, gx, gy, spd[k], obst_point, obst_dir,
                                       obst_next, obst_prev, obst_convex, obst_tree, neighbor_dist,
                                       max_neighbors, time_horizon, time_horizon_obst, dt, work_lines,
                                       work_idx, work_dist)
                res[k, 0] = vx
                res[k, 1] = vy
        for k in range(nh):
            out[b, idx[k], 0] = res[k, 0]
            out[b, idx[k], 1] = res[k, 1]


@njit(cache=True)
def human_velocities(human_pos, human_vel, human_goal, human_mask, robot_pos, robot_vel, robot_goal,
                     robot_visible, use_sf, human_radius, robot_radius, human_speed,
                     radius_margin, neighbor_dist, max_neighbors, time_horizon, time_horizon_obst, dt,
                     obst_point, obst_dir, obst_next, obst_prev, obst_convex, obst_tree, segments,
                     sf_tau, sf_u0, sf_v0, sf_sigma, sf_cap, sf_cos_half_fov, sf_out_weight, sf_h,
                     sf_wall_u0, sf_wall_range, out):
    """New pedestrian velocities (B, N, 2) from the state at the start of the step.

    Agents are the pedestrians in index order, then the robot when it is visible (for ORCA the order only
    breaks ties; for social force it is the model's summation order). The robot enters with its last velocity.
    `human_speed` (B, N) is each pedestrian's ORCA maximum speed (v_pref; the companion target walks slower).
    """
    _human_velocities_rows(0, human_pos.shape[0], human_pos, human_vel, human_goal, human_mask, robot_pos, robot_vel,
                           robot_goal, robot_visible, use_sf, human_radius, robot_radius, human_speed, radius_margin,
                           neighbor_dist, max_neighbors, time_horizon, time_horizon_obst, dt, obst_point, obst_dir,
                           obst_next, obst_prev, obst_convex, obst_tree, segments, sf_tau, sf_u0, sf_v0, sf_sigma,
                           sf_cap, sf_cos_half_fov, sf_out_weight, sf_h, sf_wall_u0, sf_wall_range, out)


@njit(cache=True, parallel=True)
def human_velocities_parallel(human_pos, human_vel, human_goal, human_mask, robot_pos, robot_vel, robot_goal,
                              robot_visible, use_sf, human_radius, robot_radius, human_speed,
                              radius_margin, neighbor_dist, max_neighbors, time_horizon, time_horizon_obst, dt,
                              obst_point, obst_dir, obst_next, obst_prev, obst_convex, obst_tree, segments,
                              sf_tau, sf_u0, sf_v0, sf_sigma, sf_cap, sf_cos_half_fov, sf_out_weight, sf_h,
                              sf_wall_u0, sf_wall_range, num_chunks, out):
    """`human_velocities` over `num_chunks` contiguous chunks of environments, one per thread."""
    B = human_pos.shape[0]
    chunks = max(1, min(B, num_chunks))
    for c in numba.prange(chunks):
        _human_velocities_rows(c * B // chunks, (c + 1) * B // chunks, human_pos, human_vel, human_goal, human_mask,
                               robot_pos, robot_vel, robot_goal, robot_visible, use_sf, human_radius, robot_radius,
                               human_speed, radius_margin, neighbor_dist, max_neighbors, time_horizon,
                               time_horizon_obst, dt, obst_point, obst_dir, obst_next, obst_prev, obst_convex,
                               obst_tree, segments, sf_tau, sf_u0, sf_v0, sf_sigma, sf_cap, sf_cos_half_fov,
                               sf_out_weight, sf_h, sf_wall_u0, sf_wall_range, out)


@njit(cache=True)
def orca_robot_actions(human_pos, human_vel, human_mask, robot_pos, robot_vel, robot_goal, human_radius,
                       robot_radius, robot_v_pref, radius_margin, safety_space, neighbor_dist, max_neighbors,
                       time_horizon, time_horizon_obst, dt, obst_point, obst_dir, obst_next, obst_prev,
                       obst_convex, obst_tree, work_lines, work_idx, work_dist, out):
    """The ORCA robot policy (CrowdNav's `policy/orca.py`): it sees every pedestrian, visible or not."""
    B, N = human_pos.shape[0], human_pos.shape[1]
    pos = np.empty((N + 1, 2))
    vel = np.empty((N + 1, 2))
    rad = np.empty(N + 1)
    for b in range(B):
        # pedestrians first, the robot last: the robot is not its own neighbour, so its row only has to come
        # after theirs to keep their tie order, and a runtime index keeps numba from specialising on a literal
        m = 0
        for i in range(N):
            if human_mask[b, i]:
                pos[m, 0], pos[m, 1] = human_pos[b, i, 0], human_pos[b, i, 1]
                vel[m, 0], vel[m, 1] = human_vel[b, i, 0], human_vel[b, i, 1]
                rad[m] = human_radius + radius_margin + safety_space
                m += 1
        pos[m, 0], pos[m, 1] = robot_pos[b, 0], robot_pos[b, 1]
        vel[m, 0], vel[m, 1] = robot_vel[b, 0], robot_vel[b, 1]
        rad[m] = robot_radius + radius_margin + safety_space
        me = m
        m += 1
        gx = robot_goal[b, 0] - robot_pos[b, 0]
        gy = robot_goal[b, 1] - robot_pos[b, 1]
        sp = math.sqrt(gx * gx + gy * gy)
        if sp > 1.0:
            gx /= sp
            gy /= sp
        vx, vy = orca_velocity(me, pos, vel, rad, m, gx, gy, robot_v_pref, obst_point, obst_dir, obst_next,
                               obst_prev, obst_convex, obst_tree, neighbor_dist, max_neighbors, time_horizon,
                               time_horizon_obst, dt, work_lines, work_idx, work_dist)
        out[b, 0] = vx
        out[b, 1] = vy


@njit(cache=True)
def reward_and_outcome(time, robot_pos, robot_step_vel, robot_goal, human_pos, human_vel, human_mask, segments,
                       dt, time_limit, robot_radius, human_radius, discomfort_dist, discomfort_scale,
                       success_reward, collision_penalty, reward, outcome, collision_kind, dmin_out, danger):
    """CrowdNav's checks in its order: timeout, collision, success, discomfort.

    The collision test is the closest approach over the step of each pedestrian's *previous* velocity against
    the robot's commanded velocity (not the post-step positions); walls are tested on the robot's swept
    segment. `discomfort_scale` is 0.5 * dt by default (the code the paper ran), 0.5 for the paper's Eq. 1.
    """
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
        if time[b] >= time_limit - 1.0:
            reward[b] = 0.0
            outcome[b] = TIMEOUT
        elif hit != COL_NONE:
            reward[b] = collision_penalty
            outcome[b] = COLLISION
            collision_kind[b] = hit
        elif reached:
            reward[b] = success_reward
            outcome[b] = SUCCESS
        elif dmin < discomfort_dist:
            reward[b] = (dmin - discomfort_dist) * discomfort_scale
            outcome[b] = RUNNING
            danger[b] = True
        else:
            reward[b] = 0.0
            outcome[b] = RUNNING


@njit(cache=True)
def transition(robot_pos, robot_vel, robot_theta, robot_step_vel, new_theta, human_pos, human_vel, human_mask,
               new_human_vel, time, dt):
    """Integrate one step in place: p += v_new * dt for robot and pedestrians, then time += dt."""
    B, N = human_pos.shape[0], human_pos.shape[1]
    for b in range(B):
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
def observe(robot_pos, robot_vel, robot_theta, robot_goal, human_pos, human_vel, human_mask, segments,
            robot_out, humans_out, wall_out):
    """Policy features: robot (B, 5) and pedestrians (B, N, 4), world-aligned and robot-centred."""
    B, N = human_pos.shape[0], human_pos.shape[1]
    for b in range(B):
        rx, ry = robot_pos[b, 0], robot_pos[b, 1]
        vx, vy = robot_vel[b, 0], robot_vel[b, 1]
        robot_out[b, 0] = robot_goal[b, 0] - rx
        robot_out[b, 1] = robot_goal[b, 1] - ry
        robot_out[b, 2] = vx
        robot_out[b, 3] = vy
        robot_out[b, 4] = robot_theta[b]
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
