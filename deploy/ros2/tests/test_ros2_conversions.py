"""Message conversions, without ROS: plain stand-ins with the messages' attribute layout."""

import math
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from colson_ros2 import conversions as cv

NAN, INF = float("nan"), float("inf")


def _quat(yaw):
    return NS(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _odom(x, y, yaw, vx_body, vy_body):
    return NS(pose=NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=_quat(yaw))),
              twist=NS(twist=NS(linear=NS(x=vx_body, y=vy_body, z=0.0), angular=NS(x=0.0, y=0.0, z=0.0))))


def _field(msg, path):
    """The object holding the last attribute of a dotted `path`, and that attribute's name."""
    *parents, name = path.split(".")
    for parent in parents:
        msg = getattr(msg, parent)
    return msg, name


def _twist():
    return NS(linear=NS(x=9.0, y=9.0, z=9.0), angular=NS(x=9.0, y=9.0, z=9.0))


def test_conversions_and_navigator_load_no_ros():
    pkg = str(Path(cv.__file__).resolve().parents[1])
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import colson_ros2.conversions, colson_ros2.navigator; "
            "print(sorted(m for m in sys.modules if m.startswith('rcl') or m.endswith('_msgs')))")
    out = subprocess.run([sys.executable, "-c", code, pkg], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_yaw_from_quaternion(yaw):
    got = cv.yaw_from_quaternion(_quat(yaw))
    assert math.isclose(math.cos(got), math.cos(yaw), abs_tol=1e-12)
    assert math.isclose(math.sin(got), math.sin(yaw), abs_tol=1e-12)


def test_odometry_twist_is_turned_from_body_to_world():
    s = cv.odometry_to_state(_odom(1.0, -2.0, math.pi / 2, 0.5, 0.2))  # facing +y, forward 0.5, left 0.2
    assert (s.px, s.py) == (1.0, -2.0) and math.isclose(s.yaw, math.pi / 2)
    np.testing.assert_allclose([s.vx, s.vy], [-0.2, 0.5], atol=1e-12)


ODOMETRY_FIELDS = ([f"pose.pose.position.{k}" for k in "xyz"] + [f"pose.pose.orientation.{k}" for k in "xyzw"]
                   + [f"twist.twist.{part}.{k}" for part in ("linear", "angular") for k in "xyz"])


@pytest.mark.parametrize("bad", [NAN, INF, -INF])
@pytest.mark.parametrize("field", ODOMETRY_FIELDS)
def test_odometry_refuses_nan_or_inf_anywhere_in_pose_or_twist(field, bad):
    msg = _odom(1.0, -2.0, 0.3, 0.5, 0.2)
    setattr(*_field(msg, field), bad)
    with pytest.raises(cv.InvalidInput, match=f"^{re.escape(field)} is {bad}, not a finite number$"):
        cv.odometry_to_state(msg)


@pytest.mark.parametrize("field, value, bound", [
    ("pose.pose.position.x", 1e30, "10000 m"), ("pose.pose.position.y", -1e4 - 1, "10000 m"),
    ("pose.pose.position.z", 2e4, "10000 m"), ("twist.twist.linear.x", 1e30, "100 m/s"),
    ("twist.twist.linear.y", -101.0, "100 m/s")])
def test_odometry_refuses_absurd_positions_and_speeds(field, value, bound):
    msg = _odom(1.0, -2.0, 0.3, 0.5, 0.2)
    setattr(*_field(msg, field), value)
    message = f"|{field}| = {abs(value):g} {bound.split()[1]} exceeds the bound of {bound}"
    with pytest.raises(cv.InvalidInput, match=re.escape(message)):
        cv.odometry_to_state(msg)


def test_odometry_at_the_bounds_is_accepted():
    s = cv.odometry_to_state(_odom(cv.MAX_COORDINATE, 0.0, 0.0, cv.MAX_SPEED, -cv.MAX_SPEED))
    assert s == (1e4, 0.0, 100.0, -100.0, 0.0)
    assert cv.odometry_to_state(_odom(6000.0, -8000.0, 0.0, 0.0, 0.0))[:2] == (6000.0, -8000.0)  # 1e4 m away


def test_the_bound_is_on_the_distance_from_the_origin_which_the_policy_frame_keeps():
    """Each coordinate within 1e4 m is not enough: turned into the policy frame, (9000, 9000) has y = 12728 m."""
    with pytest.raises(cv.InvalidInput, match=re.escape(
            "pose.pose.position (9000, 9000) is 12727.9 m from the origin, beyond the bound of 10000 m")):
        cv.odometry_to_state(_odom(9000.0, 9000.0, 0.0, 0.0, 0.0))
    with pytest.raises(cv.InvalidInput, match=re.escape("poses[1].position (-9000, 9000) is 12727.9 m")):
        cv.pose_array_to_positions(_people((0.0, 0.0), (-9000.0, 9000.0)))
    with pytest.raises(cv.InvalidInput, match=re.escape("pose.position (9000, -9000) is 12727.9 m")):
        cv.point_of(NS(pose=NS(position=NS(x=9000.0, y=-9000.0, z=0.0))))
    with pytest.raises(cv.InvalidInput, match=re.escape("walls[0, 1] (9000, 9000) is 12727.9 m")):
        cv.walls_from_flat([0, 0, 9000, 9000])
    p = cv.checked_points("goal", (6000.0, 8000.0))
    for angle in np.linspace(-math.pi, math.pi, 17):
        assert (np.abs(cv.rotate(p, angle)) <= cv.MAX_COORDINATE * (1 + 1e-12)).all()


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e-9, 1e-9), (-0.0, 0.0, 0.0, -0.0)])
def test_a_quaternion_of_zero_norm_is_refused(q):
    with pytest.raises(cv.InvalidInput, match="orientation .* has zero norm"):
        cv.yaw_from_quaternion(NS(x=q[0], y=q[1], z=q[2], w=q[3]))
    msg = _odom(0.0, 0.0, 0.0, 0.0, 0.0)
    msg.pose.pose.orientation = NS(x=q[0], y=q[1], z=q[2], w=q[3])
    with pytest.raises(cv.InvalidInput, match=r"^pose\.pose\.orientation \(.*\) has zero norm"):
        cv.odometry_to_state(msg)


