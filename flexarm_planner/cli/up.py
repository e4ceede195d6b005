"""``flexarm up``: start the planner and the simulator as child processes (no ros2 launch).

DDS stays on loopback unless the caller set ROS_AUTOMATIC_DISCOVERY_RANGE itself; Ctrl-C
stops both nodes cleanly.  If one node exits, the other is stopped too.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", metavar="FILE", help="arm parameters YAML for both nodes")
    parser.add_argument("--model", metavar="FILE", help="BPNN model file of the planner")
    parser.add_argument("--method", choices=("qc", "pso", "bpnn"), help="planner default method")


def node_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start_nodes(arm=None, model=None, method=None, env=None, **popen) -> list[subprocess.Popen]:
    """Start ``flexarm sim`` and ``flexarm planner`` as child processes."""
    base = [sys.executable, "-m", "flexarm_planner.cli"]
    sim = base + ["sim"] + (["--arm", arm] if arm else [])
    planner = base + ["planner"] + (["--arm", arm] if arm else []) + \
        (["--model", model] if model else []) + (["--method", method] if method else [])
    env = env or node_env()
    return [subprocess.Popen(sim, env=env, **popen), subprocess.Popen(planner, env=env, **popen)]


def stop_nodes(procs: list[subprocess.Popen], timeout: float = 10.0, grace: float = 0.0) -> None:
    """Let the children exit on their own for ``grace`` s (after a terminal Ctrl-C they got the
    SIGINT already; a second one makes rclpy log errors), then SIGINT (a clean rclpy shutdown)
    each child still running and wait; kill stragglers."""
    deadline = time.monotonic() + grace
    while grace > 0 and time.monotonic() < deadline and any(p.poll() is None for p in procs):
        time.sleep(0.05)
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run(args: argparse.Namespace) -> int:
    env = node_env()
    print(f"flexarm up: starting simulator and planner (ROS_DOMAIN_ID="
          f"{env.get('ROS_DOMAIN_ID', '0')}, ROS_AUTOMATIC_DISCOVERY_RANGE="
          f"{env['ROS_AUTOMATIC_DISCOVERY_RANGE']}); Ctrl-C stops both", flush=True)
    procs = start_nodes(args.arm, args.model, args.method, env=env)
    rc = 0
    try:
        while all(p.poll() is None for p in procs):
            time.sleep(0.2)
        rc = next(p.returncode for p in procs if p.poll() is not None) or 0
        print(f"flexarm up: a node exited with code {rc}; stopping the other", file=sys.stderr)
        stop_nodes(procs, grace=2.0)
    except KeyboardInterrupt:
        # The children got the same SIGINT from the terminal; give them time to shut down.
        try:
            stop_nodes(procs, grace=10.0)
        except KeyboardInterrupt:
            for p in procs:
                p.kill()
        print("flexarm up: stopped", flush=True)
        return 0
    finally:
        stop_nodes(procs)
    return rc
