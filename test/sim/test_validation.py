"""The simulator's one trajectory check (flexarm_sim/validation.py), pure, without ROS: each
refusal with its precise message, the sample grid (the motor-limit check's, 33 per segment),
the slack between the knots and none at them, and that the action's acceptance check and the
topic's check (flexarm_sim.node.check_trajectory, kept for the benchmark) give its messages."""
import re

import numpy as np
import pytest

from flexarm_planner.errors import ErrorCode, FlexarmError
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.limits import LIMIT_SAMPLES
from flexarm_planner.physics.trajectory import Trajectory, rest_state
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_sim.errors import ExecutionCode, GoalError, TrajectoryError
from flexarm_sim.execution import validate_goal_trajectory
from flexarm_sim.validation import POSITION_SLACK, SAMPLES, interior_times, validate_trajectory

ARM = default_arm()
NAMES = list(ARM.joint_names)
LO, HI = ARM.lower, ARM.upper
HI1 = f"{HI[0]:.6g}"  # 2.35619


def _traj(times, positions, velocities=None, accelerations=None):
    """A trajectory of the default arm's 3 joints through (time, positions) knots."""
    p = np.asarray(positions, dtype=float)
    knots = np.zeros(p.shape + (3,))
    knots[..., 0] = p
    if velocities is not None:
        knots[..., 1] = velocities
    if accelerations is not None:
        knots[..., 2] = accelerations
    return Trajectory(times, knots, NAMES)


def _overshoot(excess):
    """One 1 s segment from the upper limit of joint 1 back to it, leaving it by at most
    ``excess`` rad (on a grid of 10,001 points, the samples' 32 intervals times 312.5)."""
    unit = _traj([0.0, 1.0], [[HI[0], 0, 0], [HI[0], 0, 0]], [[1.0, 0, 0], [-1.0, 0, 0]])
    peak = unit.at_time(np.linspace(0.0, 1.0, 10_001))[0][:, 0].max() - HI[0]  # per rad/s
    v = excess / peak
    return _traj([0.0, 1.0], [[HI[0], 0, 0], [HI[0], 0, 0]], [[v, 0, 0], [-v, 0, 0]])


def test_a_plan_inside_every_bound_passes():
    validate_trajectory(qc_trajectory(rest_state(np.zeros(3)), rest_state([1.0, 0.5, -1.0]),
                                      1.0, NAMES), LO, HI)
    # a knot exactly on a joint limit is inside
    validate_trajectory(_traj([0.0, 1.0], [[0, 0, 0], [HI[0], LO[1], 0]]), LO, HI)


@pytest.mark.parametrize("traj, match", [
    (_traj([-1.0, 1.0], [[0, 0, 0], [0.1, 0, 0]]),
     r"^the first time_from_start is negative \(-1 s\)$"),
    (_traj([0.0, 1e6], [[0, 0, 0], [0.1, 0, 0]]),
     r"^duration 1e\+06 s is over the bound 600 s "
     r"\(flexarm_planner\.physics\.bounds\.MAX_TRAJECTORY_DURATION\)$"),
    (_traj([0.0, 1.0], [[0, 0, 0], [50.0, 0, 0]]),
     rf"^point 1 position of joint 1 \(joint1\) = 50 rad is outside the joint limits "
     rf"\[-{HI1}, {HI1}\]$"),
    (_traj([0.0, 1.0, 2.0], [[0, 0, 0], [0, 0, 0], [0, -50.0, 0]]),
     rf"^point 2 position of joint 2 \(joint2\) = -50 rad is outside the joint limits "
     rf"\[-{HI1}, {HI1}\]$"),
    (_traj([0.0, 1.0], [[0, 0, 0], [0.1, 0, 0]], velocities=[[0, 0, 0], [1e6, 0, 0]]),
     r"^point 1 velocity of joint 1 \(joint1\) = 1e\+06 rad/s exceeds the bound \+-1000 rad/s$"),
    (_traj([0.0, 1.0], [[0, 0, 0], [0.1, 0, 0]], accelerations=[[0, 0, 0], [0, 1e9, 0]]),
     r"^point 1 acceleration of joint 2 \(joint2\) = 1e\+09 rad/s\^2 exceeds the bound "
     r"\+-100000 rad/s\^2$"),
    # between the knots: the knots are inside, the quintic joining them is not
    (_traj([0.0, 1.0], [[2.3, 0, 0], [2.3, 0, 0]], velocities=[[0, 0, 0], [400.0, 0, 0]]),
     rf"^between point 0 and point 1 \(t = [0-9.]+ s\) position of joint 1 \(joint1\) = "
     rf"-?[0-9.]+ rad is outside the joint limits \[-{HI1}, {HI1}\]$"),
    (_traj([0.0, 0.005], [[-2.0, 0, 0], [2.0, 0, 0]]),  # 4 rad in 5 ms: 1500 rad/s mid-way
     r"^between point 0 and point 1 \(t = [0-9.]+ s\) velocity of joint 1 \(joint1\) = "
     r"[0-9.]+ rad/s exceeds the bound \+-1000 rad/s$"),
    (_traj([0.0, 0.005], [[0, 0, 0], [0, 0, 1.0]]),  # 1 rad in 5 ms: 375 rad/s, 2.3e5 rad/s^2
     r"^between point 0 and point 1 \(t = [0-9.]+ s\) acceleration of joint 3 \(joint3\) = "
     r"[0-9.e+]+ rad/s\^2 exceeds the bound \+-100000 rad/s\^2$"),
], ids=["negative start", "duration", "knot position", "later knot position", "knot velocity",
        "knot acceleration", "position between knots", "velocity between knots",
        "acceleration between knots"])
