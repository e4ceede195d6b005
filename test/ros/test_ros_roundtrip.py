"""PlanTrajectory round trip between separate processes, with the project's own service type."""
import json
import os
import subprocess
import sys
import uuid

import pytest

from conftest import DOMAIN_ID, TEST_DIR, ros_env

pytestmark = pytest.mark.ros

SERVER = TEST_DIR / "nodes" / "echo_plan_server.py"
CLIENT = TEST_DIR / "nodes" / "plan_client.py"


def _service_name():
    return "plan_trajectory_" + uuid.uuid4().hex[:8]


def _check_echo(r, server_pid_env):
    assert r["success"] is True  # execute=True echoed
    assert r["message"].startswith("echo ")
    assert r["method"] == "osp"  # "pso" reversed
    assert r["objective"] == pytest.approx(3.0)  # 2 * duration
    assert r["objective_qc"] == pytest.approx(7.0)  # seed
    assert r["planning_time"] == pytest.approx(0.6)  # sum(start.positions)
    assert r["joint_names"] == ["joint1", "joint2", "joint3"]
    assert len(r["points"]) == 2
    assert r["points"][0][0] == pytest.approx([0.1, 0.2, 0.3])
    assert r["points"][1][0] == pytest.approx([1.0, -0.5, 0.25])
    assert r["points"][1][2] == pytest.approx(1.5)
    env = json.loads(r["warnings"][0])
    assert env == server_pid_env
    # the outcome and candidate fields, and the request's robustness fields, travel too
    assert r["outcome"] == 3  # OUTCOME_OUTSIDE_DOMAIN: three joint names
    assert (r["candidate_source"], r["candidate_head"], r["candidate_exemplar"],
            r["candidate_scale"], r["refinement_steps"]) == ("pso", 1, 4, 0.2, 7)


def test_env_is_isolated():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 0 <= int(os.environ["ROS_DOMAIN_ID"]) <= 232  # Fast DDS: ports fit below 65536
    assert os.environ["ROS_DOMAIN_ID"] == str(DOMAIN_ID)
    out = subprocess.run(
        [sys.executable, "-c",
         "import os;print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], os.environ['ROS_DOMAIN_ID'])"],
        capture_output=True, text=True, check=True).stdout.split()
    assert out == ["LOCALHOST", str(DOMAIN_ID)]


def test_roundtrip_two_subprocesses(node_starter):
    """Server in one child process, client in another."""
    name = _service_name()
    server = node_starter(SERVER, name)
    ready_env = json.loads(server.wait_for_line("READY").split(" ", 1)[1])
    expected_env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    assert ready_env == expected_env
    res = subprocess.run([sys.executable, str(CLIENT), name], env=ros_env(),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    line = next(l for l in res.stdout.splitlines() if l.startswith("RESULT "))
    _check_echo(json.loads(line.split(" ", 1)[1]), expected_env)


def test_roundtrip_pytest_process_client(node_starter):
    """Server in a child process, client in the pytest process."""
    import rclpy
    from rclpy.context import Context

    from flexarm_interfaces.srv import PlanTrajectory

    name = _service_name()
    node_starter(SERVER, name)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("pytest_plan_client", context=ctx)
        cli = node.create_client(PlanTrajectory, name)
        assert cli.wait_for_service(timeout_sec=20.0)
        req = PlanTrajectory.Request()
        req.joint_names = ["a", "b"]
        req.start.positions = [0.5, 0.25]
        req.start.accelerations = [1.0, 2.0]
        req.goal.positions = [1.0, 1.0]
        req.duration = 2.25
        req.method = "bpnn"
        req.seed = 123
        req.execute = False
        req.stiffness_uncertainty = 0.35
        req.payload_lower, req.payload_upper = 2.0, 5.5
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        fut = cli.call_async(req)
        ex.spin_until_future_complete(fut, timeout_sec=20.0)
        r = fut.result()
        assert r is not None, "no response within 20 s"
        assert r.success is False
        assert r.method == "nnpb"
        assert r.objective == pytest.approx(4.5)
        assert r.objective_qc == pytest.approx(123.0)
        assert r.planning_time == pytest.approx(0.75)
        assert list(r.trajectory.joint_names) == ["a", "b"]
        assert list(r.trajectory.points[0].accelerations) == pytest.approx([1.0, 2.0])
        assert r.outcome == r.OUTCOME_DEADLINE_CUT  # two joint names
        assert (r.candidate_source, r.candidate_head, r.candidate_exemplar, r.candidate_scale,
                r.refinement_steps) == ("bpnn", 2, 5, 0.35, 123)
        t = r.trajectory.points[1].time_from_start
        assert t.sec == 2 and t.nanosec == 250_000_000
        env = json.loads(r.warnings[0])
        assert env["ROS_DOMAIN_ID"] == str(DOMAIN_ID)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def _igmp_groups():
    """{device: set of IPv4 multicast groups joined}, from /proc/net/igmp (Linux)."""
    groups, dev = {}, None
    with open("/proc/net/igmp") as f:
        next(f)
        for line in f:
            if not line.startswith("\t\t"):
                dev = line.split()[1]
                groups.setdefault(dev, set())
            else:
                hexaddr = line.split()[0]  # little-endian hex
                b = bytes.fromhex(hexaddr)[::-1]
                groups[dev].add(".".join(str(x) for x in b))
    return groups


@pytest.mark.skipif(not os.path.exists("/proc/net/igmp"), reason="needs Linux /proc/net/igmp")
def test_dds_joins_no_multicast_off_loopback(node_starter):
    """With LOCALHOST discovery Fast DDS must not join its discovery multicast group
    (239.255.0.1) on any network interface: discovery stays on 127.0.0.1 unicast."""
    node_starter(SERVER, _service_name())
    for dev, groups in _igmp_groups().items():
        if dev == "lo":
            continue
        dds = {g for g in groups if g.startswith("239.255.")}
        assert not dds, f"DDS multicast group(s) {dds} joined on {dev}"
