"""`colson_navigator`: a ROS 2 lifecycle node that drives a robot through a crowd with a colson diffusion policy.

Subscribes (all in the world frame `world_frame`, except the odometry's twist, which is in the body frame):

- `odom` (nav_msgs/Odometry): robot pose and velocity;
- `pedestrians` (geometry_msgs/PoseArray): tracked pedestrian positions; velocities by finite differences;
  or, with `pedestrian_input: tracks`, `pedestrian_tracks` (nav_msgs/Odometry, one message per pedestrian,
  `child_frame_id` its ID, twist its world-frame velocity);
- `goal_pose` (geometry_msgs/PoseStamped, reliable and transient local): the goal;
- `walls` (std_msgs/Float32MultiArray, optional): wall segments as flat x1 y1 x2 y2 ... (also a parameter);
- `companion_target` (geometry_msgs/PointStamped, optional): the pedestrian to walk with.

Publishes `cmd_vel` (geometry_msgs/Twist, or TwistStamped with `cmd_vel_stamped`) every `period` seconds while
active: linear.x, linear.y for a holonomic policy, linear.x, angular.z for a unicycle one, zero whenever the
status is not "ok"; `~/status` (std_msgs/String, latched) on every change of the status line, and
`/diagnostics` (diagnostic_msgs/DiagnosticArray) on every change and every `diagnostics_period`. The policy is
loaded and run once on configure, so the first step after a goal is as fast as the others. See the README.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import fields

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float32MultiArray, String

from colson_ros2.conversions import (InvalidInput, fill_twist, odometry_to_state, odometry_to_track, point_of,
                                     pose_array_to_positions, stamp_seconds, walls_from_flat)
from colson_ros2.navigator import CONFIGURE_FIELDS, Command, Navigator, NavigatorConfig, read_guidance

TOPICS = {"odom_topic": "odom", "pedestrians_topic": "pedestrians", "pedestrian_tracks_topic": "pedestrian_tracks",
          "goal_topic": "goal_pose", "walls_topic": "walls", "companion_topic": "companion_target",
          "cmd_vel_topic": "cmd_vel"}
"""Topic parameters read at configure."""
STARTUP = {"status_topic": "~/status", "diagnostics_topic": "/diagnostics", "diagnostics_period": 1.0,
           "autostart": True}
"""Parameters read once, when the node starts (read-only): the status outlives every lifecycle transition."""
NODE_OPTIONS = {"world_frame": "odom", "base_frame": "base_link", "cmd_vel_stamped": False,
                "goal_durability": "transient_local"}
"""The node's own parameters besides topics and NavigatorConfig's."""
CONFIGURE_PARAMETERS = CONFIGURE_FIELDS + tuple(TOPICS) + ("cmd_vel_stamped", "goal_durability")
"""Parameters that only change while unconfigured (they decide the policy, the timer or the topics)."""
GOAL_DURABILITIES = {"transient_local": DurabilityPolicy.TRANSIENT_LOCAL, "volatile": DurabilityPolicy.VOLATILE}
STATUS_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable and latched: a monitor that subscribes late still gets the current status."""
TRACK_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
"""Best effort accepts every publisher; deep, because a tracker sends one message per pedestrian in a burst."""
STEP_FAILED = "step_failed"
"""Status of a control step that raised (the exception is its reason); the robot stops as for any other."""
LIFECYCLE_STATUSES = ("unconfigured", "inactive", "finalized")
"""Statuses while the node is not active, named after its lifecycle state; no cmd_vel is published."""
LEVELS = {"ok": DiagnosticStatus.OK, "goal_reached": DiagnosticStatus.OK, "no_goal": DiagnosticStatus.OK,
          "no_odometry": DiagnosticStatus.WARN, "no_pedestrians": DiagnosticStatus.WARN,
          "stale_odometry": DiagnosticStatus.WARN, "stale_pedestrians": DiagnosticStatus.WARN,
          "invalid_odometry": DiagnosticStatus.ERROR, "invalid_pedestrians": DiagnosticStatus.ERROR,
          "invalid_goal": DiagnosticStatus.ERROR, "non_finite_action": DiagnosticStatus.ERROR,
          STEP_FAILED: DiagnosticStatus.ERROR, **{s: DiagnosticStatus.OK for s in LIFECYCLE_STATUSES}}