@pytest.mark.parametrize("scale", [1e-5, 0.5, 3.0, 1e200])
def test_a_quaternion_that_is_not_unit_gives_the_yaw_it_stands_for(scale):
    q = _quat(0.7)
    yaw = cv.yaw_from_quaternion(NS(x=0.0, y=0.0, z=scale * q.z, w=scale * q.w))
    assert math.isclose(yaw, 0.7, abs_tol=1e-12)


def test_world_to_body_inverts_body_to_world():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v, yaw = rng.normal(size=2), rng.uniform(-math.pi, math.pi)
        np.testing.assert_allclose(cv.world_to_body(cv.rotate(v, yaw), yaw), v, atol=1e-12)
    np.testing.assert_allclose(cv.world_to_body([0.0, 1.0], math.pi / 2), [1.0, 0.0], atol=1e-12)  # ahead


def test_pose_array_and_points():
    msg = NS(poses=[NS(position=NS(x=1.0, y=2.0, z=0.0)), NS(position=NS(x=-3.0, y=0.5, z=0.0))])
    np.testing.assert_array_equal(cv.pose_array_to_positions(msg), [[1.0, 2.0], [-3.0, 0.5]])
    assert cv.pose_array_to_positions(NS(poses=[])).shape == (0, 2)
    np.testing.assert_array_equal(cv.point_of(NS(pose=NS(position=NS(x=4.0, y=5.0)))), [4.0, 5.0])  # PoseStamped
    np.testing.assert_array_equal(cv.point_of(NS(point=NS(x=-1.0, y=2.0))), [-1.0, 2.0])  # PointStamped


def _people(*points):
    return NS(poses=[NS(position=NS(x=x, y=y, z=0.0), orientation=NS(x=NAN, y=0.0, z=0.0, w=0.0))
                     for x, y in points])


