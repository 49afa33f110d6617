"""Loopback tests of the real node over DDS: skipped where the ROS 2 wheels are not installed."""

import math
import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from colson_ros2.conversions import RobotState  # noqa: E402
from colson_ros2.navigator import Navigator, NavigatorConfig  # noqa: E402
from colson_ros2.node import ColsonNavigator  # noqa: E402

V_PREF = 0.5
NAN, INF = float("nan"), float("inf")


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


def _odometry(x=0.0, y=-4.0, q=(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)), vx=0.0, vy=0.0):
    """Robot at (x, y), by default facing +y (yaw pi/2), toward the goal at (0, 4)."""
    msg = Odometry()
    msg.header.frame_id = "odom"
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = vx, vy
    return msg


def _pedestrians(points=((1.0, -1.0), (-1.5, 0.5))):
    msg = PoseArray()
    msg.header.frame_id = "odom"
    for x, y in points:
        pose = Pose()
        pose.position.x, pose.position.y = x, y
        msg.poses.append(pose)
    return msg


def _goal(x=0.0, y=4.0):
    msg = PoseStamped()
    msg.header.frame_id = "odom"
    msg.pose.position.x, msg.pose.position.y = x, y
    return msg


GOOD = {"odometry": _odometry, "pedestrians": _pedestrians, "goal": _goal}
INJECTIONS = [  # (input, bad message, what the status must name)
    ("odometry", lambda: _odometry(x=NAN), "pose.pose.position.x is nan"),
    ("odometry", lambda: _odometry(vy=INF), "twist.twist.linear.y is inf"),
    ("odometry", lambda: _odometry(q=(0.0, 0.0, 0.0, 0.0)), "pose.pose.orientation (0, 0, 0, 0) has zero norm"),
    ("pedestrians", lambda: _pedestrians(((1.0, -1.0), (-1.5, NAN))), "poses[1].position.y is nan"),
    ("pedestrians", lambda: _pedestrians(((-INF, -1.0),)), "poses[0].position.x is -inf"),
    ("goal", lambda: _goal(x=INF), "pose.position.x is inf"),
    ("goal", lambda: _goal(y=1e30), "|pose.position.y| = 1e+30 m exceeds the bound of 10000 m"),
]


def test_node_stops_on_non_finite_inputs_and_recovers_by_itself():
    """NaN, inf and absurd odometry, pedestrians and goal over DDS: a zero twist and a status naming the refused
    field; once the inputs are valid again the node drives toward the goal again with status ok, no restart.
    The shipped qsm-a drives, so that "toward the goal" means something (a random policy's direction does not)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=150 + os.getpid() % 50)  # apart from the smoke test and parallel runs
    try:
        node = ColsonNavigator(context=ctx, parameter_overrides=[Parameter("v_pref", value=V_PREF)])
        peer = rclpy.create_node("non_finite_peer", context=ctx)
        twists: list[Twist] = []
        every_twist: list[Twist] = []
        statuses: list[str] = []
        peer.create_subscription(Twist, "cmd_vel", lambda t: (twists.append(t), every_twist.append(t)), 10)
        peer.create_subscription(String, "/colson_navigator/status", lambda m: statuses.append(m.data),
                                 QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        pubs = {"odometry": peer.create_publisher(Odometry, "odom", qos_profile_sensor_data),
                "pedestrians": peer.create_publisher(PoseArray, "pedestrians", qos_profile_sensor_data),
                "goal": peer.create_publisher(PoseStamped, "goal_pose", 10)}
        inputs = {name: make() for name, make in GOOD.items()}
        peer.create_timer(0.1, lambda: [pubs[name].publish(msg) for name, msg in inputs.items()])
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(peer)

        def driving_to_goal():  # the robot faces +y, the goal lies ahead: forward is toward the goal
            return (bool(statuses) and statuses[-1] == "ok" and len(twists) >= 2
                    and all(t.linear.x > 0.1 for t in twists[-2:]))

        assert _spin_until(executor, driving_to_goal, timeout=30.0), f"not driving: {statuses}, {len(twists)}"
        seen = []
        for name, bad, reason in INJECTIONS:
            inputs[name] = bad()
            since = len(statuses)
            refused = lambda: any(s.startswith(f"invalid_{name}: ") for s in statuses[since:])  # noqa: B023, E731
            assert _spin_until(executor, refused, timeout=5.0), f"no invalid_{name} status: {statuses[since:]}"
            status = next(s for s in statuses[since:] if s.startswith(f"invalid_{name}: "))
            assert reason in status
            seen.append(status)
            twists.clear()  # every command while the input stays invalid is zero
            assert _spin_until(executor, lambda: len(twists) >= 3, timeout=5.0)
            assert all((t.linear.x, t.linear.y) == (0.0, 0.0) for t in twists), [t.linear for t in twists]
            assert statuses[-1] == status

            inputs[name] = GOOD[name]()
            twists.clear()
            assert _spin_until(executor, driving_to_goal, timeout=5.0), f"no recovery after {status}: {statuses}"
        for t in every_twist:
            assert math.isfinite(t.linear.x) and math.isfinite(t.linear.y)
            assert math.hypot(t.linear.x, t.linear.y) <= V_PREF + 1e-6
            assert (t.linear.z, t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, 0.0, 0.0)
        print("statuses seen:", *statuses, sep="\n  ")
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


class _Policy:
    """Rollout-policy stand-in: returns `v`, or raises it when it is an exception."""

    def __init__(self, v):
        self.v = v

    def act(self, obs, state, crowd, rngs):
        if isinstance(self.v, Exception):
            raise self.v
        return [self.v]


def test_a_nan_action_or_a_failing_step_publishes_zero_and_says_why():
    """The node's last guards, driven by its timer callback directly (no DDS peer needed)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=200 + os.getpid() % 30)
    try:
        policy = _Policy((NAN, 0.5))
        nav = Navigator(NavigatorConfig(), robot=policy)
        node = ColsonNavigator(navigator=nav, context=ctx)
        sent = []
        node.cmd_pub = node.status_pub = type("Recorder", (), {"publish": staticmethod(sent.append)})()
        nav.set_goal((0.0, 4.0))
        for v, want in (((NAN, 0.5), "non_finite_action: the policy returned [nan, 0.5]"),
                        (RuntimeError("denoiser exploded"), "step_failed: RuntimeError('denoiser exploded')"),
                        ((0.0, 0.5), "ok")):
            nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), node._now())  # fresh: the first step imports torch
            nav.update_pedestrians([], node._now())
            policy.v = v
            sent.clear()
            node._on_timer()
            status, twist = sent  # the status changed, so it comes first
            assert status.data == want
            moving = (twist.linear.x, twist.linear.y) != (0.0, 0.0)
            assert moving == (want == "ok") and math.isfinite(twist.linear.y)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
