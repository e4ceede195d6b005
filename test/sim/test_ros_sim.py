"""The simulator node over real DDS: publish rate, executed plans measured by motion_summary."""
import time

import pytest

from conftest import RUN_NAMESPACE, start_node
from support.ros_helpers import GOAL, cli

pytestmark = pytest.mark.ros

RATE = 50.0


@pytest.fixture(scope="module")
def system():
    ns = ("--ros-args", "-r", f"__ns:={RUN_NAMESPACE}")
    sim = start_node(*cli("sim", "--rate", str(RATE), "--settle-time", "0.5", *ns),
                     ready="simulator ready", timeout=60)
    # the shipped model (models/default.npz) serves bpnn
    planner = start_node(*cli("planner", "--pso-particles", "40",
                              "--pso-iterations", "30", "--pso-polish", "0", *ns),
                         ready="planner ready", timeout=60)
    from flexarm_planner.ros.client import SystemClient

    client = SystemClient(namespace=RUN_NAMESPACE, name="test_sim_client")
    client.wait_for_system(30)
    yield sim, planner, client
    client.close()
    planner.stop()
    sim.stop()


def test_joint_states_keep_coming(system):
    """joint_states arrive continuously (waited for as events; the rate against the
    configured publish_rate is measured by benchmarks/bench_ros.py, not asserted here)."""
    _, _, client = system
    n0 = len(client.joint_state_times)
    assert client.wait_for_joint_states(20, timeout=30), \
        f"only {len(client.joint_state_times) - n0} joint_states in 30 s"
    times = client.joint_state_times[n0:]
    assert all(b >= a for a, b in zip(times, times[1:]))


def test_optimised_plan_measures_lower_J_than_qc(system):
    from flexarm_planner.ros.client import plan_request

    sim, _, client = system
    results = {}
    for method in ("qc", "bpnn", "pso"):
        resp, summary, vib = client.execute_and_measure(plan_request(GOAL, method=method, seed=3))
        assert resp.method == method, resp.warnings
        assert summary.duration == pytest.approx(1.0)
        assert summary.objective > 0 and summary.peak_end_effector_deflection > 0
        assert len(vib) > 0.8 * RATE * 1.5  # motion + 0.5 s settle, at the publish rate
        results[method] = summary
    # the shipped network's plan and the PSO plan both vibrate less on the coupled arm than QC
    assert results["bpnn"].objective < 0.5 * results["qc"].objective, results
    assert results["bpnn"].residual_amplitude < results["qc"].residual_amplitude
    assert results["pso"].objective < 0.5 * results["qc"].objective, results
    assert results["pso"].residual_amplitude < results["qc"].residual_amplitude
    sim.wait_for_line("motion 3 finished: measured J", timeout=5)


def test_measured_J_matches_core_simulation(system):
    """The node's J equals the core's coupled simulation of the same plan (1 ms samples)."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.ros.client import plan_request
    from flexarm_planner.ros.conversions import trajectory_from_msg
    from flexarm_planner.physics.coupled import simulate

    _, _, client = system
    resp, summary, _ = client.execute_and_measure(plan_request(GOAL, method="qc"))
    ref = simulate(default_arm(), trajectory_from_msg(resp.trajectory), dt=1e-4, t_after=0.5,
                   record_every=10).metrics()
    assert summary.objective == pytest.approx(ref["J"], rel=1e-3)
    assert summary.residual_amplitude == pytest.approx(ref["residual_amplitude"], rel=1e-2)


def test_bad_trajectory_is_ignored(system):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    sim, _, client = system
    pub = client.node.create_publisher(JointTrajectory, f"{RUN_NAMESPACE}/joint_trajectory", 10)
    try:
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        msg = JointTrajectory(joint_names=["a", "b", "c"])
        msg.points = [JointTrajectoryPoint(positions=[0.0] * 3),
                      JointTrajectoryPoint(positions=[1.0] * 3)]
        msg.points[1].time_from_start.sec = 1
        pub.publish(msg)
        sim.wait_for_line("ignored trajectory", timeout=10)
    finally:
        client.node.destroy_publisher(pub)


def test_planner_execute_runs_the_plan_through_the_action(system):
    """PlanTrajectory with execute: the planner sends the plan to /flexarm/follow_joint_trajectory
    and answers once the goal is accepted; the motion runs and its result is logged."""
    from flexarm_planner.ros.client import plan_request

    sim, planner, client = system
    client.reset()
    time.sleep(0.05)
    n = len(client.summaries)
    resp = client.plan(plan_request(GOAL, method="bpnn", execute=True))
    assert resp.success and resp.error_code == resp.SUCCESS, resp.message
    assert f"executing on {RUN_NAMESPACE}/follow_joint_trajectory (goal accepted)" in resp.message
    summary = client.wait_summary(n, 30)
    assert summary.duration == pytest.approx(1.0) and summary.objective > 0
    line = planner.wait_for_line("execution finished: SUCCESSFUL", timeout=10)
    assert f"measured J {summary.objective:.6g}" in line
