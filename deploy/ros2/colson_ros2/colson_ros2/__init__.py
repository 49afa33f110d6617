"""ROS 2 deployment of colson policies: the `colson_navigator` node.

`conversions` and `navigator` import neither rclpy nor any message package, so they are usable and tested
without ROS; only `node` needs rclpy.
"""
