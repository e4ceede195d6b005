"""Every exception the simulator package raises on purpose, in one module.

Each derives from :class:`flexarm_planner.errors.FlexarmError` (the project's one base) and
keeps the builtin it was before (ValueError, RuntimeError), so that existing ``except`` clauses
still catch it.  The modules that raised them first re-export them (``flexarm_sim.node``:
:class:`SimulatorStartError`; ``flexarm_sim.execution``: :class:`GoalError` and
:class:`ExecutionCode`), so those imports keep working.

- :class:`SimulatorError`: a value the simulator cannot use (a step that is not positive, a
  trajectory with another joint count than the arm's);
- :class:`TrajectoryError`: a trajectory the simulator does not execute
  (:func:`flexarm_sim.validation.validate_trajectory`; the topic ignores it with one error log,
  the action rejects the goal with ``INVALID_GOAL``);
- :class:`GoalError`: a follow_joint_trajectory goal that is not executed, with its
  :class:`ExecutionCode` (control_msgs' result codes);
- :class:`SimulatorStartError`: the node cannot start (arm file, initial_positions).

No ROS imports.
"""
from __future__ import annotations

import enum

from flexarm_planner.errors import ConfigurationError, ErrorCode, FlexarmError

__all__ = ["ExecutionCode", "SimulatorError", "TrajectoryError", "GoalError",
           "SimulatorStartError"]


class ExecutionCode(enum.IntEnum):
    """control_msgs/FollowJointTrajectory result error codes (the same values)."""

    SUCCESSFUL = 0
    INVALID_GOAL = -1
    INVALID_JOINTS = -2
    OLD_HEADER_TIMESTAMP = -3
    PATH_TOLERANCE_VIOLATED = -4
    GOAL_TOLERANCE_VIOLATED = -5


class SimulatorError(FlexarmError, ValueError):
    """A value the simulator cannot use; the message says which and why."""


class TrajectoryError(SimulatorError):
    """A trajectory the simulator does not execute; the message names the point (or the two
    points a sample lies between), the joint, the value and the bound."""

    code = ErrorCode.INVALID_REQUEST


class GoalError(FlexarmError, ValueError):
    """A goal that is not executed; ``code`` says why (an :class:`ExecutionCode`)."""

    def __init__(self, code: ExecutionCode, message: str):
        super().__init__(message)
        self.code = code


class SimulatorStartError(ConfigurationError, RuntimeError):
    """The simulator node cannot start with its parameters (the message says which)."""
