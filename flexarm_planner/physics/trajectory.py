"""Piecewise-quintic joint trajectories over knots (paper eq. 47-52).

A knot holds (theta, omega, alpha) per joint; consecutive knots are joined by the
unique quintic matching both ends' position, velocity and acceleration, which
is exactly what a ros2_control ``joint_trajectory_controller`` does with
points that carry positions, velocities and accelerations.

Shapes: ``knot_times`` (K+1,), ``knots`` (..., K+1, n, 3) with the last axis
(theta, omega, alpha), quintic coefficients (..., K, n, 6) in local time
tau = t - t_k, p(tau) = sum_j c_j tau^j.

The joint-limit check of a trajectory (:func:`limit_violation`) samples every segment at
:data:`LIMIT_CHECK_SAMPLES` points.

The JSON document mirrors ``trajectory_msgs/JointTrajectory``::

    {"joint_names": [...],
     "points": [{"time_from_start": 0.0, "positions": [...],
                 "velocities": [...], "accelerations": [...]}, ...]}

No ROS imports.
"""
from __future__ import annotations

import json
from typing import Any, Mapping, Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.precompiled import excursion_kernel, quintic_kernel, sample_kernel

__all__ = [
    "quintic_coefficients",
    "Trajectory",
    "via_point_times",
    "sample_states",
    "rest_state",
    "LIMIT_CHECK_SAMPLES",
    "limit_check_times",
    "limit_violation",
]


