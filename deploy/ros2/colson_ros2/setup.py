"""Build script for colcon (ament_python) and pip alike."""

from setuptools import setup

PACKAGE = "colson_ros2"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="ROS 2 lifecycle node that drives a robot through a crowd with a colson diffusion policy.",
    license="MIT",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "README.md"]),
        (f"share/{PACKAGE}/config", ["config/navigator.yaml"]),
    ],
    python_requires=">=3.10",
    # rclpy and the message packages come from a ROS 2 install or from the `wheels` extra.
    install_requires=["setuptools", "numpy", "colson-nav"],
    extras_require={"wheels": ["ros-rclpy[fastrtps]", "ros-geometry-msgs", "ros-nav-msgs", "ros-std-msgs",
                               "ros-lifecycle-msgs", "ros-diagnostic-msgs"],
                    "test": ["pytest"]},
    zip_safe=True,
    entry_points={"console_scripts": [f"colson_navigator = {PACKAGE}.node:main"]},
)
