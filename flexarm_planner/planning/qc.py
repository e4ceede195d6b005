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

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.physics.precompiled import x0_kernel
from flexarm_planner.physics.trajectory import Trajectory, quintic_coefficients, via_point_times

__all__ = ["qc_trajectory", "x0_via_points", "via_point_trajectory", "via_point_coefficients",
           "request_features", "motion_scale", "modal_phase", "NEGLIGIBLE_VIBRATION", "motion_energy",
           "relative_vibration"]

#: J_qc / motion_energy at or below which QC's vibration counts as negligible and a request is
#: answered with QC at once (no search): about the energy of a spring deflection of
#: sqrt(2e-6) = 0.14 % of the joint displacement.  On the paper's arm no 1 s rest-to-rest
#: motion comes close, some 5 s motions and every one of 10 s and longer do (measured on
#: random goals by benchmarks/bench_deadline.py part 6; figures in docs/history.md).
NEGLIGIBLE_VIBRATION = 1e-6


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


def motion_energy(stiffness: np.ndarray, start: np.ndarray, goal: np.ndarray,
                  x0: np.ndarray) -> float:
    """The spring energy of a deflection as large as the motion, J: 1/2 sum_i k_i s_i^2 with
    s_i the largest excursion of joint i's QC position from its start, at the via times
    (X0 (N, n, 3), eq. 51-52) and at the goal; ``stiffness`` k (n,) N m/rad, states (n, 3).
    0 for a request that does not move the arm's positions."""
    theta0 = np.asarray(start, float)[:, 0]
    excursion = np.maximum(np.abs(np.asarray(goal, float)[:, 0] - theta0),
                           np.abs(np.asarray(x0, float)[:, :, 0] - theta0).max(axis=0))
    return 0.5 * float(np.dot(np.asarray(stiffness, float), excursion * excursion))


def relative_vibration(objective_qc: float, energy: float) -> float:
    """J_qc / motion_energy: 0 when QC does not vibrate at all (J_qc = 0), inf when it
    vibrates without moving (energy 0, e.g. a start velocity brought back to the start)."""
    if objective_qc <= 0.0:
        return 0.0
    return objective_qc / energy if energy > 0.0 else float("inf")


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


def modal_phase(arm: ArmParameters, start: np.ndarray, goal: np.ndarray,
                duration: np.ndarray | float) -> np.ndarray:
    """The phase each joint's spring accumulates over the motion under the paper's model,
    Phi_i = int_0^T sqrt(k_i / M_ii(theta(t))) dt, rad, by Simpson's rule on the straight
    line from ``start`` to ``goal`` positions (..., n) (the QC path; M_ii depends on the
    configuration only), durations (...) s: (..., n).

    Where a motion ends in the spring's cycle decides how much of the vibration the stop
    leaves (the residual depends on sin and cos of Phi), so the general network gets sin Phi
    and cos Phi as inputs: T alone would make it learn a dozen oscillations over the domain's
    durations (docs/training.md)."""
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    k = arm.stiffness
    w = [np.sqrt(k / np.diagonal(mass_matrix(arm, th), axis1=-2, axis2=-1))
         for th in (start, 0.5 * (start + goal), goal)]
    return np.asarray(duration, dtype=float)[..., None] * (w[0] + 4.0 * w[1] + w[2]) / 6.0
