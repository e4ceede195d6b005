"""Simulator cost against long trajectories (issue 14), in process, one core:

1. the simulator's step cost (RK4 at 1e-4 s, what the node does 10^4 times a second) on a
   2-knot trajectory and on trajectories of 2,000 and 200,000 knots: the ratio to the 2-knot
   cost (the segment lookup is a bisection; it was a linear scan, whose cost grew with the
   knot count);
2. what the node does with an incoming trajectory of K points: deserialize it (rclpy, the
   cost max_trajectory_points bounds), convert it (trajectory_from_msg) and check it
   (check_trajectory), in ms.

    .venv/bin/python benchmarks/bench_sim_input.py
"""
from __future__ import annotations

import gc
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_name, single_core  # noqa: E402

PINNED = single_core()

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _best(fn, repeat=5):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> int:
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.physics.trajectory import Trajectory
    from flexarm_planner.ros.conversions import trajectory_from_msg, trajectory_to_msg
    from flexarm_sim.node import check_trajectory
    from flexarm_sim.simulator import CoupledSimulator

    arm = default_arm()
    print(f"bench_sim_input: {cpu_name()}, pinned: {PINNED}")
    steps = 2000  # 0.2 s of simulated time

    def trajectory(k):
        t = np.linspace(0.0, 20.0, k)
        knots = np.zeros((k, 3, 3))
        knots[:, :, 0] = 0.2 * np.sin(t)[:, None]
        return Trajectory(t, knots)

    base = None
    for k in (2, 1000, 200_000):
        sim = CoupledSimulator(arm)
        sim.set_trajectory(trajectory(k))
        sim.step(10)  # compiled
        sim.t = 10.0  # mid-trajectory: a linear scan would walk half the knots
        cost = _best(lambda: sim.step(steps)) / steps
        base = base or cost
        print(f"  step cost, {k:>7} knots: {cost * 1e6:7.2f} us per RK4 step "
              f"(x{cost / base:.2f} the 2-knot cost)")
    for k in (100, 1000, 10_000):
        msg = trajectory_to_msg(trajectory(k))
        data = serialize_message(msg)
        gc.disable()
        t_des = _best(lambda: deserialize_message(data, JointTrajectory), 3)
        gc.enable()
        m = deserialize_message(data, JointTrajectory)
        t_conv = _best(lambda: trajectory_from_msg(m, list(arm.joint_names)), 3)
        tr = trajectory_from_msg(m, list(arm.joint_names))
        t_chk = _best(lambda: check_trajectory(tr, arm.lower, arm.upper), 3)
        print(f"  incoming trajectory of {k:>6} points ({len(data) / 1e6:.2f} MB): deserialize "
              f"{t_des * 1e3:7.1f} ms, convert {t_conv * 1e3:6.1f} ms, check "
              f"{t_chk * 1e3:6.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