@pytest.mark.parametrize("bad, message", [
    (NAN, "{} is nan, not a finite number"), (INF, "{} is inf, not a finite number"),
    (-INF, "{} is -inf, not a finite number"), (1e30, "|{}| = 1e+30 m exceeds the bound of 10000 m")])
@pytest.mark.parametrize("k", ["x", "y", "z"])
def test_one_bad_pedestrian_refuses_the_whole_message(bad, message, k):
    msg = _people((1.0, 2.0), (-3.0, 0.5), (0.0, 1.0))
    setattr(msg.poses[1].position, k, bad)
    with pytest.raises(cv.InvalidInput, match=re.escape(message.format(f"poses[1].position.{k}"))):
        cv.pose_array_to_positions(msg)


def test_pedestrian_orientations_are_not_read():
    """Detectors without a heading leave it unset or zero; a NaN one stops nothing, since it is never used."""
    np.testing.assert_array_equal(cv.pose_array_to_positions(_people((1.0, 2.0))), [[1.0, 2.0]])


@pytest.mark.parametrize("bad", [NAN, INF, -INF, 1e30, -1.0001e4])
def test_goal_and_companion_points_refuse_nan_inf_and_absurd_coordinates(bad):
    for k in "xyz":
        goal = NS(pose=NS(position=NS(x=1.0, y=2.0, z=0.0), orientation=_quat(0.0)))
        setattr(goal.pose.position, k, bad)
        with pytest.raises(cv.InvalidInput, match=re.escape(f"pose.position.{k}")):
            cv.point_of(goal)
        target = NS(point=NS(x=1.0, y=2.0, z=0.0))
        setattr(target.point, k, bad)
        with pytest.raises(cv.InvalidInput, match=re.escape(f"point.{k}")):
            cv.point_of(target)


def test_checked_array_names_the_first_bad_element():
    with pytest.raises(cv.InvalidInput, match=r"^pedestrians\[1, 0\] is nan, not a finite number$"):
        cv.checked_array("pedestrians", [[0.0, 1.0], [NAN, INF]], cv.MAX_COORDINATE)
    with pytest.raises(cv.InvalidInput, match=r"^\|speed\| = 3 m/s exceeds the bound of 2 m/s$"):
        cv.checked_array("speed", -3.0, 2.0, "m/s")
    assert cv.checked_array("empty", np.zeros((0, 2)), 1.0).shape == (0, 2)


def test_stamp_seconds_treats_zero_as_unset():
    assert cv.stamp_seconds(NS(stamp=NS(sec=0, nanosec=0))) is None
    assert cv.stamp_seconds(NS(stamp=NS(sec=3, nanosec=250_000_000))) == pytest.approx(3.25)


def test_walls_from_flat():
    segs = cv.walls_from_flat([0, 0, 1, 0, 1, 1, 1, 2])
    assert segs.shape == (2, 2, 2) and segs[1, 1].tolist() == [1.0, 2.0]
    assert cv.walls_from_flat([]).shape == (0, 2, 2)
    with pytest.raises(ValueError, match="multiple of 4"):
        cv.walls_from_flat([0, 0, 1])
    with pytest.raises(cv.InvalidInput, match=r"walls\[3\] is nan, not a finite number"):
        cv.walls_from_flat([0, 0, 1, float("nan")])
    with pytest.raises(cv.InvalidInput, match=r"walls\[1\] is -inf"):
        cv.walls_from_flat([0, -INF, 1, 0])
    with pytest.raises(cv.InvalidInput, match=r"\|walls\[6\]\| = 1e\+30 m exceeds the bound of 10000 m"):
        cv.walls_from_flat([0, 0, 1, 0, 0, 0, 1e30, 0])


def test_nearest_wall_point_matches_the_simulator_kernel():
    from colson.sim.kernels import nearest_wall_point

    rng = np.random.default_rng(1)
    segs = rng.uniform(-3, 3, size=(5, 2, 2))
    segs[2, 1] = segs[2, 0]  # a degenerate segment (a point)
    for p in rng.uniform(-4, 4, size=(30, 2)):
        np.testing.assert_allclose(cv.nearest_wall_point(p, segs), nearest_wall_point(p[0], p[1], segs),
                                   atol=1e-12)
    assert np.isnan(cv.nearest_wall_point(np.zeros(2), np.zeros((0, 2, 2)))).all()


