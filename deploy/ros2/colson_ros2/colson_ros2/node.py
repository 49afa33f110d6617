"""`colson_navigator`: a ROS 2 node that drives a holonomic base with a colson diffusion policy.

Subscribes (all in the world frame `world_frame`, except the odometry's twist, which is in the body frame):

- `odom` (nav_msgs/Odometry): robot pose and velocity;
- `pedestrians` (geometry_msgs/PoseArray): tracked pedestrian positions; velocities by finite differences;
- `goal_pose` (geometry_msgs/PoseStamped): the goal (RViz's "2D Goal Pose" topic);
- `walls` (std_msgs/Float32MultiArray, optional): wall segments as flat x1 y1 x2 y2 ... (also a parameter);
- `companion_target` (geometry_msgs/PointStamped, optional): the pedestrian to walk with.

Publishes `cmd_vel` (geometry_msgs/Twist, body frame: linear.x forward, linear.y left, angular 0) every
`period` seconds, a zero twist whenever the step's status is not "ok", and `~/status` (std_msgs/String,
latched) on every change of the status line, e.g. ``invalid_odometry: pose.pose.position.x is nan, not a
finite number``. A message with a NaN, infinite or absurd value is refused (see `colson_ros2.conversions`):
refused odometry, pedestrians or goal stop the robot until valid ones arrive. See the package README.
"""

from __future__ import annotations

import sys

import rclpy
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from std_msgs.msg import Float32MultiArray, String

from colson_ros2.conversions import (InvalidInput, fill_twist, odometry_to_state, point_of,
                                     pose_array_to_positions, stamp_seconds, walls_from_flat)
from colson_ros2.navigator import Command, Navigator, NavigatorConfig

TOPICS = {"odom_topic": "odom", "pedestrians_topic": "pedestrians", "goal_topic": "goal_pose",
          "walls_topic": "walls", "companion_topic": "companion_target", "cmd_vel_topic": "cmd_vel",
          "status_topic": "~/status"}
STATUS_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable and latched: a monitor that subscribes late still gets the current status."""
STEP_FAILED = "step_failed"
"""Status of a control step that raised (the exception is its reason); the robot stops as for any other."""


class ColsonNavigator(Node):
    """The node; every parameter of `NavigatorConfig` is a ROS parameter of the same name.

    Args:
        navigator: an already built `Navigator` (tests); built from the parameters when None.
        **node_kwargs: passed to `rclpy.node.Node` (context, parameter_overrides, ...).
    """

    def __init__(self, navigator: Navigator | None = None, **node_kwargs):
        super().__init__("colson_navigator", **node_kwargs)
        defaults = NavigatorConfig()
        loose = ParameterDescriptor(dynamic_typing=True)  # v_pref: 1 in a YAML file is fine; the config checks
        cfg = NavigatorConfig(**{name: self.declare_parameter(name, getattr(defaults, name), loose).value
                                 for name in defaults.__dataclass_fields__})
        topics = {k: self.declare_parameter(k, v).value for k, v in TOPICS.items()}
        self.world_frame = self.declare_parameter("world_frame", "odom").value
        self.declare_parameter("walls", Parameter.Type.DOUBLE_ARRAY)
        self.nav = navigator or Navigator(cfg)
        try:
            self.nav.set_walls(walls_from_flat(self.get_parameter("walls").value))
        except ParameterUninitializedException:
            pass
        self._status = None

        self.cmd_pub = self.create_publisher(Twist, topics["cmd_vel_topic"], 10)
        self.status_pub = self.create_publisher(String, topics["status_topic"], STATUS_QOS)
        # Sensor QoS (best effort) also accepts reliable publishers; goals and walls stay reliable.
        self.create_subscription(Odometry, topics["odom_topic"], self._on_odom, qos_profile_sensor_data)
        self.create_subscription(PoseArray, topics["pedestrians_topic"], self._on_pedestrians,
                                 qos_profile_sensor_data)
        self.create_subscription(PoseStamped, topics["goal_topic"], self._on_goal, 10)
        self.create_subscription(Float32MultiArray, topics["walls_topic"], self._on_walls, 10)
        self.create_subscription(PointStamped, topics["companion_topic"], self._on_companion, 10)
        self.create_timer(cfg.period, self._on_timer)
        self.get_logger().info(f"policy {cfg.policy}, v_pref {cfg.v_pref} m/s, guidance "
                               f"{' '.join(cfg.guidance) or 'none'}, every {cfg.period} s -> "
                               f"{topics['cmd_vel_topic']}")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _in_world(self, header, what: str) -> bool:
        """Inputs in another frame are dropped: this node does no TF lookups."""
        if self.world_frame and header.frame_id and header.frame_id != self.world_frame:
            self.get_logger().warning(f"dropping {what} in frame {header.frame_id!r}; expected "
                                      f"{self.world_frame!r}", throttle_duration_sec=5.0)
            return False
        return True

    def _receive(self, source: str, update, convert, msg, *args) -> None:
        """`update(convert(msg), *args)`. A message that either refuses (`InvalidInput`) is logged and reported
        to the navigator, which stops the robot for refused odometry, pedestrians or goal until a valid one
        arrives, and keeps the last valid walls or companion target."""
        try:
            update(convert(msg), *args)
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

    def _on_goal(self, msg: PoseStamped) -> None:
        if self._in_world(msg.header, "goal"):
            self._receive("goal", self.nav.set_goal, point_of, msg)

    def _on_walls(self, msg: Float32MultiArray) -> None:
        self._receive("walls", self.nav.set_walls, walls_from_flat, msg.data)

    def _on_companion(self, msg: PointStamped) -> None:
        if self._in_world(msg.header, "companion target"):
            self._receive("companion", self.nav.update_companion, point_of, msg, self._now())

    def _on_timer(self) -> None:
        try:
            cmd = self.nav.step(self._now())
        except Exception as exc:  # a failing policy must stop the robot, not leave the last command standing
            cmd = Command(0.0, 0.0, STEP_FAILED, repr(exc))
        line = cmd.status_line()
        if line != self._status:
            if cmd.status == STEP_FAILED:
                self.get_logger().error(f"status: {line}")
            elif cmd.reason:  # a refused input or a non-finite action
                self.get_logger().warning(f"status: {line}")
            else:
                self.get_logger().info(f"status: {line}")
            self.status_pub.publish(String(data=line))
            self._status = line
        self.cmd_pub.publish(fill_twist(Twist(), cmd.vx, cmd.vy))

    def stop(self) -> None:
        """Publish a zero twist."""
        self.cmd_pub.publish(fill_twist(Twist()))


def main(args=None) -> int:
    """Entry point of `ros2 run colson_ros2 colson_navigator` and `python -m colson_ros2`."""
    rclpy.init(args=args)
    try:
        node = ColsonNavigator()
    except (ValueError, FileNotFoundError) as exc:
        print(f"colson_navigator: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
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
