"""Documented bounds of commanded joint states, shared by the planner's request validation and
the simulator's trajectory checks (issue 14).  Pure numpy, no ROS.

The arm parameters carry position limits only (``joint_lower_limits``/``joint_upper_limits``);
speed and acceleration get one generous bound each, far above any motion the planner makes
(a quintic over the largest joint range, 4.71 rad, in the shortest duration the planner
accepts, 0.05 s, peaks at 177 rad/s and 10,900 rad/s^2) and far below values that break the
numerics (1e6 rad/s made the PSO's search box empty):

- ``MAX_JOINT_SPEED`` = 1000 rad/s,
- ``MAX_JOINT_ACCELERATION`` = 1e5 rad/s^2,
- ``MAX_TRAJECTORY_DURATION`` = 600 s (the simulator records a motion at 1 kHz: a day-long
  "motion" would fill its memory).
"""
from __future__ import annotations

from typing import Callable, Optional, Sequence

import numpy as np

__all__ = ["MAX_JOINT_SPEED", "MAX_JOINT_ACCELERATION", "MAX_TRAJECTORY_DURATION",
           "state_bound_violation"]

MAX_JOINT_SPEED = 1000.0         # rad/s
MAX_JOINT_ACCELERATION = 1.0e5   # rad/s^2
MAX_TRAJECTORY_DURATION = 600.0  # s

_COMPONENTS = (("position", "rad"), ("velocity", "rad/s"), ("acceleration", "rad/s^2"))


def state_bound_violation(states: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                          joint_names: Sequence[str],
                          label: Callable[[int], str] = lambda k: f"point {k}",
                          tolerance: float = 0.0) -> Optional[str]:
    """The first violation of the bounds by joint states, as a message, or None.

    Args:
        states: (K, n, 3) (position [rad], velocity [rad/s], acceleration [rad/s^2]) per state
            and joint, finite.
        lower, upper: (n,) joint position limits [rad].
        joint_names: n names for the message.
        label: how state k is named in the message (default "point k").
        tolerance: slack on the position limits [rad].
    The message names the state index, the joint, the component, the value and the bound."""
    states = np.asarray(states, dtype=float)
    pos = states[..., 0]
    lim_lo = np.asarray(lower, dtype=float) - tolerance
    lim_hi = np.asarray(upper, dtype=float) + tolerance
    bad = (pos < lim_lo) | (pos > lim_hi)
    if bad.any():
        k, j = (int(x[0]) for x in np.nonzero(bad))
        return (f"{label(k)} position of joint {j + 1} ({joint_names[j]}) = {pos[k, j]:.6g} rad "
                f"is outside the joint limits [{lower[j]:.6g}, {upper[j]:.6g}]")
    for c, bound in ((1, MAX_JOINT_SPEED), (2, MAX_JOINT_ACCELERATION)):
        bad = np.abs(states[..., c]) > bound
        if bad.any():
            k, j = (int(x[0]) for x in np.nonzero(bad))
            name, unit = _COMPONENTS[c]
            return (f"{label(k)} {name} of joint {j + 1} ({joint_names[j]}) = "
                    f"{states[k, j, c]:.6g} {unit} exceeds the bound +-{bound:g} {unit}")
    return None
