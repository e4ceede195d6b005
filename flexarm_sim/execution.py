"""What the simulator's FollowJointTrajectory action decides, without ROS: goal validation,
tolerances, the path and goal checks, and the smooth stop.

The ROS glue is :mod:`flexarm_sim.action`; the semantics are those of
control_msgs/action/FollowJointTrajectory (docs/interfaces.md, "FollowJointTrajectory"):

* a goal is refused at acceptance (:class:`GoalError` with its :class:`ExecutionCode`, both
  defined in :mod:`flexarm_sim.errors` and re-exported here) when its joints are not the arm's
  (INVALID_JOINTS), its stamp is too old (OLD_HEADER_TIMESTAMP), or it is otherwise not
  executable (INVALID_GOAL): a bad tolerance, a start away from the current command, a
  trajectory the topic would refuse too (:func:`flexarm_sim.validation.validate_trajectory`:
  positions beyond the joint limits, speeds or accelerations beyond the bounds, a duration
  over the bound), or velocity, acceleration or torque beyond the arm's motor limits
  (:mod:`flexarm_planner.physics.limits`);
* a tolerance of 0 means the server's default, -1 none; "actual" is the link angle phi,
  "desired" the commanded motor angle theta, so the path error is the elastic deflection;
* a stop (cancel, abort, preemption) is a quintic from the current commanded state to rest.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.limits import check_trajectory, shortest_feasible_duration
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_sim.errors import ExecutionCode, GoalError, TrajectoryError
from flexarm_sim.validation import POSITION_SLACK, validate_trajectory

__all__ = ["ExecutionCode", "GoalError", "Tolerances", "ToleranceEntry", "resolve_tolerances",
           "validate_goal_trajectory", "path_violation", "goal_reached", "goal_miss",
           "stop_trajectory", "JUMP_TOLERANCE", "POSITION_SLACK"]

#: Largest difference (rad) between a trajectory's first point at time 0 and the current
#: commanded position that is executed without a jump.
JUMP_TOLERANCE = 1e-3

# POSITION_SLACK (imported above, re-exported): the excursion beyond a joint limit (rad) that
# the check lets pass between the knots (flexarm_sim.validation, which the topic shares).


@dataclasses.dataclass(frozen=True)
class ToleranceEntry:
    """One control_msgs/JointTolerance: a joint name and its position (rad), velocity (rad/s)
    and acceleration (rad/s^2) tolerances; 0 = the server's default, -1 = none."""

    name: str
    position: float = 0.0
    velocity: float = 0.0
    acceleration: float = 0.0


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Resolved per-joint tolerances (n,) each, +inf where none applies."""

    position: np.ndarray
    velocity: np.ndarray

    @property
    def checked(self) -> bool:
        return bool(np.isfinite(self.position).any() or np.isfinite(self.velocity).any())


def _default(value: float) -> float:
    """A server default (parameter value): > 0 a tolerance, 0 (or less) none."""
    return float(value) if value > 0 else math.inf


def resolve_tolerances(joint_names: Sequence[str], entries: Sequence[ToleranceEntry],
                       default_position: float, default_velocity: float,
                       what: str) -> Tolerances:
    """Per-joint tolerances from a goal's entries over the server's defaults.

    Raises GoalError: INVALID_JOINTS for an unknown joint, INVALID_GOAL for a repeated joint,
    a negative value other than -1, a non-finite value, or an acceleration tolerance (the
    simulator reports no actual acceleration)."""
    names = list(joint_names)
    pos = np.full(len(names), _default(default_position))
    vel = np.full(len(names), _default(default_velocity))
    seen: set[str] = set()
    for e in entries:
        if e.name not in names:
            raise GoalError(ExecutionCode.INVALID_JOINTS,
                            f"{what}: unknown joint {e.name!r}, the arm's joints are {names}")
        if e.name in seen:
            raise GoalError(ExecutionCode.INVALID_GOAL, f"{what}: joint {e.name!r} given twice")
        seen.add(e.name)
        j = names.index(e.name)
        for comp, value, out in (("position", e.position, pos), ("velocity", e.velocity, vel),
                                 ("acceleration", e.acceleration, None)):
            if not math.isfinite(value) or (value < 0 and value != -1.0):
                raise GoalError(ExecutionCode.INVALID_GOAL,
                                f"{what}: {comp} tolerance of joint {e.name!r} is {value}; "
                                "expected > 0, 0 (server default) or -1 (none)")
            if out is None:
                if value not in (0.0, -1.0):
                    raise GoalError(ExecutionCode.INVALID_GOAL,
                                    f"{what}: acceleration tolerance of joint {e.name!r} is "
                                    f"{value}; the simulator measures no actual acceleration "
                                    "(give 0 or -1)")
                continue
            if value > 0:
                out[j] = value
            elif value == -1.0:
                out[j] = math.inf
    return Tolerances(pos, vel)


def validate_goal_trajectory(arm: ArmParameters, trajectory: Trajectory,
                             commanded_position: np.ndarray) -> None:
    """Raise GoalError(INVALID_GOAL) unless ``trajectory`` (the arm's joints, in order, its
    first knot at time 0) is executable from the current ``commanded_position`` (n,), checked
    in this order: it passes the check the topic makes too
    (:func:`flexarm_sim.validation.validate_trajectory`: first time, duration, joint limits
    and bounds at the knots and at the samples between them, whose message it carries); it
    starts at ``commanded_position`` (within :data:`JUMP_TOLERANCE`); it keeps the motor
    limits on the dense check (the same samples per segment).  The message names the joint
    and, for a motor limit, the shortest duration at which the quintic of the same move would
    keep them."""
    try:
        validate_trajectory(trajectory, arm.lower, arm.upper)
    except TrajectoryError as exc:
        raise GoalError(ExecutionCode.INVALID_GOAL, str(exc)) from None
    names = arm.joint_names
    jump = np.abs(trajectory.knots[0, :, 0] - commanded_position)
    if jump.max() > JUMP_TOLERANCE:
        j = int(np.argmax(jump))
        raise GoalError(ExecutionCode.INVALID_GOAL,
                        f"the trajectory starts at {trajectory.knots[0, j, 0]:.6g} rad on joint "
                        f"{j + 1} ({names[j]}), {jump[j]:.3g} rad away from its commanded "
                        f"position {commanded_position[j]:.6g} rad: the command would jump "
                        "(start at the current position, or give the first point a "
                        "time_from_start > 0 to reach it from there)")
    violation = check_trajectory(arm, trajectory)
    if violation is not None:
        T = shortest_feasible_duration(arm, trajectory.knots[0], trajectory.knots[-1])
        raise GoalError(ExecutionCode.INVALID_GOAL,
                        f"beyond the motor limits: {violation.message}; the quintic of this "
                        f"move keeps them from {T:.3f} s on (this trajectory takes "
                        f"{trajectory.duration:.3f} s)")


def path_violation(names: Sequence[str], error: np.ndarray, error_rate: np.ndarray,
                   tol: Tolerances) -> str | None:
    """None, or a message naming the first joint whose |error| (S, n) rad or |error_rate|
    (S, n) rad/s exceeds its tolerance at some sample (the worst excess of that sample)."""
    excess = np.maximum(np.abs(error) / tol.position, np.abs(error_rate) / tol.velocity)
    bad = np.nonzero(excess.max(axis=1) > 1.0)[0]
    if bad.size == 0:
        return None
    s = int(bad[0])
    j = int(np.argmax(excess[s]))
    if abs(error[s, j]) > tol.position[j]:
        return (f"path tolerance violated on joint {names[j]}: position error "
                f"{error[s, j]:+.4g} rad beyond {tol.position[j]:.4g} rad")
    return (f"path tolerance violated on joint {names[j]}: velocity error "
            f"{error_rate[s, j]:+.4g} rad/s beyond {tol.velocity[j]:.4g} rad/s")


def goal_reached(position: np.ndarray, velocity: np.ndarray, goal: np.ndarray,
                 tol: Tolerances) -> np.ndarray:
    """Per sample (S,): all joints within the goal tolerances of the final point ``goal`` (n,)
    in position and of rest in velocity (position, velocity (S, n))."""
    return np.all((np.abs(position - goal) <= tol.position)
                  & (np.abs(velocity) <= tol.velocity), axis=1)


def goal_miss(names: Sequence[str], position: np.ndarray, velocity: np.ndarray,
              goal: np.ndarray, tol: Tolerances) -> str:
    """A message naming the joint farthest beyond its goal tolerance at one sample (n,)."""
    excess = np.maximum(np.abs(position - goal) / tol.position, np.abs(velocity) / tol.velocity)
    j = int(np.argmax(excess))
    if abs(position[j] - goal[j]) > tol.position[j]:
        return (f"goal tolerance violated on joint {names[j]}: position error "
                f"{position[j] - goal[j]:+.4g} rad beyond {tol.position[j]:.4g} rad")
    return (f"goal tolerance violated on joint {names[j]}: velocity {velocity[j]:+.4g} rad/s "
            f"beyond {tol.velocity[j]:.4g} rad/s")


def stop_trajectory(arm: ArmParameters, state: np.ndarray, stop_time: float,
                    max_stop_time: float = 10.0) -> Trajectory:
    """A smooth stop from the commanded ``state`` (n, 3): one quintic to rest at
    theta + omega T/2 + alpha T^2/12 (clipped to the joint limits) in T = ``stop_time``,
    doubled until it keeps the motor limits (at most ``max_stop_time``).

    The stop position is where a constant deceleration-like profile of the current rate
    would come to rest, so the velocity does not reverse for a pure coast; position,
    velocity and acceleration are continuous at the start (no jump)."""
    state = np.asarray(state, dtype=float)
    T = float(stop_time)
    while True:
        goal = np.zeros_like(state)
        goal[:, 0] = np.clip(state[:, 0] + state[:, 1] * T / 2 + state[:, 2] * T**2 / 12,
                             arm.lower, arm.upper)
        traj = Trajectory([0.0, T], np.stack([state, goal]), arm.joint_names)
        if check_trajectory(arm, traj) is None or 2 * T > max_stop_time:
            return traj
        T *= 2.0
