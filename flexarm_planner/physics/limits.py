"""Motor limits of a trajectory: per-joint velocity, acceleration and torque, checked densely.

A real joint has a top speed, a top acceleration and a top torque; a plan that asks for more
cannot be executed as planned.  The limits are fields of :class:`ArmParameters`
(``velocity_limits`` rad/s, ``acceleration_limits`` rad/s^2, ``torque_limits`` N m; +inf = no
limit).  The torque is the rigid inverse dynamics tau = M(theta) theta'' + c(theta, theta')
(:func:`flexarm_planner.physics.kernels.rigid_kernel`, paper eq. 15-27): what the motor must
deliver to make the (rigid) arm follow the commanded motion.

The check samples every quintic segment at ``samples`` equally spaced local times, both ends
included (:data:`LIMIT_SAMPLES` = 33 per segment by default, the midpoint included; a 1 s, 4-segment plan is then
checked every 7.8 ms).  Peaks between samples are missed by at most the sampling error of a
smooth polynomial, which ``tools/derive_limits.py`` measures on the 643 database plans
(docs/physics.md, "Motor limits").  One compiled call covers a whole batch (a PSO swarm).

Shapes: knot_times (K+1,), coefficients (..., K, n, 6) as in
:mod:`flexarm_planner.physics.trajectory`; peaks (..., 3, n) with rows (velocity,
acceleration, torque).
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.precompiled import motion_peaks_kernel
from flexarm_planner.physics.trajectory import Trajectory, quintic_coefficients

__all__ = [
    "LIMIT_SAMPLES",
    "QUANTITIES",
    "UNITS",
    "LimitViolation",
    "motion_peaks",
    "limit_ratio",
    "check_trajectory",
    "shortest_feasible_duration",
]

#: Samples per quintic segment of the dense limit check (both segment ends included).
LIMIT_SAMPLES = 33

#: Rows of :func:`motion_peaks` and of ``ArmParameters.motion_limits``.
QUANTITIES = ("velocity", "acceleration", "torque")
UNITS = ("rad/s", "rad/s^2", "N m")


def motion_peaks(arm: ArmParameters, knot_times: np.ndarray, coefficients: np.ndarray,
                 samples: int = LIMIT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Peak |velocity|, |acceleration| and |torque| per joint, and the times of the peaks.

    Args:
        knot_times: (K+1,) s, strictly increasing.
        coefficients: (..., K, n, 6) quintic coefficients.
        samples: points per segment (>= 2), both ends included.
    Returns:
        peaks (..., 3, n) in rad/s, rad/s^2, N m; times (..., 3, n) s from the first knot.
    """
    if int(samples) < 2:
        raise ValueError(f"samples must be at least 2, got {samples}")
    c = np.asarray(coefficients, dtype=float)
    K, n = c.shape[-3], c.shape[-2]
    if n != arm.n:
        raise ValueError(f"coefficients are for {n} joints, the arm has {arm.n}")
    kt = np.ascontiguousarray(knot_times, dtype=float)
    if kt.shape != (K + 1,):
        raise ValueError(f"need {K + 1} knot times for {K} segments, got shape {kt.shape}")
    flat = np.ascontiguousarray(c.reshape((-1, K, n, 6)))
    peaks = np.empty((flat.shape[0], 3, n))
    times = np.empty((flat.shape[0], 3, n))
    motion_peaks_kernel(kt, flat, int(samples), arm.arrays(), peaks, times)
    lead = c.shape[:-3]
    return peaks.reshape(lead + (3, n)), times.reshape(lead + (3, n))


def limit_ratio(arm: ArmParameters, knot_times: np.ndarray, coefficients: np.ndarray,
                samples: int = LIMIT_SAMPLES) -> np.ndarray:
    """Largest peak / limit over joints and quantities of each trajectory, shape (...).

    <= 1: the trajectory keeps the arm's motor limits (at the dense samples); > 1 it does
    not.  0 for an arm without motor limits (all +inf)."""
    peaks, _ = motion_peaks(arm, knot_times, coefficients, samples)
    return np.max(peaks / arm.motion_limits, axis=(-2, -1))