def test_velocities_follow_each_pedestrian_through_a_reordering():
    prev = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    vel_true = np.array([[1.0, 0.0], [0.0, -1.0], [-0.5, 0.5]])
    now = prev + 0.25 * vel_true
    order = [2, 0, 1]  # the tracker lists them in another order
    v = cv.estimate_velocities(prev, now[order], 0.25, max_speed=2.0)
    np.testing.assert_allclose(v, vel_true[order], atol=1e-12)


def test_velocities_of_new_or_implausible_detections_are_zero():
    prev = np.array([[0.0, 0.0]])
    now = np.array([[0.1, 0.0], [5.0, 5.0]])  # the second is new
    np.testing.assert_allclose(cv.estimate_velocities(prev, now, 0.25, 2.0), [[0.4, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(cv.estimate_velocities(prev, [[2.0, 0.0]], 0.25, 2.0), [[0.0, 0.0]])  # 8 m/s
    assert cv.estimate_velocities(np.zeros((0, 2)), now, 0.25, 2.0).tolist() == [[0, 0], [0, 0]]
    assert cv.estimate_velocities(prev, np.zeros((0, 2)), 0.25, 2.0).shape == (0, 2)


@pytest.mark.parametrize("goal", [(3.0, 1.0), (-2.0, -2.0), (0.0, 5.0), (-1.0, 0.0)])
def test_goal_frame_puts_the_goal_along_plus_y(goal):
    robot = np.array([1.0, 1.0])
    a = cv.goal_frame_angle(robot, goal)
    d = cv.rotate(np.asarray(goal) - robot, a)
    np.testing.assert_allclose(d, [0.0, np.linalg.norm(np.asarray(goal) - robot)], atol=1e-12)


def test_clip_speed_keeps_direction():
    np.testing.assert_allclose(cv.clip_speed([3.0, 4.0], 1.0), [0.6, 0.8])
    np.testing.assert_array_equal(cv.clip_speed([0.3, 0.4], 1.0), [0.3, 0.4])
    np.testing.assert_allclose(cv.clip_speed([1e308, -1e308], 1.0), [0.5 ** 0.5, -(0.5 ** 0.5)])  # no overflow


@pytest.mark.parametrize("v", [(NAN, 0.0), (0.0, NAN), (INF, 0.0), (-INF, 1.0), (INF, INF), (NAN, -INF)])
def test_clip_speed_maps_nan_and_inf_to_zero(v):
    np.testing.assert_array_equal(cv.clip_speed(v, 1.0), [0.0, 0.0])


def test_fill_twist_sets_the_planar_command_and_zeroes_the_rest():
    t = cv.fill_twist(_twist(), 0.4, -0.2)
    assert (t.linear.x, t.linear.y, t.linear.z) == (0.4, -0.2, 0.0)
    assert (t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, 0.0)
    t = cv.fill_twist(_twist())
    assert (t.linear.x, t.linear.y, t.angular.z) == (0.0, 0.0, 0.0)
    t = cv.fill_twist(_twist(), 0.3, 0.0, -0.5)
    assert (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) == (0.3, 0, 0, 0, 0, -0.5)


@pytest.mark.parametrize("angle, yaw", [(0.0, 0.0), (0.7, 1.2), (-2.0, math.pi)])
def test_a_holonomic_action_is_a_bounded_body_frame_velocity(angle, yaw):
    """The policy-frame velocity turned back to the world, bounded radially, seen from the body; no rotation."""
    v_world = cv.rotate([0.0, 2.0], -angle)
    got = cv.action_to_body_twist([0.0, 2.0], "holonomic", yaw, v_pref=0.5, dt=0.25, angle=angle)
    np.testing.assert_allclose(cv.rotate((got.vx, got.vy), yaw), 0.5 * v_world / 2.0, atol=1e-12)
    assert got.wz == 0.0
    assert cv.action_to_body_twist([0.3, 0.0], "holonomic", math.pi / 2, 1.0, 0.25) == pytest.approx((0.0, -0.3, 0.0))


@pytest.mark.parametrize("action, want", [
    ((0.8, 0.1), (0.8, 0.0, 0.4)),  # linear.x = speed, angular.z = rotation / dt
    ((-0.3, -0.2), (-0.3, 0.0, -0.8)),  # reversing, turning right
    ((2.0, 0.0), (1.0, 0.0, 0.0)),  # speed bounded by v_pref
    ((0.5, 3.0), (0.5, 0.0, math.pi / 4 / 0.25)),  # rotation bounded by max_rotation, as the simulator clips it
])
def test_a_unicycle_action_is_forward_speed_and_turn_rate(action, want):
    got = cv.action_to_body_twist(action, "unicycle", yaw=1.3, v_pref=1.0, dt=0.25, angle=0.6,
                                  max_rotation=math.pi / 4)
    assert got == pytest.approx(want)


def test_the_unicycle_turn_rate_integrates_to_the_simulators_heading_change():
    """Over one step of dt, angular.z = rotation / dt turns the base by the heading change the simulator applies."""
    from colson.sim.kernels import robot_velocity

    vel, theta = np.empty((1, 2)), np.empty(1)
    robot_velocity(np.array([[0.6, 0.3]]), np.array([1.0]), False, vel, theta)
    got = cv.action_to_body_twist((0.6, 0.3), "unicycle", 1.0, 1.0, 0.25, max_rotation=math.pi / 4)
    assert 1.0 + got.wz * 0.25 == pytest.approx(theta[0]) and got.vx == pytest.approx(np.hypot(*vel[0]))


@pytest.mark.parametrize("kinematics", cv.KINEMATICS)
@pytest.mark.parametrize("action", [(NAN, 0.0), (0.0, INF), (-INF, NAN)])
def test_a_non_finite_action_is_a_zero_command(kinematics, action):
    assert cv.action_to_body_twist(action, kinematics, 0.0, 1.0, 0.25) == (0.0, 0.0, 0.0)


def test_unknown_kinematics_are_refused():
    with pytest.raises(ValueError, match="kinematics must be one of holonomic, unicycle; got 'ackermann'"):
        cv.action_to_body_twist((0.0, 0.0), "ackermann", 0.0, 1.0, 0.25)


def _track_msg(track_id="person_3", pos=(1.0, 2.0, 0.0), vel=(0.5, -0.25, 0.0)):
    return NS(child_frame_id=track_id,
              pose=NS(pose=NS(position=NS(x=pos[0], y=pos[1], z=pos[2]), orientation=NS(x=NAN, y=0, z=0, w=0))),
              twist=NS(twist=NS(linear=NS(x=vel[0], y=vel[1], z=vel[2]), angular=NS(x=NAN, y=0.0, z=0.0))))


def test_a_track_is_an_id_a_position_and_a_world_frame_velocity():
    track = cv.odometry_to_track(_track_msg())
    assert track.id == "person_3"
    np.testing.assert_array_equal(track.position, [1.0, 2.0])
    np.testing.assert_array_equal(track.velocity, [0.5, -0.25])  # as given: world frame, not turned by a yaw
    assert cv.odometry_to_track(_track_msg(track_id="")) is None  # the heartbeat


@pytest.mark.parametrize("field, bad, message", [
    ("pose.pose.position.x", NAN, "pose.pose.position.x is nan, not a finite number"),
    ("pose.pose.position.z", INF, "pose.pose.position.z is inf, not a finite number"),
    ("pose.pose.position.y", 1e30, "|pose.pose.position.y| = 1e+30 m exceeds the bound of 10000 m"),
    ("twist.twist.linear.y", -INF, "twist.twist.linear.y is -inf, not a finite number"),
    ("twist.twist.linear.x", 1e3, "|twist.twist.linear.x| = 1000 m/s exceeds the bound of 100 m/s")])
def test_a_track_with_a_bad_value_is_refused_naming_the_field(field, bad, message):
    msg = _track_msg()
    setattr(*_field(msg, field), bad)
    with pytest.raises(cv.InvalidInput, match=f"^{re.escape(message)}$"):
        cv.odometry_to_track(msg)
