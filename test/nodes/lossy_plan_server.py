"""Test node: a PlanTrajectory server whose first ``hold`` answers come late.

    python lossy_plan_server.py SERVICE HOLD DELAY

The first HOLD requests are answered only after DELAY s (to a client with a shorter attempt
timeout they are lost); later ones at once.  Answers are success = true, message
"answer <k>" (k counts requests from 1), the trajectory start -> goal in 1 s.  MultiThreadedExecutor + reentrant group, so a held
request does not block the next one.  Prints "READY" when the service is up.
"""
import sys
import threading

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

from flexarm_interfaces.srv import PlanTrajectory


def main():
    service, hold, delay = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("lossy_plan_server")
    lock = threading.Lock()
    count = [0]
    # a held answer waits on this, not in a sleep: at shutdown (SIGTERM, SIGINT) the executor
    # joins its threads, and a held one would keep the process alive for the rest of its delay
    stopping = threading.Event()

    def on_request(req, resp):
        with lock:
            count[0] += 1
            k = count[0]
        if k <= hold:
            stopping.wait(delay)
        resp.success = True
        resp.message = f"answer {k}"
        resp.method = req.method
        resp.candidate = resp.candidate_source = "qc"  # the straight move, as a planner says it
        resp.trajectory.joint_names = ["joint1", "joint2", "joint3"]
        goal = req.goal
        goal.time_from_start.sec = 1
        resp.trajectory.points = [req.start, goal]
        print(f"answered request {k}", flush=True)
        return resp

    node.create_service(PlanTrajectory, service, on_request,
                        callback_group=ReentrantCallbackGroup())
    ex = MultiThreadedExecutor(num_threads=4)
    ex.add_node(node)
    print("READY", flush=True)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stopping.set()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
