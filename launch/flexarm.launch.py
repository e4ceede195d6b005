"""Start the flexarm planner and simulator nodes (needs a full ROS 2 install: `ros2 launch`).

    ros2 launch flexarm flexarm.launch.py

Without a full ROS install (PyPI wheels only) use `flexarm up` instead.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory("flexarm"), "config")
    arm = os.path.join(config, "arm.yaml")
    return LaunchDescription([
        Node(
            package="flexarm",
            executable="flexarm_planner_node",
            name="planner",
            namespace="flexarm",
            output="screen",
            parameters=[{"arm_file": arm}, os.path.join(config, "planner.yaml")],
        ),
        Node(
            package="flexarm",
            executable="flexarm_sim_node",
            name="sim",
            namespace="flexarm",
            output="screen",
            parameters=[{"arm_file": arm}, os.path.join(config, "sim.yaml")],
        ),
    ])
