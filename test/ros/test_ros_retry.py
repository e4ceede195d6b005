"""Clients retry a planning request that got no response (issue 14): `flexarm plan`,
SystemClient and call_with_retries, against a server that answers its first requests late."""
import subprocess
import sys

import pytest

from conftest import TEST_DIR, ros_env

pytestmark = pytest.mark.ros

SERVER = TEST_DIR / "nodes" / "lossy_plan_server.py"


def _plan(service, *args, timeout=120):
    return subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "plan", "--goal", "0.1",
                           "0.2", "0.3", "--method", "qc", "--service", service, *args],
                          capture_output=True, text=True, timeout=timeout, env=ros_env())


def test_flexarm_plan_retries_a_lost_response(node_starter):
    server = node_starter(str(SERVER), "/retry1/plan_trajectory", "1", "8.0", ready="READY")
    r = _plan("/retry1/plan_trajectory", "--response-timeout", "2", "--retries", "2", "--json")
    assert r.returncode == 0, r.stderr
    assert ("no response from /retry1/plan_trajectory within 2 s (attempt 1 of 3); sending the "
            "request again (planning is idempotent)") in r.stderr
    assert r.stderr.count("sending the request again") == 1
    server.wait_for_line("answered request 2", timeout=10)


def test_flexarm_plan_gives_up_after_the_retries(node_starter):
    node_starter(str(SERVER), "/retry2/plan_trajectory", "5", "30.0", ready="READY")
    r = _plan("/retry2/plan_trajectory", "--response-timeout", "1", "--retries", "1")
    assert r.returncode == 8  # UNAVAILABLE
    assert r.stderr.count("sending the request again") == 1
    assert "no response from /retry2/plan_trajectory within 1 s (2 attempts)" in r.stderr


def test_system_client_retries(node_starter):
    from flexarm_planner.ros.client import SystemClient, plan_request

    node_starter(str(SERVER), "/retry3/plan_trajectory", "1", "8.0", ready="READY")
    client = SystemClient(namespace="/retry3", name="test_retry_client", retries=1)
    try:
        client.wait_for_system(30, sim=False)
        resp = client.plan(plan_request([0.1, 0.2, 0.3], method="qc"), timeout=2.0)
        assert resp.success and resp.message == "answer 2"
        assert client.retried == 1
    finally:
        client.close()
