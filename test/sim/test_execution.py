"""The action's decisions without ROS (flexarm_sim/execution.py): tolerances over defaults with
precise errors and control_msgs' codes, the acceptance check (the simulator's one trajectory
check, flexarm_sim/validation.py, tested in test_validation.py; jump; motor limits with the
shortest duration), the path and goal checks naming the joint, the smooth stop."""
import dataclasses
import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.limits import check_trajectory
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_sim.execution import (ExecutionCode, GoalError, ToleranceEntry, Tolerances,
                                   goal_miss, goal_reached, path_violation, resolve_tolerances,
                                   stop_trajectory, validate_goal_trajectory)

ARM = default_arm()
NAMES = list(ARM.joint_names)


def test_codes_are_control_msgs_values():
    assert [c.value for c in ExecutionCode] == [0, -1, -2, -3, -4, -5]
    from flexarm_interfaces.action import FollowJointTrajectory

    for c in ExecutionCode:
        assert getattr(FollowJointTrajectory.Result, c.name) == c.value


def test_tolerances_resolve_over_the_defaults():
    tol = resolve_tolerances(NAMES, [ToleranceEntry("joint2", 0.01, -1.0),
                                     ToleranceEntry("joint3", -1.0, 0.5)], 0.05, 0.0, "path")
    np.testing.assert_array_equal(tol.position, [0.05, 0.01, math.inf])
    np.testing.assert_array_equal(tol.velocity, [math.inf, math.inf, 0.5])
    assert tol.checked
    assert not resolve_tolerances(NAMES, [], 0.0, 0.0, "path").checked


@pytest.mark.parametrize("entries, code, match", [
    ([ToleranceEntry("elbow", 0.1)], ExecutionCode.INVALID_JOINTS,
     r"path_tolerance: unknown joint 'elbow'"),
    ([ToleranceEntry("joint1", 0.1), ToleranceEntry("joint1", 0.2)], ExecutionCode.INVALID_GOAL,
     r"joint 'joint1' given twice"),
    ([ToleranceEntry("joint1", -0.5)], ExecutionCode.INVALID_GOAL,
     r"position tolerance of joint 'joint1' is -0.5; expected > 0, 0 \(server default\) or -1"),
    ([ToleranceEntry("joint1", math.nan)], ExecutionCode.INVALID_GOAL, r"position tolerance"),
    ([ToleranceEntry("joint1", 0.1, 0.0, 2.0)], ExecutionCode.INVALID_GOAL,
     r"measures no actual acceleration"),
])
def test_bad_tolerances_are_refused_with_their_code(entries, code, match):
    with pytest.raises(GoalError, match=match) as info:
        resolve_tolerances(NAMES, entries, 0.0, 0.0, "path_tolerance")
    assert info.value.code is code


def test_acceptance_refuses_a_jump_the_joint_limits_and_the_motor_limits():
    here = np.zeros(3)
    ok = qc_trajectory(rest_state(here), rest_state([1.0, 0.5, -1.0]), 1.0, NAMES)
    validate_goal_trajectory(ARM, ok, here)  # no exception
    with pytest.raises(GoalError, match=r"starts at 0 rad on joint 2 \(joint2\), 0.2 rad away"):
        validate_goal_trajectory(ARM, ok, np.array([0.0, 0.2, 0.0]))
    beyond = qc_trajectory(rest_state(here), rest_state([1.0, 2.5, -1.0]), 1.0, NAMES)
    with pytest.raises(GoalError, match=r"^point 1 position of joint 2 \(joint2\) = 2\.5 rad is "
                       r"outside the joint limits \[-2\.35619, 2\.35619\]$"):
        validate_goal_trajectory(ARM, beyond, here)
    # the validator's check comes first: a start away from the command that also leaves the
    # limits is refused for the limits
    with pytest.raises(GoalError, match=r"^point 1 position of joint 2"):
        validate_goal_trajectory(ARM, beyond, np.array([0.0, 0.2, 0.0]))
    fast = qc_trajectory(rest_state(here), rest_state([2.0, -2.0, 2.0]), 0.2, NAMES)
    with pytest.raises(GoalError, match=r"beyond the motor limits: .* keeps them from 0\.528 s "
                       r"on \(this trajectory takes 0\.200 s\)") as info:
        validate_goal_trajectory(ARM, fast, here)
    assert info.value.code is ExecutionCode.INVALID_GOAL


def test_path_violation_names_the_first_joint_out_of_tolerance():
    tol = Tolerances(np.array([math.inf, 0.01, math.inf]), np.full(3, math.inf))
    err = np.zeros((4, 3))
    assert path_violation(NAMES, err, err, tol) is None
    err[2, 1] = -0.02
    err[3, 0] = 5.0  # joint 1 has no tolerance
    assert path_violation(NAMES, err, np.zeros((4, 3)), tol) == (
        "path tolerance violated on joint joint2: position error -0.02 rad beyond 0.01 rad")


def test_goal_check_and_miss_message():
    tol = Tolerances(np.full(3, 0.01), np.full(3, 0.1))
    goal = np.array([1.0, 0.5, -1.0])
    pos = np.array([[1.0, 0.5, -1.0], [1.0, 0.52, -1.0]])
    vel = np.zeros((2, 3))
    np.testing.assert_array_equal(goal_reached(pos, vel, goal, tol), [True, False])
    assert goal_miss(NAMES, pos[1], vel[1], goal, tol) == (
        "goal tolerance violated on joint joint2: position error +0.02 rad beyond 0.01 rad")


def test_stop_is_continuous_ends_at_rest_and_keeps_the_limits():
    state = np.array([[0.5, 2.0, -3.0], [0.1, -1.0, 1.0], [0.0, 0.5, 0.0]])
    stop = stop_trajectory(ARM, state, 0.3)
    p, v, a = stop.at_time(0.0)
    np.testing.assert_allclose(np.stack([p, v, a], axis=-1), state, atol=1e-12)
    np.testing.assert_allclose(stop.knots[-1, :, 1:], 0.0)
    assert check_trajectory(ARM, stop) is None
    # a stop that would break the motor limits in 0.3 s takes longer
    slow = dataclasses.replace(ARM, acceleration_limits=(5.0, 5.0, 5.0))
    longer = stop_trajectory(slow, state, 0.3)
    assert longer.duration > 0.3 and check_trajectory(slow, longer) is None
