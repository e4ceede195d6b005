"""The simulator's follow_joint_trajectory action over real DDS (issue 15, items 2-3): an executed
trajectory succeeds with its motion summary and feedback; a trajectory beyond the motor limits,
with unknown joints or an old stamp is rejected at acceptance; a new goal preempts the running
one; a tight path tolerance on the flexible arm aborts naming the joint and the arm stops
smoothly; cancel stops the arm smoothly; a missed goal tolerance is reported."""
import threading
import time

import numpy as np
import pytest

from conftest import RUN_NAMESPACE
from support.ros_helpers import GOAL, node_and_client

pytestmark = pytest.mark.ros

STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED = 4, 5, 6


@pytest.fixture(scope="module")
def system():
    with node_and_client("sim", "--rate", "50", "--settle-time", "0.3",
                         client_name="test_action_client") as system:
        yield system


def _qc_msg(goal, duration, start=None, stamp=None):
    from flexarm_planner.physics.trajectory import rest_state
    from flexarm_planner.planning.qc import qc_trajectory
    from flexarm_planner.ros.conversions import trajectory_to_msg

    start = np.zeros(3) if start is None else start
    traj = qc_trajectory(rest_state(start), rest_state(goal), duration,
                         ["joint1", "joint2", "joint3"])
    return trajectory_to_msg(traj, stamp)


def _wait(predicate, timeout):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError("condition not met")
        time.sleep(0.01)


def test_executed_trajectory_succeeds_with_its_summary_and_feedback(system):
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.ros.client import follow_goal

    _, client = system
    client.reset()
    ex = client.follow(follow_goal(_qc_msg(GOAL, 1.0)))
    result = ex.result(30)
    assert ex.status == STATUS_SUCCEEDED
    assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
    s = result.summary
    assert s.duration == pytest.approx(1.0)
    assert s.objective > 0 and s.peak_end_effector_deflection > 0 and s.residual_amplitude > 0
    assert len(ex.feedback) > 20  # 50 Hz for 1 s (and the settle time)
    fb = ex.feedback[len(ex.feedback) // 3]
    assert list(fb.joint_names) == ["joint1", "joint2", "joint3"]
    np.testing.assert_allclose(np.array(fb.error.positions),
                               np.array(fb.actual.positions) - np.array(fb.desired.positions),
                               atol=1e-12)
    assert list(fb.vibration.joint_names) == ["joint1", "joint2", "joint3"]
    # the feedback's error is the deflection the vibration reports at the same instant
    assert np.max(np.abs(fb.error.positions)) > 0
    assert 1 <= fb.index <= 1
    # the desired point after the trajectory's end is the goal.  (Feedback is a topic and the
    # result a service: under load the result can arrive before the last feedback messages,
    # which the client's spin thread still appends; wait for one from after the end.)
    def after_end():
        return [f for f in list(ex.feedback)
                if f.desired.time_from_start.sec + 1e-9 * f.desired.time_from_start.nanosec
                >= 1.0]

    deadline = time.monotonic() + 5.0
    while not after_end() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert after_end(), "no feedback from after the trajectory's end"
    np.testing.assert_allclose(after_end()[-1].desired.positions, GOAL, atol=1e-9)


def test_trajectory_beyond_the_limits_is_rejected_at_acceptance(system):
    from flexarm_planner.ros.client import GoalRejected, follow_goal

    sim, client = system
    client.reset()
    with pytest.raises(GoalRejected):
        client.follow(follow_goal(_qc_msg([2.0, -2.0, 2.0], 0.15)))
    line = sim.wait_for_line("rejected follow_joint_trajectory goal: INVALID_GOAL: beyond the "
                             "motor limits", timeout=5)
    assert "keeps them from" in line and "this trajectory takes 0.150 s" in line
    # unknown joints
    msg = _qc_msg(GOAL, 1.0)
    msg.joint_names = ["joint1", "joint2", "elbow"]
    with pytest.raises(GoalRejected):
        client.follow(follow_goal(msg))
    sim.wait_for_line("rejected follow_joint_trajectory goal: INVALID_JOINTS", timeout=5)
    # a trajectory that ended 10 s ago
    from builtin_interfaces.msg import Time

    now = client.node.get_clock().now().nanoseconds - 10_000_000_000
    with pytest.raises(GoalRejected):
        client.follow(follow_goal(_qc_msg(GOAL, 1.0, stamp=Time(sec=now // 10**9,
                                                                 nanosec=now % 10**9))))
    sim.wait_for_line("rejected follow_joint_trajectory goal: OLD_HEADER_TIMESTAMP", timeout=5)


def test_a_new_goal_preempts_the_running_one(system):
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.ros.client import follow_goal

    _, client = system
    client.reset()
    first = client.follow(follow_goal(_qc_msg(GOAL, 2.0)))
    _wait(lambda: len(first.feedback) > 5, 10)
    # the second goal's only point is reached from the current commanded state
    msg = _qc_msg([0.2, 0.1, 0.0], 1.0)
    msg.points = msg.points[1:]
    second = client.follow(follow_goal(msg))
    r1 = first.result(10)
    assert first.status == STATUS_ABORTED
    assert r1.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert "preempted by a new goal" in r1.error_string
    assert r1.summary.duration == pytest.approx(2.0)  # the summary of the motion so far
    r2 = second.result(30)
    assert second.status == STATUS_SUCCEEDED, r2.error_string
    np.testing.assert_allclose(second.feedback[-1].desired.positions, [0.2, 0.1, 0.0], atol=1e-9)


def _record_commanded(client):
    """Commanded joint states (stamp s, velocities) from now on."""
    from sensor_msgs.msg import JointState

    got, lock = [], threading.Lock()

    def on(msg):
        with lock:
            got.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                        np.array(msg.velocity)))

    sub = client.node.create_subscription(JointState, f"{RUN_NAMESPACE}/commanded_joint_states", on, 200)
    return got, sub


