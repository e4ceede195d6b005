"""The one helper that puts the current commanded state before an incoming trajectory
(flexarm_sim/messages.py, ``with_start_state``), as a pure function on messages; and (marked
ros: a simulator node in this process, in a context of its own, not spun) that the topic and
the action both go through it and through the one validator: a single point or a first point
after 0 s is reached from the commanded state, velocity and acceleration included, and the
reaching segment is checked, the refusal saying which point is the prepended state."""
import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_planner.ros.conversions import duration_from_msg, trajectory_from_msg
from flexarm_sim.messages import PREPENDED_NOTE, with_start_state

NAMES = ["joint1", "joint2", "joint3"]
#: a commanded state (n, 3) of the arm's joints in NAMES' order: position, velocity, acceleration
STATE = np.array([[0.1, 1.0, 10.0], [0.2, 2.0, 20.0], [0.3, 3.0, 30.0]])


def _msg(names, points):
    """JointTrajectory from (time, positions[, velocities]) tuples."""
    msg = JointTrajectory(header=Header(frame_id="here"), joint_names=list(names))
    for p in points:
        ns = int(round(p[0] * 1e9))
        q = JointTrajectoryPoint(positions=list(p[1]),
                                 time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9))
        if len(p) > 2:
            q.velocities = list(p[2])
        msg.points.append(q)
    return msg


