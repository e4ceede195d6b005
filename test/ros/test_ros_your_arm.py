"""Arms that are not the paper's over real DDS (issue 31, items 1-3): the planner node and the
simulator node take a two-link and a four-link arm file, the service plans them without a
model (and refuses bpnn naming why), and `flexarm identify` measures a simulated true arm's
springs through the follow_joint_trajectory action and the vibration topic."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from conftest import RUN_NAMESPACE, ros_env
from support.ros_helpers import node_and_client

pytestmark = pytest.mark.ros

TWO_LINK = "config/arms/two_link_lab.yaml"
FOUR_LINK = "config/arms/four_link_boom.yaml"


def _request(goal, method, **kw):
    from flexarm_planner.ros.client import plan_request
    return plan_request(goal, duration=1.0, method=method, **kw)


@pytest.mark.parametrize("arm_file, goal", [(TWO_LINK, [1.0, -0.5]),
                                            (FOUR_LINK, [0.8, -0.4, 0.3, 0.2])])
def test_planner_node_plans_another_arm_and_says_why_bpnn_is_off(arm_file, goal):
    from flexarm_planner.errors import ErrorCode
    with node_and_client("planner", "--arm", arm_file, "--pso-particles", "20",
                         "--pso-iterations", "10", "--pso-polish", "5",
                         client_name="test_your_arm_planner"
                         ) as (node, client):
        qc = client.plan(_request(goal, "qc"))
        assert qc.success, qc.message
        assert len(qc.trajectory.joint_names) == len(goal)
        assert list(qc.trajectory.points[-1].positions) == pytest.approx(goal)
        pso = client.plan(_request(goal, "pso"))
        assert pso.success and pso.objective < pso.objective_qc, pso.message
        bpnn = client.plan(_request(goal, "bpnn"))
        assert not bpnn.success and bpnn.error_code == ErrorCode.NO_MODEL
    assert "is not for this arm" in node.output


def test_simulator_executes_a_plan_on_the_four_link_arm():
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.physics.arm import load_arm
    from flexarm_planner.physics.trajectory import rest_state
    from flexarm_planner.planning.qc import qc_trajectory
    from flexarm_planner.ros.client import follow_goal
    from flexarm_planner.ros.conversions import trajectory_to_msg
    arm = load_arm(FOUR_LINK)
    traj = qc_trajectory(rest_state(np.zeros(4)), rest_state([0.8, -0.4, 0.3, 0.2]), 1.0,
                         arm.joint_names)
    with node_and_client("sim", "--arm", FOUR_LINK, "--rate", "50", "--settle-time", "0.3",
                         client_name="test_your_arm_sim") as (_, client):
        result = client.follow(follow_goal(trajectory_to_msg(traj))).result(30.0)
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
    assert result.summary.objective > 0 and result.summary.duration == pytest.approx(1.0)


@pytest.mark.slow
def test_the_whole_chain_on_a_two_link_arm(tmp_path):
    """describe -> identify -> train -> plan -> execute and measure, each step its command,
    with small budgets; the simulator stands in for a true arm whose springs are 20 % softer
    and 15 % stiffer than the nominal file says, damped, with a strain gauge's noise."""
    from flexarm_planner.physics.arm import load_arm, save_arm
    from flexarm_planner.planning.bpnn import BpnnModel
    nominal = load_arm(TWO_LINK)
    true = dataclasses.replace(nominal, stiffness_override=tuple(nominal.stiffness * [0.8, 1.15]),
                               damping_ratios=(0.01, 0.015), payload=0.3)
    save_arm(true, tmp_path / "true.yaml")
    identified_file, model_file = tmp_path / "identified.yaml", tmp_path / "two.npz"
    # identification wants the deflection sampled fast (the sensors' rate)
    with node_and_client("sim", "--arm", str(tmp_path / "true.yaml"), "--rate", "500",
                         "--settle-time", "0.5", "--ros-args", "-p", "deflection_noise:=2e-5",
                         "-p", "effort_noise:=0.005", client_name="test_your_arm_chain_sim"):
        r = subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "identify", "--arm",
                            TWO_LINK, "--out", str(identified_file), "--plot",
                            str(tmp_path / "identify.png"), "--namespace", RUN_NAMESPACE],
                           capture_output=True, text=True, timeout=180, env=ros_env())
    assert r.returncode == 0, r.stdout + r.stderr
    assert "identified arm written" in r.stdout
    identified = load_arm(identified_file)
    np.testing.assert_allclose(identified.stiffness, true.stiffness, rtol=0.02)
    assert identified.payload == pytest.approx(true.payload, rel=0.05)  # from the efforts
    assert (tmp_path / "identify.png").stat().st_size > 10_000
    r = subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "train", "--no-progress",
                        "general", "--arm", str(identified_file), "--model", str(model_file),
                        "--steps", "12", "--stage2-steps", "8", "--batch-size", "16",
                        "--threads", "1"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert BpnnModel.load(model_file, identified).heads == 8
    # the same true arm executes the plan (at the default rate: execution needs no fast sensor)
    with node_and_client("sim", "--arm", str(tmp_path / "true.yaml"), "--rate", "50",
                         "--settle-time", "0.5", client_name="test_your_arm_chain_sim2"), \
            node_and_client("planner", "--arm", str(identified_file), "--model", str(model_file),
                            client_name="test_your_arm_chain_planner") as (_, client):
        client.wait_for_system(30.0, planner=True, sim=True)  # this client: the sim's too
        resp, summary, vibration = client.execute_and_measure(_request([1.0, -0.5], "bpnn"))
    assert resp.success and resp.objective <= resp.objective_qc, resp.message
    assert summary.objective > 0 and vibration  # measured on the true arm
    assert list(resp.trajectory.joint_names) == ["shoulder", "elbow"]
