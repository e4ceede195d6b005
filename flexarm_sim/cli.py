"""``flexarm sim``: run the coupled flexible-arm simulator node."""
from __future__ import annotations

import argparse

# The heavy modules (rclpy, the node and the parameter table, which imports rclpy and the core)
# are imported inside the functions that use them, so that `flexarm --help` and the other
# subcommands never load them (cli/__init__.py; tested by test_cli).  None of these imports
# avoids a cycle.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", metavar="FILE", help="arm parameters YAML (parameter arm_file)")
    parser.add_argument("--rate", type=float, metavar="HZ", help="parameter publish_rate")
    parser.add_argument("--step", type=float, metavar="S", help="parameter step (default 1e-4)")
    parser.add_argument("--settle-time", type=float, metavar="S", help="parameter settle_time")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                        help="further ROS arguments after --ros-args (e.g. -p name:=value)")


def run(args: argparse.Namespace) -> int:
    from flexarm_sim.node import main
    from flexarm_planner.ros.params import ros_arguments

    return main(["flexarm_sim_node"] + ros_arguments(args, {
        "arm": "arm_file", "rate": "publish_rate", "step": "step",
        "settle_time": "settle_time"}))