def test_a_first_point_after_zero_is_reached_from_the_state_in_the_messages_joint_order():
    msg = _msg(["joint3", "joint1", "joint2"], [(0.5, [1.3, 1.1, 1.2]), (1.0, [0.0, 0.0, 0.0])])
    out = with_start_state(msg, NAMES, STATE)
    assert out is not msg and len(msg.points) == 2  # the given message is left as it was
    assert out.header.frame_id == "here" and list(out.joint_names) == ["joint3", "joint1", "joint2"]
    first = out.points[0]
    assert duration_from_msg(first.time_from_start) == 0.0
    assert list(first.positions) == [0.3, 0.1, 0.2]
    assert list(first.velocities) == [3.0, 1.0, 2.0]
    assert list(first.accelerations) == [30.0, 10.0, 20.0]
    assert list(out.points[1:]) == list(msg.points)
    traj = trajectory_from_msg(out, NAMES)  # back in the arm's order: the state is knot 0
    np.testing.assert_array_equal(traj.knots[0], STATE)
    np.testing.assert_array_equal(traj.knot_times, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(traj.knots[1, :, 0], [1.1, 1.2, 1.3])


def test_a_single_point_is_reached_from_the_state():
    out = with_start_state(_msg(NAMES, [(0.8, [0.5, 0.5, 0.5], [0.0, 0.0, 0.0])]), NAMES, STATE)
    traj = trajectory_from_msg(out, NAMES)
    np.testing.assert_array_equal(traj.knot_times, [0.0, 0.8])
    np.testing.assert_array_equal(traj.knots[0], STATE)


@pytest.mark.parametrize("msg", [
    _msg(NAMES, [(0.0, [0, 0, 0]), (1.0, [0.1, 0, 0])]),      # starts at 0: executed as given
    _msg(NAMES, [(-1.0, [0, 0, 0]), (1.0, [0.1, 0, 0])]),     # before 0: the validator says so
    _msg(NAMES, [(0.0, [0, 0, 0])]),                          # one point at 0: too few
    _msg(NAMES, []),                                          # no points
    _msg(["a", "joint2", "joint3"], [(1.0, [0, 0, 0])]),      # not the arm's joints
    _msg(["joint1", "joint1", "joint3"], [(1.0, [0, 0, 0])]),
    _msg(NAMES[:2], [(1.0, [0, 0])]),
], ids=["at 0", "negative", "single at 0", "no points", "unknown joint", "repeated joint",
        "missing joint"])
def test_anything_else_comes_back_as_it_is(msg):
    assert with_start_state(msg, NAMES, STATE) is msg


# ---------------------------------------------------------------- both paths, in one node

@pytest.fixture(scope="module")
def sim_node():
    import rclpy
    from rclpy.context import Context

    from conftest import RUN_NAMESPACE
    from flexarm_sim.node import SimulatorNode

    context = Context()
    rclpy.init(context=context, args=["test"])
    node = SimulatorNode(namespace=RUN_NAMESPACE + "_messages", context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


class _Log:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(("error", text))

    warning = info = debug = lambda self, text: None


def _moving(node):
    """Reset the node's arm and put it 0.2 s into a qc motion: a commanded state in motion."""
    from flexarm_planner.physics.trajectory import rest_state
    from flexarm_planner.planning.qc import qc_trajectory

    node.recorder = None
    node.sim.set_trajectory(qc_trajectory(rest_state(np.zeros(3)), rest_state([0.6, -0.4, 0.3]),
                                          1.0, NAMES))
    node.sim.step(2000)
    state = node.sim.commanded_state()
    assert np.abs(state[:, 1]).min() > 0.1  # moving
    return state


@pytest.mark.ros
def test_the_topic_reaches_a_single_point_from_the_commanded_state_in_motion(sim_node, monkeypatch):
    log = _Log()
    monkeypatch.setattr(sim_node, "get_logger", lambda: log)
    state = _moving(sim_node)
    sim_node._on_trajectory(_msg(["joint2", "joint1", "joint3"], [(0.5, [0.1, 0.2, 0.3])]))
    assert not log.lines
    traj = sim_node.sim.trajectory
    np.testing.assert_allclose(traj.knots[0], state, atol=1e-12)  # velocity and acceleration too
    np.testing.assert_array_equal(traj.knot_times, [0.0, 0.5])
    np.testing.assert_array_equal(traj.knots[1, :, 0], [0.2, 0.1, 0.3])


@pytest.mark.ros
def test_the_topic_checks_the_reaching_segment_and_says_point_0_is_the_state(sim_node, monkeypatch):
    log = _Log()
    monkeypatch.setattr(sim_node, "get_logger", lambda: log)
    _moving(sim_node)
    before = sim_node.sim.trajectory
    # 2.3 rad away in 10 ms: the point is inside every bound, the way there is not
    sim_node._on_trajectory(_msg(NAMES, [(0.01, [2.3, 0.0, 0.0]), (1.0, [2.3, 0.0, 0.0])]))
    assert sim_node.sim.trajectory is before  # ignored: the running motion goes on
    (level, text), = log.lines
    assert level == "error" and text.startswith("ignored trajectory: between point 0 and point 1")
    assert "of joint 1 (joint1)" in text and "exceeds the bound" in text
    assert text.endswith(f" ({PREPENDED_NOTE})")


@pytest.mark.ros
def test_the_topic_says_nothing_of_a_prepended_state_when_there_is_none(sim_node, monkeypatch):
    log = _Log()
    monkeypatch.setattr(sim_node, "get_logger", lambda: log)
    _moving(sim_node)
    sim_node._on_trajectory(_msg(NAMES, [(0.0, [0.0, 0.0, 0.0]), (1.0, [50.0, 0.0, 0.0])]))
    (level, text), = log.lines
    assert text == ("ignored trajectory: point 1 position of joint 1 (joint1) = 50 rad is "
                    "outside the joint limits [-2.35619, 2.35619]")


def _goal(msg):
    from flexarm_interfaces.action import FollowJointTrajectory

    return FollowJointTrajectory.Goal(trajectory=msg)


@pytest.mark.ros
def test_the_action_reaches_a_later_first_point_from_the_commanded_state(sim_node):
    state = _moving(sim_node)
    traj, *_ = sim_node.action._prepare(_goal(_msg(["joint3", "joint2", "joint1"],
                                                   [(0.8, [0.3, 0.2, 0.1])])))
    np.testing.assert_allclose(traj.knots[0], state, atol=1e-12)
    np.testing.assert_array_equal(traj.knots[1, :, 0], [0.1, 0.2, 0.3])


@pytest.mark.ros
def test_the_action_refuses_with_the_validators_message_and_the_note(sim_node):
    from flexarm_sim.errors import ExecutionCode, GoalError

    _moving(sim_node)
    with pytest.raises(GoalError) as info:
        sim_node.action._prepare(_goal(_msg(NAMES, [(0.01, [2.3, 0.0, 0.0]),
                                                    (1.0, [2.3, 0.0, 0.0])])))
    assert info.value.code is ExecutionCode.INVALID_GOAL
    text = str(info.value)
    assert text.startswith("between point 0 and point 1") and "exceeds the bound" in text
    assert text.endswith(f" ({PREPENDED_NOTE})")
    with pytest.raises(GoalError, match=r"^point 1 position of joint 1 \(joint1\) = 50 rad is "
                       r"outside the joint limits \[-2\.35619, 2\.35619\] \(point 0 is the"):
        sim_node.action._prepare(_goal(_msg(NAMES, [(1.0, [50.0, 0.0, 0.0])])))