def _assert_smooth_stop(got, v_scale):
    """The commanded velocities (50 Hz) come to rest without a jump: a quintic stop of 0.3 s
    changes them by a fraction of ``v_scale`` (the speed when stopping) per sample, a jump to
    rest by all of it in one."""
    t = np.array([g[0] for g in got])
    v = np.array([g[1] for g in got])
    dv = np.abs(np.diff(v, axis=0)).max()
    assert dv < 0.5 * v_scale, (dv, v_scale)
    assert np.abs(v[-1]).max() < 1e-9  # at rest at the end
    assert t[-1] - t[0] > 0.3


def test_path_tolerance_violation_aborts_naming_the_joint_and_stops_smoothly(system):
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.ros.client import follow_goal

    _, client = system
    client.reset()
    got, sub = _record_commanded(client)
    try:
        # on this move the flexible arm's joint 2 deflects by up to 0.085 rad (coupled model),
        # beyond 0.03 rad from t = 0.28 s on, while moving at about 1.2 rad/s
        ex = client.follow(follow_goal(_qc_msg(GOAL, 1.0), path_tolerance={"joint2": 0.03}))
        r = ex.result(30)
        assert ex.status == STATUS_ABORTED
        assert r.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED
        assert "path tolerance violated on joint joint2: position error" in r.error_string
        assert "beyond 0.03 rad" in r.error_string and "stopping smoothly" in r.error_string
        assert r.summary.duration == pytest.approx(1.0)
        time.sleep(1.0)  # the stop (0.3 s) and some rest after it
    finally:
        client.node.destroy_subscription(sub)
    v_max = max(np.abs(v).max() for _, v in got)
    assert v_max > 0.5  # it was moving when it stopped
    _assert_smooth_stop(got, v_max)


def test_cancel_stops_the_arm_smoothly(system):
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.ros.client import follow_goal

    _, client = system
    client.reset()
    ex = client.follow(follow_goal(_qc_msg(GOAL, 2.0)))
    _wait(lambda: len(ex.feedback) > 25, 10)  # about half-way: moving fast
    v_before = np.array(ex.feedback[-1].desired.velocities)
    assert np.abs(v_before).max() > 0.3
    got, sub = _record_commanded(client)
    try:
        ex.cancel()
        r = ex.result(10)
        time.sleep(1.0)
    finally:
        client.node.destroy_subscription(sub)
    assert ex.status == STATUS_CANCELED
    assert r.error_code == FollowJointTrajectory.Result.SUCCESSFUL
    assert r.error_string.startswith("canceled; stopping smoothly in")
    _assert_smooth_stop(got, np.abs(v_before).max())


def test_goal_tolerance_violation_is_reported_with_the_summary(system):
    from flexarm_interfaces.action import FollowJointTrajectory
    from flexarm_planner.ros.client import follow_goal

    _, client = system
    client.reset()
    ex = client.follow(follow_goal(_qc_msg(GOAL, 1.0), goal_tolerance={"joint1": 1e-9},
                                   goal_time_tolerance=0.1))
    r = ex.result(30)
    assert ex.status == STATUS_ABORTED
    assert r.error_code == FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED
    assert "goal tolerance violated on joint joint1" in r.error_string
    assert r.summary.duration == pytest.approx(1.0) and r.summary.objective > 0
