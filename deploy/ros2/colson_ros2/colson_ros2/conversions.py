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

Every conversion of an input checks it and raises `InvalidInput`, naming the field, for a NaN or infinite
value, a quaternion of zero norm, a point farther than `MAX_COORDINATE` from the world origin, or a speed
beyond `MAX_SPEED`: nothing non-finite or absurd reaches the policy, which turns coordinates of 1e30 into NaN
velocities.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

MAX_COORDINATE = 1e4
"""Largest distance (m) from the world origin of any input point, in the plane (and largest |z|): a site
20 km across. A point beyond it is a broken sensor or a wrong unit, not a place. The policies were trained
within about 10 m and stay finite out to 1e6 m, but coordinates of 1e30 overflow their float32 arithmetic into
NaN actions, and colson's own observation check takes no coordinate beyond 1e4 m. The bound is on the distance
rather than on each coordinate because the node turns the world about its origin into the policy frame
(`goal_frame_angle`): a distance survives the turn, a bound on x and y would grow by up to sqrt(2)."""
MAX_SPEED = 100.0
"""Largest |component| (m/s) of the odometry's linear velocity accepted; the policies' features are relative
velocities of pedestrians walking at about 1 m/s."""
MIN_QUATERNION_NORM = 1e-6
"""A quaternion shorter than this is no rotation (drivers that leave the orientation unset send (0, 0, 0, 0));
any longer one is normalised, so that its yaw is the rotation it stands for."""


class InvalidInput(ValueError):
    """An input the node refuses: a NaN or infinite value, a zero quaternion, or a value beyond its bound."""


def checked(name: str, value, bound: float = math.inf, unit: str = "m") -> float:
    """`value` as a float.

    Raises:
        InvalidInput: naming `name`, when the value is NaN or infinite or |value| > bound.
    """
    v = float(value)
    if not math.isfinite(v):
        raise InvalidInput(f"{name} is {v}, not a finite number")
    if abs(v) > bound:
        raise InvalidInput(f"|{name}| = {abs(v):g} {unit} exceeds the bound of {bound:g} {unit}")
    return v


def checked_array(name: str, values, bound: float = math.inf, unit: str = "m") -> np.ndarray:
    """`values` as a float64 array (a copy), checked element by element as `checked` does.

    Raises:
        InvalidInput: naming the first bad element, e.g. ``pedestrians[1, 0] is nan, not a finite number``.
    """
    a = np.array(values, dtype=np.float64)
    bad = ~(np.abs(a) <= bound)  # NaN compares False, so it is bad too
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        checked(f"{name}[{', '.join(map(str, index))}]" if index else name, a[index], bound, unit)
    return a


def checked_points(name: str, values, bound: float = MAX_COORDINATE) -> np.ndarray:
    """(..., 2) planar points as a float64 array (a copy), each coordinate finite and each point at most
    `bound` from the origin.

    Raises:
        InvalidInput: naming the first bad coordinate or point, e.g.
            ``goal (9000, 9000) is 12727.9 m from the origin, beyond the bound of 10000 m``.
    """
    a = checked_array(name, values, bound)
    d = np.hypot(a[..., 0], a[..., 1])  # (...,)
    if (d > bound).any():
        index = tuple(int(i) for i in np.argwhere(d > bound)[0])
        where = f"{name}[{', '.join(map(str, index))}]" if index else name
        x, y = a[index]
        raise InvalidInput(f"{where} ({x:g}, {y:g}) is {d[index]:g} m from the origin, beyond the bound of "
                           f"{bound:g} m")
    return a


class RobotState(NamedTuple):
    """Robot pose and velocity in the world frame."""

    px: float
    py: float
    vx: float
    vy: float
    yaw: float


