"""Message conversions, without ROS: plain stand-ins with the messages' attribute layout."""

import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from colson_ros2 import conversions as cv


def _quat(yaw):
    return NS(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _odom(x, y, yaw, vx_body, vy_body):
    return NS(pose=NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=_quat(yaw))),
              twist=NS(twist=NS(linear=NS(x=vx_body, y=vy_body, z=0.0))))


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


def test_stamp_seconds_treats_zero_as_unset():
    assert cv.stamp_seconds(NS(stamp=NS(sec=0, nanosec=0))) is None
    assert cv.stamp_seconds(NS(stamp=NS(sec=3, nanosec=250_000_000))) == pytest.approx(3.25)


def test_walls_from_flat():
    segs = cv.walls_from_flat([0, 0, 1, 0, 1, 1, 1, 2])
    assert segs.shape == (2, 2, 2) and segs[1, 1].tolist() == [1.0, 2.0]
    assert cv.walls_from_flat([]).shape == (0, 2, 2)
    with pytest.raises(ValueError, match="multiple of 4"):
        cv.walls_from_flat([0, 0, 1])
    with pytest.raises(ValueError, match="finite"):
        cv.walls_from_flat([0, 0, 1, float("nan")])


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


def test_fill_twist_is_planar_with_no_rotation():
    t = cv.fill_twist(_twist(), 0.4, -0.2)
    assert (t.linear.x, t.linear.y, t.linear.z) == (0.4, -0.2, 0.0)
    assert (t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, 0.0)
    t = cv.fill_twist(_twist())
    assert (t.linear.x, t.linear.y) == (0.0, 0.0)
