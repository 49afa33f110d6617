"""The node in this process: a loopback smoke test, its parameters, its last guards and its diagnostics; skipped
where the ROS 2 wheels are not installed. The two-process tests over DDS are in test_ros2_node_dds.py."""

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data  # noqa: E402

from colson_ros2.conversions import RobotState  # noqa: E402
from colson_ros2.navigator import Navigator  # noqa: E402
from colson_ros2.node import ColsonNavigator  # noqa: E402

V_PREF = 0.5
NAN = float("nan")
SUCCESS = TransitionCallbackReturn.SUCCESS
GOAL_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def ctx(ros_domain_id):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    rclpy.shutdown(context=context)


def _spin_until(executor, done, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not done():
        executor.spin_once(timeout_sec=0.05)
    return done()


def _record(*publishers):
    """Keep what each publisher is given (in `.sent`) instead of sending it."""
    for pub in publishers:
        pub.sent = []
        pub.publish = pub.sent.append


def test_node_drives_then_stops_on_stale_odometry(ctx, tiny_policy):
    node = ColsonNavigator(context=ctx, parameter_overrides=[
        Parameter("policy", value=str(tiny_policy)), Parameter("v_pref", value=V_PREF),
        Parameter("guidance", value="companion:0.5"), Parameter("walls", value=[-1.0, -5.0, -1.0, 5.0])])
    assert node.start(), node.configure_error
    peer = rclpy.create_node("smoke_peer", context=ctx)
    got: list[Twist] = []
    peer.create_subscription(Twist, "cmd_vel", got.append, 10)
    odom_pub = peer.create_publisher(Odometry, "odom", qos_profile_sensor_data)
    peds_pub = peer.create_publisher(PoseArray, "pedestrians", qos_profile_sensor_data)
    goal_pub = peer.create_publisher(PoseStamped, "goal_pose", GOAL_QOS)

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
    goal_pub.publish(goal)  # once: the goal topic is latched

    def publish_inputs(with_odom=True):
        if with_odom:
            odom_pub.publish(odom)
        peds_pub.publish(peds)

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
    assert node.diagnostic_status().message == "stale_odometry"
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()


class _Policy:
    """Rollout-policy stand-in: returns `v`, or raises it when it is an exception."""

    def __init__(self, v):
        self.v = v

    def act(self, obs, state, crowd, rngs):
        if isinstance(self.v, Exception):
            raise self.v
        return [self.v]


def _stand_in_node(ctx, policy, sim=None, **params):
    node = ColsonNavigator(make_navigator=lambda cfg: Navigator(cfg, robot=policy, sim=sim), context=ctx,
                           parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    assert node.start(), node.configure_error
    _record(node._cmd_pub, node.status_pub, node.diagnostics_pub)
    return node


def test_a_nan_action_or_a_failing_step_publishes_zero_and_says_why(ctx):
    """The node's last guards, driven by its timer callback directly (no DDS peer needed)."""
    policy = _Policy((0.0, 0.5))
    node = _stand_in_node(ctx, policy)
    nav = node.nav
    nav.set_goal((0.0, 4.0))
    for v, want, level in (((NAN, 0.5), "non_finite_action: the policy returned [nan, 0.5]", DiagnosticStatus.ERROR),
                           (RuntimeError("denoiser exploded"), "step_failed: RuntimeError('denoiser exploded')",
                            DiagnosticStatus.ERROR),
                           ((0.0, 0.5), "ok", DiagnosticStatus.OK)):
        nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), node._now())
        nav.update_pedestrians([], node._now())
        policy.v = v
        node._on_timer()
        (twist,) = node._cmd_pub.sent[-1:]
        assert node.status_pub.sent[-1].data == want
        (diag,) = node.diagnostics_pub.sent[-1].status
        assert (diag.message, diag.level) == (want, level)
        moving = (twist.linear.x, twist.linear.y) != (0.0, 0.0)
        assert moving == (want == "ok") and math.isfinite(twist.linear.y)
    node.destroy_node()


def test_diagnostics_name_the_status_the_lifecycle_state_and_the_goal(ctx):
    node = _stand_in_node(ctx, _Policy((0.0, 0.5)))
    values = {kv.key: kv.value for kv in node.diagnostic_status().values}
    assert values["status"] == "no_odometry" and values["lifecycle"] == "active" and values["goal_id"] == "0"
    node.nav.update_robot(RobotState(0.0, 3.9, 0.0, 0.0, 0.0), node._now())
    node.nav.update_pedestrians([], node._now())
    node.nav.set_goal((0.0, 4.0))
    node._on_timer()
    diag = node.diagnostic_status()
    values = {kv.key: kv.value for kv in diag.values}
    assert diag.message == "goal_reached: goal 1 at (0, 4)" and diag.level == DiagnosticStatus.OK
    assert (values["goal_id"], values["goal"]) == ("1", "0 4")
    assert node.trigger_deactivate() == SUCCESS and node.trigger_cleanup() == SUCCESS
    assert node.status_pub.sent[-1].data == "unconfigured"
    assert node.diagnostic_status().level == DiagnosticStatus.OK
    node.destroy_node()