def yaw_from_quaternion(q, name: str = "orientation") -> float:
    """Heading about +z of a geometry_msgs/Quaternion (x, y, z, w); roll and pitch are ignored.

    Raises:
        InvalidInput: a non-finite component, or a norm below `MIN_QUATERNION_NORM`.
    """
    x, y, z, w = (checked(f"{name}.{k}", getattr(q, k)) for k in "xyzw")
    norm = math.hypot(x, y, z, w)  # scaled inside, so that 1e300 components do not overflow
    if norm < MIN_QUATERNION_NORM:
        raise InvalidInput(f"{name} ({x:g}, {y:g}, {z:g}, {w:g}) has zero norm, so it is no rotation")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotate(v, angle: float) -> np.ndarray:
    """Turn (..., 2) vectors by `angle` (counter-clockwise)."""
    v = np.asarray(v, dtype=np.float64)
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def odometry_to_state(msg) -> RobotState:
    """nav_msgs/Odometry -> world-frame pose and velocity.

    The twist is in the body frame (the message's child frame), so it is turned by the yaw into the world
    frame; a holonomic base reports a lateral linear.y there. The covariances are not read.

    Raises:
        InvalidInput: a NaN or infinite value anywhere in the pose or twist, a zero quaternion, a position
            beyond `MAX_COORDINATE` or a linear velocity component beyond `MAX_SPEED`.
    """
    pose, twist = msg.pose.pose, msg.twist.twist
    px, py, _ = (checked(f"pose.pose.position.{k}", getattr(pose.position, k), MAX_COORDINATE) for k in "xyz")
    checked_points("pose.pose.position", (px, py))
    yaw = yaw_from_quaternion(pose.orientation, "pose.pose.orientation")
    vx, vy, _ = (checked(f"twist.twist.linear.{k}", getattr(twist.linear, k), MAX_SPEED, "m/s") for k in "xyz")
    for k in "xyz":
        checked(f"twist.twist.angular.{k}", getattr(twist.angular, k), unit="rad/s")
    vx, vy = rotate((vx, vy), yaw)
    return RobotState(px, py, float(vx), float(vy), yaw)


def pose_array_to_positions(msg) -> np.ndarray:
    """geometry_msgs/PoseArray -> (N, 2) pedestrian positions; orientations are ignored (and not checked:
    detectors without a heading leave them zero).

    Raises:
        InvalidInput: a position coordinate of any pose NaN or infinite, or a position beyond `MAX_COORDINATE`;
            one bad detection refuses the whole message, since the crowd would be seen with a pedestrian missing.
    """
    xyz = [(p.position.x, p.position.y, p.position.z) for p in msg.poses]
    for i, point in enumerate(xyz):
        for k, v in zip("xyz", point):
            checked(f"poses[{i}].position.{k}", v, MAX_COORDINATE)
        checked_points(f"poses[{i}].position", point[:2])
    return np.array(xyz, dtype=np.float64).reshape(-1, 3)[:, :2]  # (N, 2)


def point_of(msg) -> np.ndarray:
    """(x, y) of a geometry_msgs PoseStamped, Pose, PointStamped or Point.

    Raises:
        InvalidInput: x, y (or z, where there is one) NaN or infinite, or the point beyond `MAX_COORDINATE`.
    """
    name = ""
    if hasattr(msg, "pose"):
        msg, name = msg.pose, "pose."
    if hasattr(msg, "position"):
        msg, name = msg.position, name + "position."
    elif hasattr(msg, "point"):
        msg, name = msg.point, name + "point."
    if hasattr(msg, "z"):
        checked(name + "z", msg.z, MAX_COORDINATE)
    xy = [checked(name + k, getattr(msg, k), MAX_COORDINATE) for k in "xy"]
    return checked_points(name.rstrip(".") or "point", xy)


def stamp_seconds(header) -> float | None:
    """A header's stamp in seconds, or None when it is unset (zero), as hand-made test messages leave it."""
    s = header.stamp.sec + 1e-9 * header.stamp.nanosec
    return s if s > 0 else None


def walls_from_flat(values) -> np.ndarray:
    """Flat [x1, y1, x2, y2, ...] (std_msgs/Float32MultiArray data or a parameter) -> (S, 2, 2) segments.

    Raises:
        InvalidInput: a length that is not a multiple of 4, a value NaN or infinite, or an end beyond
            `MAX_COORDINATE`.
    """
    a = np.asarray(list(values), dtype=np.float64)
    if a.size % 4:
        raise InvalidInput(f"walls are segments x1 y1 x2 y2, so their length must be a multiple of 4; got {a.size}")
    checked_array("walls", a, MAX_COORDINATE)  # names the flat index, as the message holds it
    return checked_points("walls", a.reshape(-1, 2, 2))  # (S, 2, 2)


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
    """Scale (2,) `v` down radially so that |v| <= v_max (direction kept); a NaN or infinite `v` gives zero,
    since a non-finite command must stop the robot rather than reach it."""
    v = np.asarray(v, dtype=np.float64)
    if not np.isfinite(v).all():
        return np.zeros_like(v)
    n = float(np.hypot(v[0], v[1]))
    return v * (v_max / n) if n > v_max else v