"""DiagnosticStatus level of each status: OK when the node does what it was asked (including waiting for a goal
and standing at it), WARN for an input missing or stale, ERROR for an input refused or a failing policy."""
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ColsonNavigator(LifecycleNode):
    """The node; every field of `NavigatorConfig` is a ROS parameter of the same name.

    It starts unconfigured; `start()` (what `main` does with `autostart`) configures and activates it, as a
    lifecycle manager would through the node's `~/change_state` service.

    Args:
        make_navigator: builds the `Navigator` at configure from the parameters (tests pass stand-in policies).
        **node_kwargs: passed to `rclpy.lifecycle.LifecycleNode` (context, parameter_overrides, ...).
    """

    def __init__(self, make_navigator=Navigator, **node_kwargs):
        super().__init__("colson_navigator", **node_kwargs)
        self._make_navigator = make_navigator
        loose = ParameterDescriptor(dynamic_typing=True)  # v_pref: 1 in a YAML file is fine; the config checks
        for f in fields(NavigatorConfig):
            self.declare_parameter(f.name, f.default, loose)
        for name, default in {**TOPICS, **NODE_OPTIONS}.items():
            self.declare_parameter(name, default)
        self.declare_parameter("walls", None, loose)
        startup = {name: self.declare_parameter(name, default, ParameterDescriptor(read_only=True)).value
                   for name, default in STARTUP.items()}
        self.autostart = bool(startup["autostart"])
        self.configure_error = ""
        """Why the last configure failed ("" if it did not)."""
        self.nav: Navigator | None = None
        self.lifecycle = "unconfigured"
        self._cmd_pub = self._timer = None
        self._subscriptions_made = []
        self._command = Command(0.0, 0.0, "unconfigured")
        self._status = None
        self._step_ms = self._max_step_ms = math.nan
        self.status_pub = self.create_publisher(String, startup["status_topic"], STATUS_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, startup["diagnostics_topic"], 10)
        self.create_timer(float(startup["diagnostics_period"]), self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._report(self._command)

    # ---------------------------------------------------------------- parameters
    def _value(self, name: str, changes: dict):
        return changes[name] if name in changes else self.get_parameter(name).value

    def _config(self, changes: dict | None = None) -> NavigatorConfig:
        """The NavigatorConfig of the parameters with `changes` applied (ValueError naming a bad one)."""
        changes = changes or {}
        return NavigatorConfig(**{f.name: self._value(f.name, changes) for f in fields(NavigatorConfig)})

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Check a parameter change as a whole and apply it to the running navigator; refused with the reason
        (naming the parameter and its allowed values) otherwise, the node then left as it was."""
        changes = {p.name: p.value for p in params}
        try:
            self._apply(changes)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, changes: dict) -> None:
        if self.lifecycle != "unconfigured":
            for name in CONFIGURE_PARAMETERS:
                if name in changes and changes[name] != self.get_parameter(name).value:
                    raise ValueError(f"{name} is read at configure; deactivate and clean up the node, set it, then "
                                     f"configure again (the node is {self.lifecycle})")
        for name in ("world_frame", "base_frame", *TOPICS):
            if name in changes and not isinstance(changes[name], str):
                raise ValueError(f"{name} must be a string; got {changes[name]!r}")
        for name in TOPICS:
            if name in changes and not changes[name]:
                raise ValueError(f"{name} must be a topic name, not empty")
        if "cmd_vel_stamped" in changes and not isinstance(changes["cmd_vel_stamped"], bool):
            raise ValueError(f"cmd_vel_stamped must be true or false; got {changes['cmd_vel_stamped']!r}")
        if "goal_durability" in changes and changes["goal_durability"] not in GOAL_DURABILITIES:
            raise ValueError(f"goal_durability must be one of {', '.join(GOAL_DURABILITIES)}; got "
                             f"{changes['goal_durability']!r}")
        walls = self._walls(changes.get("walls")) if "walls" in changes else None
        cfg = self._config(changes)
        if "guidance" in changes:  # a bare name needs the policy's tuned weight
            read_guidance(cfg.guidance, cfg.policy)
        if self.nav is not None:
            self.nav.reconfigure(cfg)  # may refuse (guidance the policy cannot take); nothing changed then
            if walls is not None:
                self.nav.set_walls(walls)
        self.get_logger().info("set " + ", ".join(f"{k} = {v!r}" for k, v in changes.items()))

    @staticmethod
    def _walls(value):
        """The `walls` parameter as (S, 2, 2) segments; unset is no walls."""
        if value is None:
            return walls_from_flat([])
        if isinstance(value, (str, bytes, bool)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ValueError(f"walls must be numbers x1 y1 x2 y2 ... (a multiple of 4), world frame; got {value!r}")
        try:
            return walls_from_flat(value)
        except InvalidInput as exc:
            raise ValueError(f"walls must be finite segments x1 y1 x2 y2 ... within the coordinate bound; {exc}") \
                from None

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> bool:
        """Configure and activate, as `autostart` does; False (with `configure_error`) if either fails."""
        return self.trigger_configure() == SUCCESS and self.trigger_activate() == SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the policy and run it once (the warm-up), then open the topics; a failure stays unconfigured."""
        t0 = time.perf_counter()
        try:
            cfg = self._config()
            nav = self._make_navigator(cfg)
            nav.set_walls(self._walls(self.get_parameter("walls").value))
            nav.warm_up()
        except Exception as exc:  # noqa: BLE001  a bad parameter or policy: say why, stay unconfigured
            self.configure_error = f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError) else str(exc)
            self.get_logger().error(f"configure failed: {self.configure_error}")
            return FAILURE
        self.configure_error = ""
        self.nav = nav
        p = {name: self.get_parameter(name).value for name in (*TOPICS, *NODE_OPTIONS)}
        self._stamped = p["cmd_vel_stamped"]
        self._cmd_pub = self.create_lifecycle_publisher(TwistStamped if self._stamped else Twist,
                                                        p["cmd_vel_topic"], 10)
        goal_qos = QoSProfile(depth=1, durability=GOAL_DURABILITIES[p["goal_durability"]])
        sub = self.create_subscription
        self._subscriptions_made = [
            # Sensor QoS (best effort) also accepts reliable publishers; goals and walls stay reliable.
            sub(Odometry, p["odom_topic"], self._on_odom, qos_profile_sensor_data),
            sub(PoseStamped, p["goal_topic"], self._on_goal, goal_qos),
            sub(Float32MultiArray, p["walls_topic"], self._on_walls, 10),
            sub(PointStamped, p["companion_topic"], self._on_companion, 10),
            sub(Odometry, p["pedestrian_tracks_topic"], self._on_track, TRACK_QOS) if cfg.pedestrian_input == "tracks"
            else sub(PoseArray, p["pedestrians_topic"], self._on_pedestrians, qos_profile_sensor_data)]
        self.get_logger().info(
            f"configured in {time.perf_counter() - t0:.1f} s (policy loaded and run once): policy {cfg.policy} "
            f"({nav.kinematics}), v_pref {cfg.v_pref} m/s, guidance {cfg.guidance or 'none'}, pedestrians from "
            f"{cfg.pedestrian_input}, every {cfg.period} s -> {p['cmd_vel_topic']}")
        self.lifecycle = "inactive"
        self._report(Command(0.0, 0.0, "inactive"))
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # activates cmd_vel
        self._timer = self.create_timer(self.nav.cfg.period, self._on_timer)
        self._step_ms = self._max_step_ms = math.nan
        self.lifecycle = "active"
        self._report(self.nav.check(self._now()))
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_timer()
        self.stop()  # while cmd_vel is still active
        self.lifecycle = "inactive"
        self._report(Command(0.0, 0.0, "inactive"))
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.lifecycle = "unconfigured"
        self._report(Command(0.0, 0.0, "unconfigured"))
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if state.label == "active":
            self._stop_timer()
            self.stop()
        self._release()
        self.lifecycle = "finalized"
        self._report(Command(0.0, 0.0, "finalized"))
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: release everything and go back to unconfigured."""
        self.get_logger().error(f"error during a transition from {state.label}; back to unconfigured")
        self._stop_timer()
        self._release()
        self.lifecycle = "unconfigured"
        self._report(Command(0.0, 0.0, "unconfigured"))
        return SUCCESS

    def _stop_timer(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None

    def _release(self) -> None:
        for s in self._subscriptions_made:
            self.destroy_subscription(s)
        self._subscriptions_made = []
        if self._cmd_pub is not None:
            self.destroy_lifecycle_publisher(self._cmd_pub)
            self._cmd_pub = None
        self.nav = None

    # ---------------------------------------------------------------- inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _in_world(self, header, what: str) -> bool:
        """Inputs in another frame are dropped: this node does no TF lookups."""
        world = self.get_parameter("world_frame").value
        if world and header.frame_id and header.frame_id != world:
            self.get_logger().warning(f"dropping {what} in frame {header.frame_id!r}; expected {world!r}",
                                      throttle_duration_sec=5.0)
            return False
        return True

    def _receive(self, source: str, update, convert, msg, *args):
        """`update(convert(msg), *args)`. A message that either refuses (`InvalidInput`) is logged and reported
        to the navigator, which stops the robot for refused odometry, pedestrians or goal until a valid one
        arrives, and keeps the last valid walls or companion target."""
        try:
            return update(convert(msg), *args)
        except InvalidInput as exc:
            self.get_logger().warning(f"refusing {source}: {exc}", throttle_duration_sec=1.0)
            self.nav.refuse(source, str(exc))

    def _on_odom(self, msg: Odometry) -> None:
        if self._in_world(msg.header, "odometry"):
            self._receive("odometry", self.nav.update_robot, odometry_to_state, msg, self._now())

    def _on_pedestrians(self, msg: PoseArray) -> None:
        if self._in_world(msg.header, "pedestrians"):
            self._receive("pedestrians", self.nav.update_pedestrians, pose_array_to_positions, msg, self._now(),
                          stamp_seconds(msg.header))

    def _on_track(self, msg: Odometry) -> None:
        if not self._in_world(msg.header, "pedestrian track"):
            return
        try:
            self.nav.update_track(odometry_to_track(msg), self._now())
        except InvalidInput as exc:
            self.get_logger().warning(f"refusing track {msg.child_frame_id!r}: {exc}", throttle_duration_sec=1.0)
            self.nav.refuse_track(msg.child_frame_id, str(exc), self._now())

    def _on_goal(self, msg: PoseStamped) -> None:
        if self._in_world(msg.header, "goal"):
            self._receive("goal", self.nav.set_goal, point_of, msg)
            if self.lifecycle == "active":  # at once: a new goal ends the last one's goal_reached
                self._report(self.nav.check(self._now()))

    def _on_walls(self, msg: Float32MultiArray) -> None:
        self._receive("walls", self.nav.set_walls, walls_from_flat, msg.data)

    def _on_companion(self, msg: PointStamped) -> None:
        if self._in_world(msg.header, "companion target"):
            self._receive("companion", self.nav.update_companion, point_of, msg, self._now())

    # ---------------------------------------------------------------- outputs
    def _on_timer(self) -> None:
        stamp = self.get_clock().now()
        t0 = time.perf_counter()
        try:
            cmd = self.nav.step(stamp.nanoseconds * 1e-9)
        except Exception as exc:  # noqa: BLE001  a failing policy must stop the robot, not leave the last command
            cmd = Command(0.0, 0.0, STEP_FAILED, repr(exc))
        self._step_ms = 1e3 * (time.perf_counter() - t0)
        self._max_step_ms = self._step_ms if math.isnan(self._max_step_ms) else max(self._max_step_ms, self._step_ms)
        self._publish_command(cmd.vx, cmd.vy, cmd.wz, stamp)
        self._report(cmd)

    def _publish_command(self, vx: float, vy: float, wz: float, stamp=None) -> None:
        """cmd_vel as Twist, or TwistStamped stamped with the time the step began, in `base_frame`."""
        if self._stamped:
            msg = TwistStamped()
            msg.header.stamp = (stamp or self.get_clock().now()).to_msg()
            msg.header.frame_id = self.get_parameter("base_frame").value
            fill_twist(msg.twist, vx, vy, wz)
        else:
            msg = fill_twist(Twist(), vx, vy, wz)
        self._cmd_pub.publish(msg)

    def stop(self) -> None:
        """Publish a zero command (when cmd_vel is active)."""
        if self._cmd_pub is not None and self._cmd_pub.is_activated:
            self._publish_command(0.0, 0.0, 0.0)

    def _report(self, cmd: Command) -> None:
        """Log and publish the status when its line changed (`~/status` and `/diagnostics` at once)."""
        self._command = cmd
        line = cmd.status_line()
        if line == self._status:
            return
        if LEVELS.get(cmd.status) == DiagnosticStatus.ERROR:
            self.get_logger().error(f"status: {line}")
        elif LEVELS.get(cmd.status) == DiagnosticStatus.WARN:
            self.get_logger().warning(f"status: {line}")
        else:
            self.get_logger().info(f"status: {line}")
        self.status_pub.publish(String(data=line))
        self._status = line
        self._publish_diagnostics()

    def diagnostic_status(self) -> DiagnosticStatus:
        """The current status as a DiagnosticStatus: level by LEVELS, message the status line, values the
        status, its reason, the lifecycle state, the goal it refers to, what the node runs, and how long the
        last control step and the longest since activation took (a stall shows there)."""
        cmd, nav = self._command, self.nav
        goal = nav.goal if nav is not None else None
        values = {"status": cmd.status, "reason": cmd.reason, "lifecycle": self.lifecycle,
                  "goal_id": str(nav.goal_id if nav is not None else 0),
                  "goal": "" if goal is None else f"{goal[0]:g} {goal[1]:g}",
                  "policy": str(self.get_parameter("policy").value),
                  "kinematics": nav.kinematics if nav is not None else "",
                  "guidance": str(self.get_parameter("guidance").value),
                  "step_ms": f"{self._step_ms:.2f}", "max_step_ms": f"{self._max_step_ms:.2f}"}
        return DiagnosticStatus(level=LEVELS.get(cmd.status, DiagnosticStatus.ERROR),
                                name=f"{self.get_name()}: navigation", message=cmd.status_line(),
                                hardware_id=self.get_fully_qualified_name(),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostic_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)


def main(args=None) -> int:
    """Entry point of `ros2 run colson_ros2 colson_navigator` and `python -m colson_ros2`."""
    rclpy.init(args=args)
    node = ColsonNavigator()
    try:
        if node.autostart and not node.start():
            print(f"colson_navigator: {node.configure_error or 'activation failed'}", file=sys.stderr)
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if rclpy.ok():
            node.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
