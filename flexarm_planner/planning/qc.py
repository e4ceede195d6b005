"""The quintic (QC) baseline and via-point trajectories (paper eq. 46-52).

Q (eq. 46) per joint: [theta_0, omega_0, alpha_0, t_0, theta_f, omega_f, alpha_f, t_f].
A state is an (n, 3) array of (theta, omega, alpha) per joint.
Via-points: N interior knots per joint at t0 + k (tf - t0)/(N+1), each (theta, omega, alpha);
the search vector X is the (N, n, 3) via-point array flattened in C order (D = 3 n N).
No ROS imports.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from flexarm_planner.physics.kernels import x0_kernel
from flexarm_planner.physics.trajectory import Trajectory, quintic_coefficients, via_point_times

__all__ = ["qc_trajectory", "x0_via_points", "via_point_trajectory", "via_point_coefficients",
           "request_features", "motion_scale"]


def qc_trajectory(start: np.ndarray, goal: np.ndarray, duration: float,
                  joint_names: Sequence[str] | None = None) -> Trajectory:
    """One quintic per joint from ``start`` to ``goal`` (n, 3) in ``duration`` s (eq. 49-50)."""
    knots = np.stack([np.asarray(start, float), np.asarray(goal, float)])
    return Trajectory([0.0, float(duration)], knots, joint_names)


def x0_via_points(start: np.ndarray, goal: np.ndarray, duration: float,
                  n_via: int = 3) -> np.ndarray:
    """X0 (eq. 51-52): the QC quintic's state at the via-point times, (N, n, 3)."""
    # one compiled call: this runs on every online request (what Trajectory.at_time at
    # via_point_times would give, bit for bit, without building a validated Trajectory)
    start = np.ascontiguousarray(start, dtype=float)
    out = np.empty((int(n_via),) + start.shape)
    x0_kernel(start, np.ascontiguousarray(goal, dtype=float), float(duration), out)
    return out


def _knots(start, goal, via_points) -> np.ndarray:
    via = np.asarray(via_points, dtype=float)
    lead = via.shape[:-3]
    s = np.broadcast_to(np.asarray(start, float), lead + (1,) + via.shape[-2:])
    g = np.broadcast_to(np.asarray(goal, float), lead + (1,) + via.shape[-2:])
    return np.concatenate([s, via, g], axis=-3)


def via_point_coefficients(start: np.ndarray, goal: np.ndarray, via_points: np.ndarray,
                           duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Knot times (N+2,) and quintic coefficients (..., N+1, n, 6) for a batch of
    via-point sets (..., N, n, 3) between fixed start and goal states."""
    via = np.asarray(via_points, dtype=float)
    times = via_point_times(0.0, float(duration), via.shape[-3])
    return times, quintic_coefficients(times, _knots(start, goal, via))


def via_point_trajectory(start: np.ndarray, goal: np.ndarray, via_points: np.ndarray,
                         duration: float, joint_names: Sequence[str] | None = None) -> Trajectory:
    """Start, the via-points (N, n, 3) and goal joined by quintics (Fig. 13)."""
    via = np.asarray(via_points, dtype=float)
    times = via_point_times(0.0, float(duration), via.shape[0])
    return Trajectory(times, _knots(start, goal, via), joint_names)


def request_features(start: np.ndarray, goal: np.ndarray, duration: float) -> np.ndarray:
    """Q (eq. 46) as an (n, 8) array: start state, t0 = 0, goal state, tf = duration."""
    start = np.asarray(start, float)
    goal = np.asarray(goal, float)
    n = start.shape[0]
    return np.concatenate([start, np.zeros((n, 1)), goal, np.full((n, 1), float(duration))],
                          axis=1)


def motion_scale(start: np.ndarray, goal: np.ndarray, duration: float, n_via: int = 3,
                 min_scale: float = 0.1) -> np.ndarray:
    """Scale of the via-point adjustment, (N, n, 3): s [1, 1/T, 1/T^2] per component with
    s = max(max_j |theta_jf - theta_j0|, min_scale) rad.

    Under the vibration model the deflection is nearly linear in the size of the motion, so
    the optimal adjustment is too; dividing it by s makes the network's targets O(1) for
    small and large moves alike (the paper feeds AD to the min-max normalisation directly,
    which leaves small moves with a relatively huge error)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    s = max(float(np.abs(goal[:, 0] - start[:, 0]).max()), min_scale)
    out = np.empty((n_via, start.shape[0], 3))  # filled in place: it runs on every request
    out[...] = (s, s * (1.0 / duration), s * (1.0 / duration**2))  # as s [1, 1/T, 1/T^2]
    return out
