"""Slow, obvious numpy twins of the step kernels (test oracles only)."""

import numpy as np


def point_to_segment_dist(a, b, p):
    ab = b - a
    if not ab.any():
        return float(np.linalg.norm(p - a))
    u = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(a + u * ab - p))


def reward_and_outcome(time, robot_pos, action, goal, human_pos, human_vel, p):
    """CrowdNav's crowd_sim.step checks, one environment, written as plainly as possible."""
    dmin = np.inf
    collision = False
    for hp, hv in zip(human_pos, human_vel):
        rel = hp - robot_pos
        end = rel + (hv - action) * p.dt
        d = point_to_segment_dist(rel, end, np.zeros(2)) - p.human_radius - p.robot_radius
        if d < 0:
            collision = True
            break
        dmin = min(dmin, d)
    reached = np.linalg.norm(robot_pos + action * p.dt - goal) < p.robot_radius
    if time >= p.time_limit - 1:
        return 0.0, "timeout"
    if collision:
        return -0.25, "collision"
    if reached:
        return 1.0, "success"
    if dmin < p.discomfort_dist:
        return (dmin - p.discomfort_dist) * 0.5 * p.dt, "danger"
    return 0.0, "running"


def observe(robot_pos, robot_vel, theta, goal, human_pos, human_vel):
    robot = np.concatenate([goal - robot_pos, robot_vel, [theta]])
    humans = np.concatenate([human_pos - robot_pos, human_vel - robot_vel], axis=1)
    return robot, humans
