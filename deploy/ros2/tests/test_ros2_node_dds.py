"""The node in its own process (`python -m colson_ros2`, the shipped qsm-a), driven from this one over loopback DDS.

One node process serves the module; each test configures and activates it through its lifecycle services and
leaves it unconfigured, which also resets it. The domain id is this run's own (`ros_domain_id`) and the node
runs in its own namespace, so nothing else on the machine reaches it. Skipped where the ROS 2 wheels are not
installed.
"""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Twist, TwistStamped  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data  # noqa: E402
from std_msgs.msg import String  # noqa: E402

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "colson_ros2"

NS = "/dds"
NODE = f"{NS}/colson_navigator"
NAN, INF = float("nan"), float("inf")
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PERIOD = 0.25
EARLY_GOAL = (0.0, 4.0)
"""Published once on the latched goal topic before the node process starts."""
CASE = 1
"""Test case of colson's circle crossing (5 ORCA pedestrians who see the robot) driven in the closed loop; qsm-a
reaches the goal in 38 steps with 0.42 m to spare when the node is stepped without ROS (same seed, same inputs)."""


class Peer:
    """This process's side: a node with the clients, publishers and recorders the tests use."""

    def __init__(self, domain: int):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("dds_peer", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.statuses: list[str] = []
        self.status_times: list[float] = []
        self.diagnostics: list[DiagnosticStatus] = []
        self.node.create_subscription(String, f"{NODE}/status", self._on_status,
                                      QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.diagnostics.extend(
            d for d in m.status if d.hardware_id == NODE), 50)  # only this node's: /diagnostics is shared
        self.change_state = self.node.create_client(ChangeState, f"{NODE}/change_state")
        self.get_state = self.node.create_client(GetState, f"{NODE}/get_state")
        self.set_parameters = self.node.create_client(SetParameters, f"{NODE}/set_parameters")
        self.odom = self.node.create_publisher(Odometry, f"{NS}/odom", qos_profile_sensor_data)
        self.peds = self.node.create_publisher(PoseArray, f"{NS}/pedestrians", qos_profile_sensor_data)
        self.tracks = self.node.create_publisher(Odometry, f"{NS}/pedestrian_tracks", 100)
        self.goal = self.node.create_publisher(PoseStamped, f"{NS}/goal_pose", LATCHED)

    def _on_status(self, msg: String) -> None:
        self.statuses.append(msg.data)
        self.status_times.append(time.time())

    def spin_until(self, done, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done():
            self.executor.spin_once(timeout_sec=0.02)
        return bool(done())

    def call(self, client, request, timeout: float = 60.0):
        assert client.wait_for_service(timeout_sec=30.0), f"no service {client.srv_name}"
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout), f"{client.srv_name} did not answer in {timeout} s"
        return future.result()

    def state(self) -> str:
        return self.call(self.get_state, GetState.Request()).current_state.label

    def transition(self, label: str) -> bool:
        request = ChangeState.Request()
        request.transition.label = label
        return self.call(self.change_state, request).success

    def set(self, **params):
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in params.items()])
        return self.call(self.set_parameters, request).results

    def wait_status(self, predicate, timeout: float, since: int = 0) -> str:
        """The first status line from index `since` on that satisfies `predicate`."""
        return self.statuses[self.wait_status_index(predicate, timeout, since)]

    def wait_status_index(self, predicate, timeout: float, since: int = 0) -> int:
        def found():
            return next((i for i in range(since, len(self.statuses)) if predicate(self.statuses[i])), None)

        assert self.spin_until(lambda: found() is not None, timeout), f"no such status in {self.statuses[since:]}"
        return found()

    def wait_diagnostic(self, message: str, timeout: float = 2.0) -> DiagnosticStatus:
        """The latest navigation diagnostic, once one with this message has arrived."""
        last = lambda: self.diagnostics[-1] if self.diagnostics else None  # noqa: E731
        assert self.spin_until(lambda: last() is not None and last().message == message, timeout), \
            [d.message for d in self.diagnostics[-5:]]
        assert last().name == "colson_navigator: navigation"
        return last()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def navigator(ros_domain_id, tmp_path_factory, request):
    """(peer, log path) with the node process running, unconfigured; shut down through its lifecycle at the end.
    The node's log is printed when a test of the module failed."""
    failed_before = request.session.testsfailed
    log = tmp_path_factory.mktemp("node") / "colson_navigator.log"
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id),
           "PYTHONPATH": os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")])}
    peer = Peer(ros_domain_id)
    peer.goal.publish(_goal(*EARLY_GOAL))  # once, before the node exists: test_late_subscriber_* expects it
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "colson_ros2", "--ros-args", "-r", f"__ns:={NS}",
                                 "--params-file", str(PACKAGE_ROOT / "config" / "navigator.yaml"),
                                 "-p", "autostart:=false"], stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        yield peer, log
        assert peer.transition("shutdown")
        peer.wait_status(lambda s: s == "finalized", 5.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    except BaseException:
        failed_before = -1
        raise
    finally:
        if request.session.testsfailed > failed_before:
            print("the node's log:", log.read_text()[-5000:], sep="\n")
        if proc.poll() is None:
            proc.kill()
        peer.close()


@pytest.fixture
def cmd_vel(navigator):
    """Record the node's commands as (receipt time, message); `use(type)` subscribes with the type expected."""
    peer, _ = navigator

    class Recorder(list):
        def use(self, msg_type):
            self.sub = peer.node.create_subscription(msg_type, f"{NS}/cmd_vel",
                                                     lambda m: self.append((time.time(), m)), 50)

    got = Recorder()
    yield got
    if hasattr(got, "sub"):
        peer.node.destroy_subscription(got.sub)


def _unconfigured(peer):
    """Leave the node as the next test expects it, whatever state this one ended in."""
    state = peer.state()
    if state == "active":
        assert peer.transition("deactivate")
        state = "inactive"
    if state == "inactive":
        assert peer.transition("cleanup")


def _odometry(x=0.0, y=-4.0, yaw=math.pi / 2, vx=0.0, vy=0.0, q=None, stamp=None):
    """Robot at (x, y) facing yaw (default +y, toward the goal at (0, 4)); (vx, vy) in the body frame."""
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
    if stamp is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(1e9 * (stamp % 1))
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = q if q is not None else (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = vx, vy
    return msg


def _pedestrians(points=((1.0, -1.0), (-1.5, 0.5)), stamp=None):
    msg = PoseArray()
    msg.header.frame_id = "odom"
    if stamp is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(1e9 * (stamp % 1))
    for x, y in points:
        pose = Pose()
        pose.position.x, pose.position.y = x, y
        msg.poses.append(pose)
    return msg


def _track(track_id: str, pos=(0.0, 0.0), vel=(0.0, 0.0)):
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "odom", track_id
    msg.pose.pose.position.x, msg.pose.pose.position.y = pos
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = vel
    return msg


def _goal(x=0.0, y=4.0):
    msg = PoseStamped()
    msg.header.frame_id = "odom"
    msg.pose.position.x, msg.pose.position.y = x, y
    return msg


def test_lifecycle_configure_activate_deactivate_cleanup(navigator, cmd_vel, capsys):
    """The lifecycle services drive the node: warm-up on configure, commands only while active, a zero command on
    deactivate, configure-time parameters refused until cleanup; the status follows every transition."""
    peer, _ = navigator
    cmd_vel.use(Twist)
    assert peer.state() == "unconfigured"
    peer.wait_status(lambda s: s == "unconfigured", 30.0)
    (bad,) = peer.set(v_pref=-1.0)
    assert not bad.successful and bad.reason == "v_pref must be a finite number > 0; got -1.0"
    t0 = time.monotonic()
    assert peer.transition("configure")
    configure_s = time.monotonic() - t0
    assert peer.state() == "inactive"
    peer.wait_status(lambda s: s == "inactive", 2.0)
    peer.spin_until(lambda: False, 0.6)
    assert not cmd_vel, "no cmd_vel while inactive"
    (refused,) = peer.set(policy="qsm")
    assert not refused.successful and "policy is read at configure" in refused.reason
    assert peer.transition("activate")
    peer.wait_status(lambda s: s == "no_odometry", 5.0)
    assert peer.spin_until(lambda: len(cmd_vel) >= 3, 5.0)
    assert all((m.linear.x, m.linear.y, m.angular.z) == (0.0, 0.0, 0.0) for _, m in cmd_vel)
    diag = peer.wait_diagnostic("no_odometry")
    assert diag.level == DiagnosticStatus.WARN
    assert {kv.key: kv.value for kv in diag.values}["lifecycle"] == "active"

    assert peer.transition("deactivate")
    peer.spin_until(lambda: False, 0.3)
    n = len(cmd_vel)
    peer.spin_until(lambda: False, 0.6)
    assert len(cmd_vel) == n, "cmd_vel goes on after deactivate"
    assert cmd_vel[-1][1].linear.x == 0.0 and peer.statuses[-1] == "inactive" and peer.state() == "inactive"
    mark = len(peer.statuses)
    assert peer.transition("cleanup") and peer.state() == "unconfigured"
    peer.wait_status(lambda s: s == "unconfigured", 2.0, mark)
    (accepted,) = peer.set(policy="qsm-a")
    assert accepted.successful, accepted.reason
    with capsys.disabled():
        print(f"\nlifecycle: configure (policy load + warm-up) took {configure_s:.1f} s; statuses "
              f"{' -> '.join(peer.statuses)}")


def test_late_subscriber_gets_a_goal_published_once_before_it_subscribed(navigator):
    """The goal topic is reliable and transient local: the goal the fixture sent once, before the node process
    even started, reaches it when it subscribes at configure. goal_reached names its goal, and a new goal replaces
    it at once (no stale goal_reached). Earlier tests of the module publish no goal."""
    peer, _ = navigator
    try:
        assert peer.transition("configure") and peer.transition("activate")
        since = len(peer.statuses)
        at_goal = peer.node.create_timer(0.1, lambda: (peer.odom.publish(_odometry(0.05, 3.9)),
                                                       peer.peds.publish(_pedestrians())))
        assert peer.wait_status(lambda s: s.startswith("goal_reached"), 5.0, since) == "goal_reached: goal 1 at (0, 4)"
        since = len(peer.statuses)
        peer.goal.publish(_goal(2.0, 1.0))
        after = peer.wait_status(lambda s: True, 2.0, since)  # the next status line after the new goal
        assert after == "ok", peer.statuses[since:]
        peer.node.destroy_timer(at_goal)
        at_second = peer.node.create_timer(0.1, lambda: (peer.odom.publish(_odometry(2.0, 1.1)),
                                                         peer.peds.publish(_pedestrians())))
        assert peer.wait_status(lambda s: s.startswith("goal_reached"), 5.0, since) == "goal_reached: goal 2 at (2, 1)"
        assert not any(s == "goal_reached: goal 1 at (0, 4)" for s in peer.statuses[since:])
        peer.node.destroy_timer(at_second)
    finally:
        _unconfigured(peer)


class World:
    """colson's own simulator as the robot's world: one circle-crossing episode, stepped with each command."""

    def __init__(self, case: int):
        from colson.sim.crowd import Crowd
        from colson.sim.scenarios import generate
        from colson.sim.state import SimParams

        params = SimParams()
        self.crowd = Crowd(params)
        self.state = self.crowd.initial_state([generate(params, "test", case)], np.array([case]), params.num_humans)
        warm = self.crowd.initial_state([generate(params, "test", case)], np.array([case]), params.num_humans)
        self.crowd.step(warm, np.zeros((1, 2)))  # compile the kernels before the clock matters
        self.outcomes: list[int] = []
        self.dmin = math.inf

    @property
    def goal(self):
        return self.state.robot_goal[0]

    def publish(self, peer, pedestrian_input: str) -> None:
        s = self.state
        yaw = float(s.robot_theta[0])
        c, si = math.cos(-yaw), math.sin(-yaw)
        vx, vy = s.robot_vel[0]
        stamp = 1.0 + float(s.time[0])  # the simulated time: repeated messages of one state difference to nothing
        peer.odom.publish(_odometry(*s.robot_pos[0], yaw, c * vx - si * vy, si * vx + c * vy, stamp=stamp))
        pos, vel = s.human_pos[0][s.human_mask[0]], s.human_vel[0][s.human_mask[0]]
        if pedestrian_input == "tracks":
            for i, (p, v) in enumerate(zip(pos, vel)):
                peer.tracks.publish(_track(f"person_{i}", tuple(p), tuple(v)))
            peer.tracks.publish(_track(""))  # the heartbeat: this update is complete
        else:
            peer.peds.publish(_pedestrians(pos, stamp=stamp))

    def step(self, twist) -> int:
        """Apply a body-frame command for one simulator step; returns the outcome."""
        from colson.sim.state import Outcome

        if self.outcomes and self.outcomes[-1] != Outcome.RUNNING:
            return self.outcomes[-1]
        yaw = float(self.state.robot_theta[0])
        c, s = math.cos(yaw), math.sin(yaw)
        v_world = np.array([[c * twist.linear.x - s * twist.linear.y, s * twist.linear.x + c * twist.linear.y]])
        out = self.crowd.step(self.state, v_world)
        self.dmin = min(self.dmin, float(out.dmin[0]))
        self.outcomes.append(int(out.outcome[0]))
        return self.outcomes[-1]


@pytest.mark.parametrize("pedestrian_input", ["tracks", "pose_array"])
def test_closed_loop_reaches_the_goal_among_simulated_pedestrians(navigator, cmd_vel, capsys, pedestrian_input):
    """The node drives colson's simulated robot through 5 simulated pedestrians to its goal: each TwistStamped
    steps the simulator once (dt = 0.25 s, so simulated and wall time run together), which publishes the new
    odometry and pedestrians at once and at 10 Hz between steps. Goal reached, no collision, 4 Hz +- 5 %."""
    from colson.sim.state import Outcome

    peer, _ = navigator
    world = World(CASE)
    driving = []  # (receipt time, stamp) of each command from the first moving one on

    def on_command(msg):
        if not driving and (msg.twist.linear.x, msg.twist.linear.y) == (0.0, 0.0):
            return  # the robot waits for the node's first move; the 10 Hz feed keeps its inputs fresh
        driving.append((time.time(), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))
        world.step(msg.twist)  # nothing once the episode has ended
        world.publish(peer, pedestrian_input)

    sub = peer.node.create_subscription(TwistStamped, f"{NS}/cmd_vel", on_command, 50)
    try:
        assert all(r.successful for r in peer.set(cmd_vel_stamped=True, pedestrian_input=pedestrian_input))
        peer.goal.publish(_goal(*world.goal))  # latched: the node gets it on configure
        assert peer.transition("configure")
        feed = peer.node.create_timer(0.1, lambda: world.publish(peer, pedestrian_input))
        since = len(peer.statuses)
        assert peer.transition("activate")
        i = peer.wait_status_index(lambda s: s.startswith("goal_reached"), 40.0, since)
        reached, reached_at = peer.statuses[i], peer.status_times[i]
        peer.node.destroy_timer(feed)
        statuses = peer.statuses[since:]
        driving_diagnostics = [values for values in ({kv.key: kv.value for kv in d.values} for d in peer.diagnostics)
                               if values["status"] == "ok" and values["step_ms"] != "nan"]
        step_ms = [float(values["step_ms"]) for values in driving_diagnostics]
        max_step_ms = float(driving_diagnostics[-1]["max_step_ms"])  # from activation on, the first step included
    finally:
        peer.node.destroy_subscription(sub)
        _unconfigured(peer)
        peer.set(cmd_vel_stamped=False, pedestrian_input="pose_array")

    assert Outcome.COLLISION not in world.outcomes, f"collision after {len(world.outcomes)} steps"
    assert world.outcomes[-1] == Outcome.SUCCESS, world.outcomes
    assert reached.startswith("goal_reached: goal 1 at") and "ok" in statuses, statuses
    received, stamps = np.array(driving).T  # (2, commands)
    n_steps = world.outcomes.index(Outcome.SUCCESS) + 1
    rate = (len(received) - 1) / (received[-1] - received[0])
    stamp_rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    latency_ms = 1e3 * (received - stamps)
    with capsys.disabled():
        print(f"\nclosed loop ({pedestrian_input}, case {CASE}): goal reached in {n_steps} steps "
              f"({n_steps * PERIOD:.2f} s simulated), goal_reached status {reached_at - received[0]:.2f} s after the "
              f"first moving command; closest pedestrian {world.dmin:.2f} m apart (surfaces); command rate "
              f"{rate:.3f} Hz at the receiver, {stamp_rate:.3f} Hz by stamps, over {len(received)} commands; latency "
              f"stamp -> receipt {np.median(latency_ms):.1f} ms median, {latency_ms.max():.1f} ms max; control step "
              f"{np.median(step_ms):.1f} ms median over {len(step_ms)} diagnostics while driving, the longest "
              f"{max_step_ms:.1f} ms")
    assert abs(rate - 1 / PERIOD) <= 0.05 / PERIOD, rate
    assert max_step_ms < 1e3 * PERIOD, "a control step (the first after the goal?) blocked the executor"
    assert world.dmin > 0


INJECTIONS = [  # (input, bad message, what the status must name)
    ("odometry", lambda: _odometry(x=NAN), "pose.pose.position.x is nan"),
    ("odometry", lambda: _odometry(vy=INF), "twist.twist.linear.y is inf"),
    ("odometry", lambda: _odometry(q=(0.0, 0.0, 0.0, 0.0)), "pose.pose.orientation (0, 0, 0, 0) has zero norm"),
    ("pedestrians", lambda: _pedestrians(((1.0, -1.0), (-1.5, NAN))), "poses[1].position.y is nan"),
    ("pedestrians", lambda: _pedestrians(((-INF, -1.0),)), "poses[0].position.x is -inf"),
    ("goal", lambda: _goal(x=INF), "pose.position.x is inf"),
    ("goal", lambda: _goal(y=1e30), "|pose.position.y| = 1e+30 m exceeds the bound of 10000 m"),
]
GOOD = {"odometry": _odometry, "pedestrians": _pedestrians, "goal": _goal}


def test_non_finite_inputs_stop_the_robot_and_it_recovers_by_itself(navigator, cmd_vel, capsys):
    """NaN, inf and absurd odometry, pedestrians and goal over DDS: zero twists and a status naming the refused
    field (an ERROR diagnostic); once the inputs are valid again the node drives toward the goal with status ok,
    no restart. The shipped qsm-a drives, so that "toward the goal" means something."""
    peer, _ = navigator
    cmd_vel.use(Twist)
    pubs = {"odometry": peer.odom, "pedestrians": peer.peds, "goal": peer.goal}
    inputs = {name: make() for name, make in GOOD.items()}
    since = len(peer.statuses)
    try:
        peer.goal.publish(inputs["goal"])  # replaces the last test's latched goal
        assert peer.transition("configure") and peer.transition("activate")
        feed = peer.node.create_timer(0.1, lambda: [pubs[k].publish(m) for k, m in inputs.items()])
        twists = lambda: [m for _, m in cmd_vel]  # noqa: E731

        def driving_to_goal():  # the robot faces +y, the goal lies ahead: forward is toward the goal
            return (peer.statuses[-1] == "ok" and len(cmd_vel) >= 2
                    and all(t.linear.x > 0.1 for t in twists()[-2:]))

        assert peer.spin_until(driving_to_goal, 10.0), f"not driving: {peer.statuses[since:]}"
        for name, bad, reason in INJECTIONS:
            inputs[name] = bad()
            mark = len(peer.statuses)
            status = peer.wait_status(lambda s: s.startswith(f"invalid_{name}: "), 5.0, mark)  # noqa: B023
            assert reason in status
            cmd_vel.clear()  # every command while the input stays invalid is zero
            assert peer.spin_until(lambda: len(cmd_vel) >= 3, 5.0)
            assert all((t.linear.x, t.linear.y) == (0.0, 0.0) for t in twists()), [t.linear for t in twists()]
            assert peer.statuses[-1] == status
            assert peer.wait_diagnostic(status).level == DiagnosticStatus.ERROR
            inputs[name] = GOOD[name]()
            cmd_vel.clear()
            assert peer.spin_until(driving_to_goal, 5.0), f"no recovery after {status}: {peer.statuses[mark:]}"
        peer.node.destroy_timer(feed)
    finally:
        _unconfigured(peer)
    seen = peer.statuses[since:]
    with capsys.disabled():
        print("\nstatus messages seen during the NaN injection:", *seen, sep="\n  ")
    assert sum(s.startswith("invalid_") for s in seen) == len(INJECTIONS)