def test_a_unicycle_policy_commands_forward_speed_and_turn_rate(ctx, tiny_unicycle_policy):
    node = ColsonNavigator(context=ctx, parameter_overrides=[Parameter("policy", value=str(tiny_unicycle_policy))])
    assert node.start(), node.configure_error
    assert node.nav.kinematics == "unicycle"
    _record(node._cmd_pub)
    node.nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 1.0), node._now())
    node.nav.update_pedestrians([[1.0, 0.0]], node._now())
    node.nav.set_goal((0.0, 4.0))
    node._on_timer()
    (twist,) = node._cmd_pub.sent
    assert twist.linear.y == 0.0 and abs(twist.linear.x) <= 1.0 and twist.angular.z != 0.0
    assert abs(twist.angular.z) <= math.pi / 4 / 0.25 + 1e-9  # the simulator's max_rotation per 0.25 s step
    node.destroy_node()


@pytest.mark.parametrize("name, value, reason", [
    ("v_pref", -1.0, "v_pref must be a finite number > 0; got -1.0"),
    ("v_pref", True, "v_pref must be a finite number > 0; got True"),
    ("guidance", "wal:3", "guidance must be NAME[:WEIGHT] terms separated by spaces, NAME one of wall, companion"),
    ("guidance", "wall:-1", "guidance weight must be a finite number >= 0; got '-1' for 'wall'"),
    ("guidance", "wall:1 wall:2", "each NAME once; got 'wall' 2 times"),
    ("guidance", "wall", "policy"),  # the tiny policy carries no tuned weight
    ("guided_sampler", "jit", "guided_sampler must be one of compiled, torch; got 'jit'"),
    ("guidance_samples", 0, "guidance_samples must be an integer >= 1; got 0"),
    ("pedestrian_input", "lidar", "pedestrian_input is read at configure"),
    ("policy", "qsm", "policy is read at configure; deactivate and clean up the node"),
    ("walls", [0.0, 1.0], "walls must be finite segments x1 y1 x2 y2"),
    ("walls", [0.0, 0.0, NAN, 1.0], "walls[2] is nan"),
    ("align_to_goal", 1, "align_to_goal must be true or false; got 1"),
    ("goal_tolerance", float("inf"), "goal_tolerance must be a finite number > 0; got inf"),
])
def test_bad_parameters_are_refused_with_the_reason(ctx, tiny_policy, name, value, reason):
    node = ColsonNavigator(context=ctx, parameter_overrides=[Parameter("policy", value=str(tiny_policy))])
    assert node.start(), node.configure_error
    before = node.nav.cfg
    (result,) = node.set_parameters([Parameter(name, value=value)])
    assert not result.successful and reason in result.reason, result.reason
    assert node.nav.cfg == before
    node.destroy_node()


def test_guidance_and_speed_change_while_running_and_configure_parameters_after_cleanup(ctx, tiny_policy):
    node = ColsonNavigator(context=ctx, parameter_overrides=[Parameter("policy", value=str(tiny_policy))])
    assert node.start(), node.configure_error
    unguided = node.nav.robot
    results = node.set_parameters([Parameter("guidance", value="wall:2, companion:1"), Parameter("v_pref", value=1),
                                   Parameter("walls", value=[-1, -5, -1, 5])])
    assert all(r.successful for r in results), [r.reason for r in results]
    assert node.nav.robot is not unguided and node.nav.robot.terms == (("wall", 2.0), ("companion", 1.0))
    assert (node.nav.cfg.v_pref, node.nav._walls.shape) == (1, (1, 2, 2))
    assert node.trigger_deactivate() == SUCCESS and node.trigger_cleanup() == SUCCESS
    (result,) = node.set_parameters([Parameter("pedestrian_input", value="tracks")])
    assert result.successful, result.reason
    assert node.start() and node.nav.cfg.pedestrian_input == "tracks"
    assert node.nav.cfg.guidance == "wall:2, companion:1"
    node.destroy_node()


def test_a_configure_that_fails_says_why_and_stays_unconfigured(ctx, tmp_path):
    node = ColsonNavigator(context=ctx, parameter_overrides=[
        Parameter("policy", value=str(tmp_path / "missing.safetensors"))])
    assert not node.start()
    assert "no policy" in node.configure_error and node.lifecycle == "unconfigured"
    node.destroy_node()