@dataclasses.dataclass(frozen=True)
class LimitViolation:
    """The worst motor-limit excess of one trajectory (outcome as data).

    quantity is one of :data:`QUANTITIES`; joint the index, joint_name its name; time s from
    start; value the peak magnitude and limit the limit, in the quantity's unit."""

    quantity: str
    joint: int
    joint_name: str
    time: float
    value: float
    limit: float

    @property
    def ratio(self) -> float:
        return self.value / self.limit

    @property
    def unit(self) -> str:
        return UNITS[QUANTITIES.index(self.quantity)]

    @property
    def message(self) -> str:
        return (f"{self.quantity} of joint {self.joint + 1} ({self.joint_name}) reaches "
                f"{self.value:.4g} {self.unit} at t = {self.time:.3f} s, beyond its limit "
                f"{self.limit:.4g} {self.unit} ({self.ratio:.2f} x)")


def check_trajectory(arm: ArmParameters, trajectory: Trajectory,
                     samples: int = LIMIT_SAMPLES) -> LimitViolation | None:
    """None if ``trajectory`` keeps the arm's motor limits on the dense samples, else the
    worst excess (largest peak / limit).  The trajectory's joints are the arm's, in order."""
    peaks, times = motion_peaks(arm, trajectory.knot_times, trajectory.coefficients, samples)
    ratio = peaks / arm.motion_limits
    q, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[q, j] <= 1.0:
        return None
    return LimitViolation(QUANTITIES[q], int(j), arm.joint_names[j], float(times[q, j]),
                          float(peaks[q, j]), float(arm.motion_limits[q, j]))


def _qc_ratio(arm: ArmParameters, start: np.ndarray, goal: np.ndarray, duration: float,
              samples: int) -> float:
    coeffs = quintic_coefficients(np.array([0.0, duration]), np.stack([start, goal]))
    return float(limit_ratio(arm, np.array([0.0, duration]), coeffs, samples))


def shortest_feasible_duration(arm: ArmParameters, start: np.ndarray, goal: np.ndarray,
                               max_duration: float = 60.0, resolution: float = 1e-3,
                               samples: int = LIMIT_SAMPLES) -> float:
    """Shortest duration (a multiple of ``resolution``, s) at which the quintic (QC) from
    ``start`` to ``goal`` (n, 3 states) keeps the motor limits; +inf if none up to
    ``max_duration``.

    From rest to rest the quintic's peaks scale exactly with the duration T: velocity as
    1/T and acceleration as 1/T^2, and so does the torque (M theta'' + c with c quadratic in
    theta'; no gravity in the plane), so ratio(T) = max(r_v T1 / T, r_a (T1 / T)^2, r_tau
    (T1 / T)^2) at the reference T1 gives the answer in closed form; it is then confirmed by
    the check itself.  With non-zero boundary velocities or accelerations the peaks do not
    scale: a doubling bracket and a bisection on the check find the shortest feasible T
    (assuming feasibility is monotone in T beyond it, which holds for the boundary rates a
    caller can give).
    """
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)

    def feasible(T: float) -> bool:
        return _qc_ratio(arm, start, goal, T, samples) <= 1.0

    def up(T: float) -> float:  # round up to the resolution
        return math.ceil(T / resolution - 1e-9) * resolution

    rest = not np.any(start[:, 1:]) and not np.any(goal[:, 1:])
    if rest:
        T1 = 1.0
        peaks, _ = motion_peaks(arm, np.array([0.0, T1]),
                                quintic_coefficients(np.array([0.0, T1]), np.stack([start, goal])),
                                samples)
        r = peaks / arm.motion_limits                                 # (3, n) at T1
        T = max(float(np.max(r[0])) * T1, math.sqrt(float(np.max(r[1:]))) * T1, resolution)
        T = up(T)
        # the samples move with T, so confirm (and step up by the resolution if needed)
        while T <= max_duration and not feasible(T):
            T = up(T + resolution)
        return T if T <= max_duration else math.inf
    lo, hi = resolution, resolution
    while not feasible(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 2.0 * max_duration:
            return math.inf
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    T = up(hi)
    while not feasible(T):
        T = up(T + resolution)
    return T if T <= max_duration else math.inf
