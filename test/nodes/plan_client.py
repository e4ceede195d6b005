"""Test node: call PlanTrajectory once and print the response as JSON ("RESULT <json>")."""
import json
import sys

import rclpy

from flexarm_interfaces.srv import PlanTrajectory


def main():
    service_name = sys.argv[1] if len(sys.argv) > 1 else "plan_trajectory"
    rclpy.init()
    node = rclpy.create_node("plan_client")
    try:
        cli = node.create_client(PlanTrajectory, service_name)
        if not cli.wait_for_service(timeout_sec=20.0):
            print("ERROR service not available", flush=True)
            return 1
        req = PlanTrajectory.Request()
        req.joint_names = ["joint1", "joint2", "joint3"]
        req.start.positions = [0.1, 0.2, 0.3]
        req.goal.positions = [1.0, -0.5, 0.25]
        req.goal.velocities = [0.0, 0.0, 0.0]
        req.duration = 1.5
        req.method = "pso"
        req.seed = 7
        req.execute = True
        req.stiffness_uncertainty = 0.2
        req.payload_lower = 1.0
        req.payload_upper = 4.0
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=20.0)
        r = fut.result()
        if r is None:
            print("ERROR no response", flush=True)
            return 1
        out = {
            "success": r.success, "message": r.message, "method": r.method,
            "objective": r.objective, "objective_qc": r.objective_qc,
            "planning_time": r.planning_time, "warnings": list(r.warnings),
            "joint_names": list(r.trajectory.joint_names),
            "outcome": r.outcome, "candidate_source": r.candidate_source,
            "candidate_head": r.candidate_head, "candidate_exemplar": r.candidate_exemplar,
            "candidate_scale": r.candidate_scale, "refinement_steps": r.refinement_steps,
            "points": [[list(p.positions), list(p.velocities),
                        p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec]
                       for p in r.trajectory.points],
        }
        print("RESULT " + json.dumps(out), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
