"""`colson_navigator`: a ROS 2 node that drives a holonomic base with a colson diffusion policy.

Subscribes (all in the world frame `world_frame`, except the odometry's twist, which is in the body frame):

- `odom` (nav_msgs/Odometry): robot pose and velocity;
- `pedestrians` (geometry_msgs/PoseArray): tracked pedestrian positions; velocities by finite differences;
- `goal_pose` (geometry_msgs/PoseStamped): the goal (RViz's "2D Goal Pose" topic);
- `walls` (std_msgs/Float32MultiArray, optional): wall segments as flat x1 y1 x2 y2 ... (also a parameter);
- `companion_target` (geometry_msgs/PointStamped, optional): the pedestrian to walk with.

Publishes `cmd_vel` (geometry_msgs/Twist, body frame: linear.x forward, linear.y left, angular 0) every
`period` seconds; a zero twist whenever `Navigator.status` is not "ok". See the package README.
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
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float32MultiArray

from colson_ros2.conversions import (fill_twist, odometry_to_state, point_of, pose_array_to_positions,
                                     stamp_seconds, walls_from_flat)
from colson_ros2.navigator import Navigator, NavigatorConfig

TOPICS = {"odom_topic": "odom", "pedestrians_topic": "pedestrians", "goal_topic": "goal_pose",
          "walls_topic": "walls", "companion_topic": "companion_target", "cmd_vel_topic": "cmd_vel"}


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

    def _on_odom(self, msg: Odometry) -> None:
        if self._in_world(msg.header, "odometry"):
            self.nav.update_robot(odometry_to_state(msg), self._now())

    def _on_pedestrians(self, msg: PoseArray) -> None:
        if self._in_world(msg.header, "pedestrians"):
            self.nav.update_pedestrians(pose_array_to_positions(msg), self._now(), stamp_seconds(msg.header))

    def _on_goal(self, msg: PoseStamped) -> None:
        if self._in_world(msg.header, "goal"):
            self.nav.set_goal(point_of(msg))

    def _on_walls(self, msg: Float32MultiArray) -> None:
        try:
            self.nav.set_walls(walls_from_flat(msg.data))
        except ValueError as exc:
            self.get_logger().error(f"ignoring walls: {exc}")

    def _on_companion(self, msg: PointStamped) -> None:
        if self._in_world(msg.header, "companion target"):
            self.nav.update_companion(point_of(msg), self._now())

    def _on_timer(self) -> None:
        try:
            cmd = self.nav.step(self._now())
        except Exception as exc:  # a failing policy must stop the robot, not leave the last command standing
            self.get_logger().error(f"policy step failed: {exc!r}", throttle_duration_sec=5.0)
            self.stop()
            return
        if cmd.status != self._status:
            self.get_logger().info(f"status: {cmd.status}")
            self._status = cmd.status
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
