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

from .trajectory import Trajectory, quintic_coefficients, sample_states, via_point_times

__all__ = ["qc_trajectory", "x0_via_points", "via_point_trajectory", "via_point_coefficients",
           "request_features"]


def qc_trajectory(start: np.ndarray, goal: np.ndarray, duration: float,
                  joint_names: Sequence[str] | None = None) -> Trajectory:
    """One quintic per joint from ``start`` to ``goal`` (n, 3) in ``duration`` s (eq. 49-50)."""
    knots = np.stack([np.asarray(start, float), np.asarray(goal, float)])
    return Trajectory([0.0, float(duration)], knots, joint_names)


def x0_via_points(start: np.ndarray, goal: np.ndarray, duration: float,
                  n_via: int = 3) -> np.ndarray:
    """X0 (eq. 51-52): the QC quintic's state at the via-point times, (N, n, 3)."""
    # straight from the coefficients: this runs on every online request, and building a
    # validated Trajectory costs more than the evaluation itself
    times = np.array([0.0, float(duration)])
    coeffs = quintic_coefficients(times, np.stack([np.asarray(start, float),
                                                   np.asarray(goal, float)]))
    p, v, a = sample_states(times, coeffs, via_point_times(0.0, duration, n_via)[1:-1])
    return np.stack([p, v, a], axis=-1)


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
