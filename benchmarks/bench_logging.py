"""What one rclpy log line costs the calling thread (the planner node's request log:
flexarm_planner/ros/request_log.py): INFO (printed) and DEBUG (below the logger's level) calls
from a node's logger, stderr sent to /dev/null so the terminal does not count.

    .venv/bin/python benchmarks/bench_logging.py [--calls 2000]
"""
from __future__ import annotations

import argparse
import os
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_logging")
    log = node.get_logger()
    line = ("planned with bpnn (network +gn2) in 1.4 ms: predicted J 1234.56 (qc 4567.89, "
            "suppression 73.0 %)")
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        figures = {}
        for name, call in (("INFO (printed)", log.info), ("DEBUG (not printed)", log.debug)):
            for _ in range(50):
                call(line)
            t = time.perf_counter()
            for _ in range(args.calls):
                call(line)
            figures[name] = (time.perf_counter() - t) / args.calls
    finally:
        os.dup2(saved, 2)
        os.close(devnull)
        node.destroy_node()
        rclpy.try_shutdown()
    for name, sec in figures.items():
        print(f"{name:20s}: {1e6 * sec:8.1f} us per call ({args.calls} calls)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
