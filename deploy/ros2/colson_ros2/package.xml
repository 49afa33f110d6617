<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>colson_ros2</name>
  <version>0.1.0</version>
  <description>ROS 2 lifecycle node that drives a robot through a crowd with a colson diffusion policy.</description>
  <maintainer email="colson@example.org">colson maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- colson itself is the pip distribution colson-nav (pip install -e <colson checkout>), imported as colson;
       rosdep has no key for it (the PyPI name colson is an unrelated project). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
