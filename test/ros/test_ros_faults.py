"""Faults (issue 14): a client killed in the middle of a request, the planner restarted while
a client waits, the simulator restarted; the system keeps serving."""
import signal
import threading
import time

import pytest

from conftest import NodeProcess, start_node
from support.ros_helpers import GOAL, cli

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: a client that sends one long pso request and then just spins (killed by the test)
SENDER = r"""
import sys, rclpy
from flexarm_interfaces.srv import PlanTrajectory
from flexarm_planner.ros.qos import service_qos
rclpy.init()
node = rclpy.create_node("doomed_client")
cli = node.create_client(PlanTrajectory, sys.argv[1], qos_profile=service_qos())
assert cli.wait_for_service(timeout_sec=60)
req = PlanTrajectory.Request()
req.start.positions = [0.0, 0.0, 0.0]
req.goal.positions = [1.0, 0.5, -1.0]
req.duration = 1.0
req.method = "pso"
fut = cli.call_async(req)
print("SENT", flush=True)
rclpy.spin(node)
"""

SLOW_PSO = ("--pso-particles", "99", "--pso-iterations", "150", "--pso-polish", "0")


def _planner(ns, *extra):
    return start_node(*cli("planner", *extra, "--ros-args", "-r", f"__ns:={ns}"),
                      ready="planner ready", timeout=90)


def test_client_killed_during_a_request_planner_keeps_serving():
    from flexarm_planner.ros.client import SystemClient, plan_request

    planner = _planner("/fault1", *SLOW_PSO)
    client = None
    try:
        doomed = NodeProcess(["-c", SENDER, "/fault1/plan_trajectory"])
        doomed.wait_for_line("SENT", timeout=60)
        time.sleep(0.3)
        doomed.proc.send_signal(signal.SIGKILL)
        doomed.stop()
        # the planner finishes the dead client's search and its answer goes nowhere
        planner.wait_for_line("planned with pso", timeout=300)
        client = SystemClient(namespace="/fault1", name="test_fault_survivor", retries=0)
        client.wait_for_system(60, sim=False)
        resp = client.plan(plan_request(GOAL, method="qc"), timeout=30)
        assert resp.success, resp.message
        assert planner.proc.poll() is None
        assert "Traceback" not in planner.output
    finally:
        if client is not None:
            client.close()
        planner.stop()


#: the client's attempt timeout: longer than a second planner takes to start (a few seconds),
#: and a retry left if it is slower
ATTEMPT = 12.0


def test_planner_restarted_while_a_client_waits():
    from flexarm_planner.ros.client import SystemClient, call_with_retries, plan_request

    first = _planner("/fault2", *SLOW_PSO)
    client = SystemClient(namespace="/fault2", name="test_fault_waiter")
    second = None
    try:
        client.wait_for_system(60, sim=False)
        lines = []
        t0 = time.monotonic()
        outcome = {}

        def ask():
            try:
                outcome["resp"] = call_with_retries(
                    client.plan_client, plan_request(GOAL, method="pso", seed=1), client._wait,
                    attempt_timeout=ATTEMPT, retries=3, log=lines.append)
            except TimeoutError as exc:
                outcome["error"] = exc

        asker = threading.Thread(target=ask)
        asker.start()
        time.sleep(1.0)  # the pso request is being planned by the first planner
        first.proc.send_signal(signal.SIGKILL)
        first.stop()
        second = _planner("/fault2", "--pso-particles", "6", "--pso-iterations", "3",
                          "--pso-polish", "0")
        asker.join(200)
        assert not asker.is_alive()
        assert "resp" in outcome, outcome
        resp = outcome["resp"]
        assert resp.success and resp.method == "pso", resp.message
        assert any("sending the request again" in ln for ln in lines), lines
        assert time.monotonic() - t0 >= ATTEMPT  # the first attempt timed out
        second.wait_for_line("planned with pso", timeout=10)
    finally:
        client.close()
        if second is not None:
            second.stop()
        first.stop()


def test_planner_gone_gives_a_clear_timeout():
    from flexarm_planner.ros.client import SystemClient, plan_request

    planner = _planner("/fault3")
    client = SystemClient(namespace="/fault3", name="test_fault_gone", retries=1)
    try:
        client.wait_for_system(60, sim=False)
        planner.proc.send_signal(signal.SIGKILL)
        planner.stop()
        with pytest.raises(TimeoutError, match=r"no response from /fault3/plan_trajectory "
                                               r"within 3 s \(2 attempts\)"):
            client.plan(plan_request(GOAL, method="qc"), timeout=3.0)
    finally:
        client.close()


def test_simulator_restarted_system_keeps_serving():
    from flexarm_planner.ros.client import SystemClient, plan_request

    ns = ("--ros-args", "-r", "__ns:=/fault4")
    sim = start_node(*cli("sim", "--settle-time", "0.2", *ns), ready="simulator ready",
                     timeout=90)
    planner = _planner("/fault4")
    client = SystemClient(namespace="/fault4", name="test_fault_sim")
    sim2 = None
    try:
        client.wait_for_system(60)
        sim.proc.send_signal(signal.SIGKILL)
        sim.stop()
        sim2 = start_node(*cli("sim", "--settle-time", "0.2", *ns), ready="simulator ready",
                          timeout=90)
        client.wait_for_system(60)  # joint_states flow again, reset is served
        assert client.reset().success
        resp, summary, _ = client.execute_and_measure(plan_request(GOAL, method="bpnn"))
        assert resp.success and summary.duration == pytest.approx(1.0)
        sim2.wait_for_line("motion 1 finished", timeout=10)
    finally:
        client.close()
        planner.stop()
        if sim2 is not None:
            sim2.stop()
        sim.stop()
