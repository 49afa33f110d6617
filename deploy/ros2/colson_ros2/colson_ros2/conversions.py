"""Pure conversions between ROS 2 messages and the arrays a colson policy takes; no rclpy import.

Messages are read and written by attribute only, so the node passes real nav_msgs / geometry_msgs / std_msgs
objects and the tests pass plain stand-ins.

Frames (REP 103 / REP 105):

- world: the fixed frame of the odometry (`odom` or `map`), metres. Pedestrians, goal, walls and companion
  target are expected in it; nothing here looks up TF.
- body: the robot's base frame, x forward, y left. nav_msgs/Odometry gives its twist in this frame
  (`child_frame_id`), and cmd_vel is read in it.
- policy: the world frame turned so that the goal, seen from where the robot stood when the goal arrived, lies
  along +y. The simulator's episodes always start that way (robot at (0, -r), goal at (0, r)) and the policies'
  features are world-aligned rather than egocentric, so this keeps what they see close to what they learned.

Angles are radians, counter-clockwise; `rotate(v, a)` turns vectors by +a.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class RobotState(NamedTuple):
    """Robot pose and velocity in the world frame."""

    px: float
    py: float
    vx: float
    vy: float
    yaw: float


def yaw_from_quaternion(q) -> float:
    """Heading about +z of a geometry_msgs/Quaternion (x, y, z, w); roll and pitch are ignored."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def rotate(v, angle: float) -> np.ndarray:
    """Turn (..., 2) vectors by `angle` (counter-clockwise)."""
    v = np.asarray(v, dtype=np.float64)
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def odometry_to_state(msg) -> RobotState:
    """nav_msgs/Odometry -> world-frame pose and velocity.

    The twist is in the body frame (the message's child frame), so it is turned by the yaw into the world
    frame; a holonomic base reports a lateral linear.y there.
    """
    p = msg.pose.pose.position
    yaw = yaw_from_quaternion(msg.pose.pose.orientation)
    t = msg.twist.twist.linear
    vx, vy = rotate((t.x, t.y), yaw)
    return RobotState(float(p.x), float(p.y), float(vx), float(vy), yaw)


def pose_array_to_positions(msg) -> np.ndarray:
    """geometry_msgs/PoseArray -> (N, 2) pedestrian positions; orientations are ignored."""
    return np.array([(p.position.x, p.position.y) for p in msg.poses], dtype=np.float64).reshape(-1, 2)


def point_of(msg) -> np.ndarray:
    """(x, y) of a geometry_msgs PoseStamped, Pose, PointStamped or Point."""
    if hasattr(msg, "pose"):
        msg = msg.pose
    if hasattr(msg, "position"):
        msg = msg.position
    elif hasattr(msg, "point"):
        msg = msg.point
    return np.array([msg.x, msg.y], dtype=np.float64)


def stamp_seconds(header) -> float | None:
    """A header's stamp in seconds, or None when it is unset (zero), as hand-made test messages leave it."""
    s = header.stamp.sec + 1e-9 * header.stamp.nanosec
    return s if s > 0 else None


def walls_from_flat(values) -> np.ndarray:
    """Flat [x1, y1, x2, y2, ...] (std_msgs/Float32MultiArray data or a parameter) -> (S, 2, 2) segments.

    Raises:
        ValueError: a length that is not a multiple of 4, or a non-finite value.
    """
    a = np.asarray(list(values), dtype=np.float64)
    if a.size % 4:
        raise ValueError(f"walls are segments x1 y1 x2 y2, so their length must be a multiple of 4; got {a.size}")
    if not np.isfinite(a).all():
        raise ValueError("wall coordinates must be finite")
    return a.reshape(-1, 2, 2)  # (S, 2, 2)


def nearest_wall_point(p, segments) -> np.ndarray:
    """Nearest point to `p` (2,) over all segments (S, 2, 2), the p^w of the wall guidance; NaN when S == 0."""
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    if len(segs) == 0:
        return np.full(2, np.nan)
    a, e = segs[:, 0], segs[:, 1] - segs[:, 0]  # (S, 2)
    den = (e * e).sum(-1)
    u = np.where(den > 0, ((np.asarray(p) - a) * e).sum(-1) / np.where(den > 0, den, 1.0), 0.0)
    q = a + np.clip(u, 0.0, 1.0)[:, None] * e  # (S, 2) nearest point of each segment
    return q[np.argmin(((q - p) ** 2).sum(-1))]


def estimate_velocities(prev_pos, pos, dt: float, max_speed: float) -> np.ndarray:
    """Finite-difference velocities of untracked detections, matching each to the nearest previous one.

    PoseArray carries neither identities nor velocities, and trackers may reorder their output, so pairs are
    matched greedily by distance (closest first), each previous detection used once, and only within
    `max_speed * dt`. A detection left unmatched (a new pedestrian) gets velocity 0.

    Args:
        prev_pos: (M, 2) positions of the previous message.
        pos: (N, 2) positions now.
        dt: seconds between the two.
        max_speed: fastest plausible pedestrian (m/s), the matching gate.

    Returns:
        (N, 2) velocities (m/s), world frame.
    """
    pos, prev_pos = np.asarray(pos, float).reshape(-1, 2), np.asarray(prev_pos, float).reshape(-1, 2)
    vel = np.zeros_like(pos)
    if dt <= 0 or len(pos) == 0 or len(prev_pos) == 0:
        return vel
    d = np.linalg.norm(pos[:, None] - prev_pos[None], axis=-1)  # (N, M)
    used_now, used_prev = set(), set()
    for flat in np.argsort(d, axis=None, kind="stable"):  # closest pairs first
        i, j = divmod(int(flat), d.shape[1])
        if d[i, j] > max_speed * dt:
            break
        if i not in used_now and j not in used_prev:
            vel[i] = (pos[i] - prev_pos[j]) / dt
            used_now.add(i)
            used_prev.add(j)
    return vel


def goal_frame_angle(robot_xy, goal_xy) -> float:
    """Rotation that takes the world frame to the policy frame: the robot-to-goal direction onto +y."""
    dx, dy = np.asarray(goal_xy, float) - np.asarray(robot_xy, float)
    if dx == 0 and dy == 0:
        return 0.0
    return math.pi / 2 - math.atan2(dy, dx)


def clip_speed(v, v_max: float) -> np.ndarray:
    """Scale (2,) `v` down radially so that |v| <= v_max (direction kept)."""
    v = np.asarray(v, dtype=np.float64)
    n = float(np.hypot(v[0], v[1]))
    return v * (v_max / n) if n > v_max else v


def world_to_body(v_world, yaw: float) -> np.ndarray:
    """World-frame velocity -> body frame (x forward, y left), as cmd_vel wants it."""
    return rotate(v_world, -yaw)


def fill_twist(msg, vx: float = 0.0, vy: float = 0.0):
    """Set a geometry_msgs/Twist to a planar body-frame velocity; every other component 0 (heading held)."""
    msg.linear.x, msg.linear.y, msg.linear.z = float(vx), float(vy), 0.0
    msg.angular.x, msg.angular.y, msg.angular.z = 0.0, 0.0, 0.0
    return msg