def quintic_coefficients(knot_times: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Coefficients of the quintics joining consecutive knots (paper eq. 49-50).

    Args:
        knot_times: (K+1,) strictly increasing, s.
        knots: (..., K+1, n, 3) with (theta, omega, alpha) per joint.
    Returns:
        (..., K, n, 6) coefficients c_0..c_5 in local time of each segment.
    """
    knots = np.asarray(knots, dtype=float)
    h = np.diff(np.asarray(knot_times, dtype=float))                    # (K,)
    lead = knots.shape[:-3]
    K1, n = knots.shape[-3], knots.shape[-2]
    flat = np.ascontiguousarray(knots.reshape((-1, K1, n, 3)))
    out = np.empty((flat.shape[0], K1 - 1, n, 6))
    quintic_kernel(h, flat, out)  # compiled: this runs several times per online request
    return out.reshape(lead + (K1 - 1, n, 6))


def sample_states(knot_times: np.ndarray, coefficients: np.ndarray, t: float | np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations, each ``np.shape(t) + (n,)``, of the piecewise
    quintic with contiguous ``knot_times`` (K+1,) and ``coefficients`` (K, n, 6) at time(s) t
    (outside the knots as :meth:`Trajectory.at_time`)."""
    t_arr = np.asarray(t, dtype=float)
    flat = np.ascontiguousarray(t_arr.reshape(-1))
    n = coefficients.shape[1]
    pos, vel, acc = (np.empty((flat.size, n)) for _ in range(3))
    sample_kernel(knot_times, coefficients, flat, pos, vel, acc)
    shape = t_arr.shape + (n,)
    return pos.reshape(shape), vel.reshape(shape), acc.reshape(shape)


#: Points per segment at which :func:`limit_violation` checks the joint limits.
LIMIT_CHECK_SAMPLES = 16


def limit_check_times(duration: float, n_segments: int,
                      samples: int = LIMIT_CHECK_SAMPLES) -> np.ndarray:
    """The local times (samples,), s, at which each of the ``n_segments`` equal segments of a
    ``duration`` s trajectory is checked: both ends included, equally spaced."""
    return np.linspace(0.0, duration / n_segments, samples)


def limit_violation(arm: ArmParameters, coeffs: np.ndarray, duration: float,
                    samples: int = LIMIT_CHECK_SAMPLES) -> np.ndarray:
    """Largest excursion beyond the joint limits, rad (0 if none), of each trajectory
    (..., K, n, 6) of K equal segments over ``duration`` s, checked at ``samples`` points per
    segment (:func:`limit_check_times`); shape (...)."""
    coeffs = np.asarray(coeffs, dtype=float)
    K, n = coeffs.shape[-3], coeffs.shape[-2]
    flat = np.ascontiguousarray(coeffs.reshape((-1, K, n, 6)))
    out = np.empty(flat.shape[0])
    excursion_kernel(flat, limit_check_times(duration, K, samples), arm.arrays(), out)
    return out.reshape(coeffs.shape[:-3])


def via_point_times(t0: float, tf: float, n_via: int = 3) -> np.ndarray:
    """Knot times t0 + k (tf - t0)/(N+1), k = 0..N+1: start, N equally spaced via-points, goal."""
    return t0 + (tf - t0) * np.arange(n_via + 2) / (n_via + 1)


def _joint_names(joint_names: Sequence[str] | None, n: int) -> list[str]:
    """The given names (n of them) or joint1..jointn."""
    names = list(joint_names) if joint_names is not None else [f"joint{i + 1}" for i in range(n)]
    if len(names) != n:
        raise ValueError(f"{len(names)} joint names for {n} joints")
    return names


class Trajectory:
    """Piecewise-quintic joint trajectory (ruckig-like API: ``duration``, ``at_time``).

    Args:
        knot_times: (K+1,) time from start of each knot, s; strictly increasing, first is 0.
        knots: (K+1, n, 3) (theta, omega, alpha) per knot and joint.
        joint_names: n names (defaults joint1..jointn).
    """

    def __init__(self, knot_times: Sequence[float], knots: np.ndarray,
                 joint_names: Sequence[str] | None = None):
        self.knot_times = np.ascontiguousarray(knot_times, dtype=float)
        self.knots = np.ascontiguousarray(knots, dtype=float)
        if self.knots.ndim != 3 or self.knots.shape[2] != 3:
            raise ValueError(f"knots must have shape (K+1, n, 3), got {self.knots.shape}")
        if self.knot_times.shape != (self.knots.shape[0],) or self.knots.shape[0] < 2:
            raise ValueError(f"need one time per knot and at least 2 knots, got "
                             f"{self.knot_times.shape[0]} times for {self.knots.shape[0]} knots")
        if not np.all(np.diff(self.knot_times) > 0):
            raise ValueError("knot times must be strictly increasing")
        if not np.all(np.isfinite(self.knots)) or not np.all(np.isfinite(self.knot_times)):
            raise ValueError("knots and knot times must be finite")
        self.joint_names = _joint_names(joint_names, self.knots.shape[1])
        self.coefficients = np.ascontiguousarray(quintic_coefficients(self.knot_times, self.knots))

    @classmethod
    def from_coefficients(cls, knot_times: np.ndarray, knots: np.ndarray,
                          coefficients: np.ndarray,
                          joint_names: Sequence[str] | None = None) -> "Trajectory":
        """A trajectory whose ``coefficients`` (K, n, 6) the caller has already computed with
        :func:`quintic_coefficients` from these finite ``knot_times`` and ``knots``: the
        planner's scoring has them, and re-validating costs more than the rest of a plan's
        tail.  Nothing is checked but the joint-name count."""
        self = cls.__new__(cls)
        self.knot_times = np.ascontiguousarray(knot_times, dtype=float)
        self.knots = np.ascontiguousarray(knots, dtype=float)
        self.coefficients = np.ascontiguousarray(coefficients, dtype=float)
        self.joint_names = _joint_names(joint_names, self.knots.shape[1])
        return self

    @property
    def n_joints(self) -> int:
        return self.knots.shape[1]

    @property
    def duration(self) -> float:
        """Time from the first to the last knot, s."""
        return float(self.knot_times[-1] - self.knot_times[0])

    @property
    def via_points(self) -> np.ndarray:
        """Interior knots, (K-1, n, 3)."""
        return self.knots[1:-1]

    def at_time(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations at time(s) t (time from start).

        Returns three arrays of shape ``np.shape(t) + (n,)``.  Outside [0, duration]
        the start state is held before, and the goal position at rest after."""
        return sample_states(self.knot_times, self.coefficients, t)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """Mirror of trajectory_msgs/JointTrajectory (time_from_start in seconds)."""
        return {
            "joint_names": list(self.joint_names),
            "points": [
                {"time_from_start": float(t),
                 "positions": [float(x) for x in k[:, 0]],
                 "velocities": [float(x) for x in k[:, 1]],
                 "accelerations": [float(x) for x in k[:, 2]]}
                for t, k in zip(self.knot_times, self.knots)],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Trajectory":
        try:
            names = list(data["joint_names"])
            points = data["points"]
            times = [float(p["time_from_start"]) for p in points]
            n = len(names)
            knots = []
            for i, p in enumerate(points):
                pos = [float(x) for x in p["positions"]]
                vel = [float(x) for x in p.get("velocities") or [0.0] * n]
                acc = [float(x) for x in p.get("accelerations") or [0.0] * n]
                if not len(pos) == len(vel) == len(acc) == n:
                    raise ValueError(f"point {i}: expected {n} positions, velocities and "
                                     f"accelerations")
                knots.append(np.stack([pos, vel, acc], axis=-1))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a JointTrajectory document: missing or bad field {exc}") from None
        return cls(times, np.array(knots), names)

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> "Trajectory":
        return cls.from_dict(json.loads(text))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Trajectory) and self.joint_names == other.joint_names
                and np.array_equal(self.knot_times, other.knot_times)
                and np.array_equal(self.knots, other.knots))

    def __repr__(self) -> str:
        return (f"Trajectory(n_joints={self.n_joints}, knots={len(self.knot_times)}, "
                f"duration={self.duration:g} s)")


def rest_state(positions: Sequence[float]) -> np.ndarray:
    """(n, 3) state at rest at the given positions."""
    p = np.asarray(positions, dtype=float)
    return np.stack([p, np.zeros_like(p), np.zeros_like(p)], axis=-1)
