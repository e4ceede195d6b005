"""``flexarm planner``: run the planner node (service /flexarm/plan_trajectory)."""
from __future__ import annotations

import argparse

# The heavy modules (rclpy, the node and the parameter table, which imports rclpy and the core)
# are imported inside the functions that use them, so that `flexarm --help` and the other
# subcommands never load them (cli/__init__.py; tested by test_cli).  None of these imports
# avoids a cycle.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", metavar="FILE", help="arm parameters YAML (parameter arm_file)")
    parser.add_argument("--model", metavar="FILE",
                        help="BPNN model file (parameter model_file; 'none' disables bpnn)")
    parser.add_argument("--method", choices=("qc", "pso", "bpnn"),
                        help="default method (parameter default_method)")
    parser.add_argument("--pso-particles", type=int, metavar="N", help="parameter pso.particles")
    parser.add_argument("--pso-iterations", type=int, metavar="N", help="parameter pso.iterations")
    parser.add_argument("--pso-polish", type=int, metavar="N",
                        help="parameter pso.polish_iterations")
    parser.add_argument("--default-allowed-planning-time", type=float, metavar="S",
                        help="parameter default_allowed_planning_time [s] (requests with 0)")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                        help="further ROS arguments after --ros-args (e.g. -p name:=value, -r "
                             "__ns:=/other)")


def run(args: argparse.Namespace) -> int:
    from flexarm_planner.ros.planner_node import main
    from flexarm_planner.ros.params import ros_arguments

    return main(["flexarm_planner_node"] + ros_arguments(args, {
        "arm": "arm_file", "model": "model_file", "method": "default_method",
        "pso_particles": "pso.particles", "pso_iterations": "pso.iterations",
        "pso_polish": "pso.polish_iterations",
        "default_allowed_planning_time": "default_allowed_planning_time"}))