def world_to_body(v_world, yaw: float) -> np.ndarray:
    """World-frame velocity -> body frame (x forward, y left), as cmd_vel wants it."""
    return rotate(v_world, -yaw)


class Track(NamedTuple):
    """One tracked pedestrian, world frame."""

    id: str
    position: np.ndarray
    """(2,) m."""
    velocity: np.ndarray
    """(2,) m/s."""


def odometry_to_track(msg) -> Track | None:
    """nav_msgs/Odometry as one pedestrian track: `child_frame_id` is the pedestrian's ID, `pose.pose.position`
    its position and `twist.twist.linear` its velocity, both in the world frame (`header.frame_id`). The twist
    is not in a body frame as REP 105 has it for a robot: a tracked pedestrian has none, and trackers estimate
    velocities in their fixed frame. Orientation and angular velocity are not read.

    Returns:
        The track, or None for a heartbeat (an empty `child_frame_id`): "this update is complete", which keeps
        the pedestrian input fresh when nobody is tracked.

    Raises:
        InvalidInput: a position coordinate or linear velocity component NaN or infinite, a position beyond
            `MAX_COORDINATE` or a velocity component beyond `MAX_SPEED`.
    """
    track_id = str(msg.child_frame_id)
    if not track_id:
        return None
    pose, twist = msg.pose.pose, msg.twist.twist
    xyz = [checked(f"pose.pose.position.{k}", getattr(pose.position, k), MAX_COORDINATE) for k in "xyz"]
    vel = [checked(f"twist.twist.linear.{k}", getattr(twist.linear, k), MAX_SPEED, "m/s") for k in "xyz"]
    return Track(track_id, checked_points("pose.pose.position", xyz[:2]), np.array(vel[:2]))


KINEMATICS = ("holonomic", "unicycle")
"""Robot kinematics a policy can be trained with (colson's `SimParams.kinematics`)."""


class BodyTwist(NamedTuple):
    """A planar command in the body frame, as cmd_vel carries it."""

    vx: float
    """linear.x, forward (m/s)."""
    vy: float
    """linear.y, left (m/s); 0 for a unicycle."""
    wz: float
    """angular.z, counter-clockwise (rad/s); 0 for a holonomic base, which keeps its heading."""


def action_to_body_twist(action, kinematics: str, yaw: float, v_pref: float, dt: float, angle: float = 0.0,
                         max_rotation: float = math.inf) -> BodyTwist:
    """A policy's action (2,) as the body-frame command that executes it, for the kinematics it was trained with.

    - holonomic: the action is a velocity in the policy frame. It is turned back into the world frame (by
      -`angle`), its speed bounded radially by `v_pref`, then expressed in the body frame: (vx, vy, 0).
    - unicycle: the action is (speed, rotation), and the simulator turns the heading by `rotation` and then
      moves at `speed` for one step of `dt` seconds. Both are frame-free, so linear.x = speed (bounded to
      +-`v_pref`) and angular.z = rotation / dt (rotation bounded to +-`max_rotation`, the simulator's clip).

    A NaN or infinite action gives a zero command.

    Raises:
        ValueError: kinematics not one of KINEMATICS.
    """
    if kinematics not in KINEMATICS:
        raise ValueError(f"kinematics must be one of {', '.join(KINEMATICS)}; got {kinematics!r}")
    a = np.asarray(action, dtype=np.float64).reshape(2)
    if not np.isfinite(a).all():
        return BodyTwist(0.0, 0.0, 0.0)
    if kinematics == "holonomic":
        vx, vy = world_to_body(clip_speed(rotate(a, -angle), v_pref), yaw)
        return BodyTwist(float(vx), float(vy), 0.0)
    speed = min(max(float(a[0]), -v_pref), v_pref)
    rotation = min(max(float(a[1]), -max_rotation), max_rotation)
    return BodyTwist(speed, 0.0, rotation / dt)


def fill_twist(msg, vx: float = 0.0, vy: float = 0.0, wz: float = 0.0):
    """Set a geometry_msgs/Twist to a planar body-frame command (linear.x, linear.y, angular.z); the other three
    components 0."""
    msg.linear.x, msg.linear.y, msg.linear.z = float(vx), float(vy), 0.0
    msg.angular.x, msg.angular.y, msg.angular.z = 0.0, 0.0, float(wz)
    return msg