def test_each_refusal_says_where_which_joint_value_and_bound(traj, match):
    with pytest.raises(TrajectoryError, match=match):
        validate_trajectory(traj, LO, HI)


def test_the_cases_between_the_knots_exceed_only_there():
    """The knots of the 'between knots' cases above are at rest and inside the limits: only
    the samples between them exceed (a rest-to-rest quintic over D rad in T s peaks at
    1.875 D / T rad/s and 5.77 D / T^2 rad/s^2)."""
    for traj, c, bound in ((_traj([0.0, 0.005], [[-2.0, 0, 0], [2.0, 0, 0]]), 1, 1000.0),
                           (_traj([0.0, 0.005], [[0, 0, 0], [0, 0, 1.0]]), 2, 1e5)):
        assert np.all(traj.knots[..., 1:] == 0)
        states = traj.at_time(interior_times(traj.knot_times).ravel())
        assert np.abs(states[c]).max() > bound


def test_the_knots_are_checked_before_the_samples_and_in_order():
    # knot 2 is outside, and so is the segment before it: the knot is named
    traj = _traj([0.0, 1.0, 2.0], [[0, 0, 0], [2.3, 0, 0], [2.4, 0, 0]],
                 velocities=[[0, 0, 0], [400.0, 0, 0], [0, 0, 0]])
    with pytest.raises(TrajectoryError, match=r"^point 2 position of joint 1"):
        validate_trajectory(traj, LO, HI)


def test_the_grid_is_the_motor_limit_checks_33_per_segment():
    assert SAMPLES == LIMIT_SAMPLES == 33
    t = np.array([0.0, 0.2, 1.0])
    inner = interior_times(t)
    assert inner.shape == (2, SAMPLES - 2)
    np.testing.assert_allclose(np.concatenate([[0.0], inner[0], [0.2]]),
                               np.linspace(0.0, 0.2, SAMPLES))
    np.testing.assert_allclose(np.concatenate([[0.2], inner[1], [1.0]]),
                               np.linspace(0.2, 1.0, SAMPLES))


def test_the_slack_between_knots_and_none_at_them():
    validate_trajectory(_overshoot(0.5 * POSITION_SLACK), LO, HI)
    with pytest.raises(TrajectoryError, match=rf"^between point 0 and point 1 \(t = [0-9.]+ s\) "
                       rf"position of joint 1 \(joint1\) = 2\.3563\d rad is outside the joint "
                       rf"limits \[-{HI1}, {HI1}\]$"):
        validate_trajectory(_overshoot(2 * POSITION_SLACK), LO, HI)
    beyond = _traj([0.0, 1.0], [[0, 0, 0], [HI[0] + 0.5 * POSITION_SLACK, 0, 0]])
    with pytest.raises(TrajectoryError, match=r"^point 1 position of joint 1 \(joint1\)"):
        validate_trajectory(beyond, LO, HI)


def test_the_error_is_a_flexarm_error_and_a_value_error():
    with pytest.raises(TrajectoryError) as info:
        validate_trajectory(_traj([0.0, 1e6], [[0, 0, 0], [0.1, 0, 0]]), LO, HI)
    assert isinstance(info.value, FlexarmError) and isinstance(info.value, ValueError)
    assert info.value.code is ErrorCode.INVALID_REQUEST


@pytest.mark.parametrize("traj", [
    _traj([0.0, 1e6], [[0, 0, 0], [0.1, 0, 0]]),
    _traj([0.0, 1.0], [[0, 0, 0], [0, -50.0, 0]]),
    _traj([0.0, 1.0], [[2.3, 0, 0], [2.3, 0, 0]], velocities=[[0, 0, 0], [400.0, 0, 0]]),
    _overshoot(2 * POSITION_SLACK),
], ids=["duration", "knot", "between knots", "just beyond the slack"])
def test_the_topic_and_the_action_refuse_with_the_validators_message(traj):
    """The action's acceptance check and the topic's check give the validator's message, for
    the same trajectory, by the same sampling rule."""
    from flexarm_sim.node import check_trajectory  # the topic's form (imports rclpy)

    with pytest.raises(TrajectoryError) as info:
        validate_trajectory(traj, LO, HI)
    why = str(info.value)
    assert check_trajectory(traj, LO, HI) == why
    start = traj.knots[0, :, 0]
    with pytest.raises(GoalError, match=f"^{re.escape(why)}$") as goal:
        validate_goal_trajectory(ARM, traj, start)
    assert goal.value.code is ExecutionCode.INVALID_GOAL


def test_the_topic_check_passes_what_the_validator_passes():
    from flexarm_sim.node import check_trajectory

    assert check_trajectory(_overshoot(0.5 * POSITION_SLACK), LO, HI) is None
