"""Test node: a PlanTrajectory server that echoes the request back in a checkable way.

Prints "READY <json>" once the service is up; the json carries the DDS environment it runs with.
Echo rules (asserted by test_ros_roundtrip.py):
  trajectory.joint_names = request.joint_names
  trajectory.points      = [start, goal], time_from_start 0 and duration
  objective = 2 * duration, objective_qc = seed, planning_time = sum(start.positions)
  method = method reversed, success = execute, warnings = [env json]
  message = "echo <pid>"
  the structured outcome (issue 30) from the request's fields, the robustness fields included:
  outcome = len(joint_names), candidate_source = method, candidate_head = int(payload_lower),
  candidate_exemplar = int(payload_upper), candidate_scale = stiffness_uncertainty,
  refinement_steps = seed
"""
import json
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from flexarm_interfaces.srv import PlanTrajectory


def env_info():
    return {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}


class EchoPlanner(Node):
    def __init__(self, service_name):
        super().__init__("echo_plan_server")
        self.srv = self.create_service(PlanTrajectory, service_name, self.on_request)

    def on_request(self, req, resp):
        resp.success = bool(req.execute)
        resp.message = f"echo {os.getpid()}"
        resp.trajectory.joint_names = list(req.joint_names)
        start, goal = req.start, req.goal
        start.time_from_start.sec = 0
        secs = int(req.duration)
        goal.time_from_start.sec = secs
        goal.time_from_start.nanosec = int(round((req.duration - secs) * 1e9))
        resp.trajectory.points = [start, goal]
        resp.objective = 2.0 * req.duration
        resp.objective_qc = float(req.seed)
        resp.planning_time = float(sum(req.start.positions))
        resp.method = req.method[::-1]
        resp.warnings = [json.dumps(env_info())]
        resp.outcome = len(req.joint_names)
        resp.candidate_source = req.method
        resp.candidate_head = int(req.payload_lower)
        resp.candidate_exemplar = int(req.payload_upper)
        resp.candidate_scale = float(req.stiffness_uncertainty)
        resp.refinement_steps = int(req.seed)
        return resp


def main():
    service_name = sys.argv[1] if len(sys.argv) > 1 else "plan_trajectory"
    rclpy.init()
    node = EchoPlanner(service_name)
    print("READY " + json.dumps(env_info()), flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
