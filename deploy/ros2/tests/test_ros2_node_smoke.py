"""Loopback smoke test of the real node: skipped where the ROS 2 wheels are not installed."""

import math
import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402

from colson_ros2.node import ColsonNavigator  # noqa: E402

V_PREF = 0.5


def _spin_until(executor, done, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not done():
        executor.spin_once(timeout_sec=0.05)
    return done()


def test_node_drives_then_stops_on_stale_odometry(tiny_policy):
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=100 + os.getpid() % 100)  # keep parallel runs apart
    try:
        node = ColsonNavigator(context=ctx, parameter_overrides=[
            Parameter("policy", value=str(tiny_policy)), Parameter("v_pref", value=V_PREF),
            Parameter("companion_weight", value=0.5), Parameter("walls", value=[-1.0, -5.0, -1.0, 5.0])])
        peer = rclpy.create_node("smoke_peer", context=ctx)
        got: list[Twist] = []
        peer.create_subscription(Twist, "cmd_vel", got.append, 10)
        odom_pub = peer.create_publisher(Odometry, "odom", qos_profile_sensor_data)
        peds_pub = peer.create_publisher(PoseArray, "pedestrians", qos_profile_sensor_data)
        goal_pub = peer.create_publisher(PoseStamped, "goal_pose", 10)

        odom = Odometry()
        odom.header.frame_id = "odom"
        odom.pose.pose.position.y = -4.0
        odom.pose.pose.orientation.w = 1.0
        peds = PoseArray()
        peds.header.frame_id = "odom"
        for x, y in ((1.0, -1.0), (-1.5, 0.5)):
            pose = Pose()
            pose.position.x, pose.position.y = x, y
            peds.poses.append(pose)
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.y = 4.0

        def publish_inputs(with_odom=True):
            if with_odom:
                odom_pub.publish(odom)
            peds_pub.publish(peds)
            goal_pub.publish(goal)  # repeated until discovery has matched; the same goal changes nothing

        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(peer)
        moving = lambda: any(math.hypot(t.linear.x, t.linear.y) > 0 for t in got)  # noqa: E731
        timer = peer.create_timer(0.1, publish_inputs)
        assert _spin_until(executor, moving, timeout=30.0), f"no moving twist in {len(got)} messages"
        for t in got:
            assert math.hypot(t.linear.x, t.linear.y) <= V_PREF + 1e-6
            assert (t.linear.z, t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, 0.0, 0.0)

        # odometry stops: within the stale timeout (0.5 s) plus a period the node commands zero
        peer.destroy_timer(timer)
        peer.create_timer(0.1, lambda: publish_inputs(with_odom=False))
        got.clear()
        stopped = lambda: bool(got) and got[-1].linear.x == 0.0 and got[-1].linear.y == 0.0  # noqa: E731
        assert _spin_until(executor, stopped, timeout=5.0)
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
