"""The one check of a trajectory the simulator is given, on its ``joint_trajectory`` topic and by
its ``follow_joint_trajectory`` action alike.  Pure: no ROS, no node.

:func:`validate_trajectory` raises :class:`~flexarm_sim.errors.TrajectoryError` unless the
trajectory

* starts at a time_from_start >= 0;
* lasts at most :data:`~flexarm_planner.physics.bounds.MAX_TRAJECTORY_DURATION`;
* keeps the joint limits and the speed and acceleration bounds of
  :mod:`flexarm_planner.physics.bounds` at every knot (the positions exactly) and at the
  :data:`SAMPLES` - 2 interior samples of every segment (equally spaced: the grid of the
  action's motor-limit check, :data:`flexarm_planner.physics.limits.LIMIT_SAMPLES` points per
  segment, both ends included), the positions there with :data:`POSITION_SLACK`.

The action checks more on top (a start away from the commanded position, the motor limits:
:func:`flexarm_sim.execution.validate_goal_trajectory`); the topic, for streams, does not.

Why this rule.  The topic sampled 8 interior points per segment with 1e-6 rad of slack, the
action LIMIT_SAMPLES x K points spread evenly over the whole trajectory with 1e-4 rad.  The
planner keeps its plans inside the joint limits at its own 16 samples per segment
(:data:`flexarm_planner.physics.trajectory.LIMIT_CHECK_SAMPLES`), and a quintic overshoots
between them.  Measured on 7,126 bpnn plans of the default arm (14,000 requests from rest to
rest in 0.5-2.5 s with the start or the goal on a joint limit, numpy seed 3; the rest refused
by the planner's request check): on 2,000 samples per segment 52 leave the limits by more
than 1e-6 rad, 6 by more than 1e-4 rad, the worst by 3.6e-3 rad.  33 samples per segment with
1e-6 rad of slack refuse 23 of them; with 1e-4 rad (the action's slack, kept) 3, where the
topic's old rule refused 4 and the action's old rule 4.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from flexarm_planner.physics.bounds import MAX_TRAJECTORY_DURATION, state_bound_violation
from flexarm_planner.physics.limits import LIMIT_SAMPLES
from flexarm_planner.physics.trajectory import Trajectory, sample_states
from flexarm_sim.errors import TrajectoryError

__all__ = ["SAMPLES", "POSITION_SLACK", "interior_times", "validate_trajectory"]

#: Samples per segment of the check, both segment ends (the knots) included: the grid of the
#: motor-limit check (flexarm_planner.physics.limits.LIMIT_SAMPLES).
SAMPLES = LIMIT_SAMPLES

#: Excursion beyond a joint limit (rad) that the check lets pass at the samples between the
#: knots (none at the knots): the planner checks its plans at other sample times, and a quintic
#: can overshoot between them by a hair (the measurement above).
POSITION_SLACK = 1e-4


def interior_times(knot_times: np.ndarray, samples: int = SAMPLES) -> np.ndarray:
    """(K, samples - 2): the times (on the knot_times axis) of the samples strictly inside each
    of the K segments, equally spaced, ``samples`` per segment counting both ends."""
    t = np.asarray(knot_times, dtype=float)
    frac = np.arange(1, samples - 1) / (samples - 1)
    return t[:-1, None] + np.diff(t)[:, None] * frac[None, :]


def validate_trajectory(trajectory: Trajectory, lower: Sequence[float],
                        upper: Sequence[float]) -> None:
    """Raise TrajectoryError unless ``trajectory`` keeps the rule of this module (first time,
    duration, joint limits ``lower``/``upper`` (n,) rad and the bounds, at the knots and inside
    the segments).  The message names the point (``point k``) or the segment and time of the
    sample (``between point k and point k+1 (t = ... s)``), the joint, the value and the bound;
    checks in the order listed, at the knots before the samples."""
    t = trajectory.knot_times
    if t[0] < 0.0:
        raise TrajectoryError(f"the first time_from_start is negative ({t[0]:.9g} s)")
    if trajectory.duration > MAX_TRAJECTORY_DURATION:
        raise TrajectoryError(f"duration {trajectory.duration:.6g} s is over the bound "
                              f"{MAX_TRAJECTORY_DURATION:g} s "
                              "(flexarm_planner.physics.bounds.MAX_TRAJECTORY_DURATION)")
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    names = trajectory.joint_names
    why = state_bound_violation(trajectory.knots, lower, upper, names)
    if why:
        raise TrajectoryError(why)
    times = interior_times(t).ravel()
    per = SAMPLES - 2
    pos, vel, acc = sample_states(t, trajectory.coefficients, times)

    def between(k: int) -> str:
        seg = k // per
        return f"between point {seg} and point {seg + 1} (t = {times[k]:.6g} s)"

    why = state_bound_violation(np.stack([pos, vel, acc], axis=-1), lower, upper, names,
                                between, tolerance=POSITION_SLACK)
    if why:
        raise TrajectoryError(why)
