"""`python -m colson_ros2`: run the node where `ros2 run` is not available (pip-installed ROS 2 wheels)."""

import sys

from colson_ros2.node import main

sys.exit(main())
