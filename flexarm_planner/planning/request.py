"""One planning request, checked once: :func:`validate_request` -> :class:`PlanRequest`.

Everything downstream (the planner's candidate generation and selection, the ROS node, the
CLI) takes the frozen :class:`PlanRequest`; nothing re-checks it, and the values derived from
it (X0, the motion scale, the features Q) are computed here once.

A state is an (n, 3) array of (theta [rad], omega [rad/s], alpha [rad/s^2]) per joint; a
plain (n,) array of positions means the arm at rest there.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from flexarm_planner.errors import MotorLimitError, PlanningRequestError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.bounds import MAX_JOINT_ACCELERATION, MAX_JOINT_SPEED
from flexarm_planner.physics.limits import check_trajectory, shortest_feasible_duration
from flexarm_planner.physics.trajectory import Trajectory, rest_state
from flexarm_planner.planning.band import NOMINAL, RobustnessBand
from flexarm_planner.planning.checks import finite_number
from flexarm_planner.planning.qc import (motion_scale, qc_trajectory, request_features,
                                         x0_via_points)

__all__ = ["METHODS", "MIN_DURATION", "MAX_DURATION", "PlanRequest", "PlanningRequestError",
           "as_state", "check_payload", "validate_request"]

#: The planning methods a request may name.
METHODS = ("qc", "pso", "bpnn")

#: Shortest and longest motion the planner accepts, s.
MIN_DURATION = 0.05
MAX_DURATION = 60.0

_COMPONENTS = ("position", "velocity", "acceleration")
_BOUNDS = ((1, MAX_JOINT_SPEED, "rad/s"), (2, MAX_JOINT_ACCELERATION, "rad/s^2"))
#: samples of the QC quintic checked against the joint limits
QC_LIMIT_SAMPLES = 257


def check_payload(payload) -> float:
    """A request's tip payload as kg (a float >= 0, finite); raises PlanningRequestError.
    Whether the motors can move it is :func:`validate_request`'s check of the quintic."""
    p = finite_number(payload, "payload", "mass in kg")
    if p < 0.0:
        raise PlanningRequestError(f"payload must be >= 0 kg (0: none), got {p:g} kg")
    return p


def as_state(value: Sequence[float] | np.ndarray, n: int, name: str) -> np.ndarray:
    """(n,) positions (at rest) or (n, 3) (theta, omega, alpha) -> a new (n, 3) float array.

    Raises PlanningRequestError naming ``name`` for non-numbers or another shape."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningRequestError(f"{name}: expected numbers, got {value!r}") from None
    if a.shape == (n,):
        return rest_state(a)
    if a.shape == (n, 3):
        return a.copy()
    if a.ndim == 1 or (a.ndim == 2 and a.shape[1] == 3):
        raise PlanningRequestError(f"{name}: expected {n} joints, got {a.shape[0]}")
    raise PlanningRequestError(
        f"{name}: expected {n} joint positions (or {n} x (position, velocity, acceleration)), "
        f"got shape {a.shape}")


@dataclasses.dataclass(frozen=True, eq=False)
class PlanRequest:
    """A checked request and the values derived from it (arrays read-only).

    Attributes:
        start, goal: (n, 3) states, finite, positions inside the joint limits.
        duration: T, s, in [MIN_DURATION, MAX_DURATION].
        method: one of :data:`METHODS`.
        joint_names: the arm's joint names, in the order of the state rows.
        seed: seed of the stochastic methods (>= 0).
        allowed_planning_time: the longest the plan may take, s (> 0, finite), counted from
            the start of the planning; None: no limit.  Every method honours it: a search
            stops at its deadline and answers its best so far (``PlanResult.deadline_reached``).
        x0: X0 (eq. 51-52), the QC quintic's states at the N via-point times, (N, n, 3).
        scale: the motion scale of the via-point correction (N, n, 3)
            (:func:`flexarm_planner.planning.qc.motion_scale`).
        features: Q (eq. 46), (n, 8).
        payload: kg carried at the tip besides the arm file's payload (0: none); the arm the
            request was checked for carries it.
        band: the uncertainty the plan must tolerate (:class:`~flexarm_planner.planning.band.
            RobustnessBand`; ``NOMINAL``: none); ``payload`` lies in its payload interval.
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float
    method: str
    joint_names: tuple[str, ...]
    seed: int
    allowed_planning_time: float | None
    x0: np.ndarray
    scale: np.ndarray
    features: np.ndarray
    payload: float = 0.0
    band: RobustnessBand = NOMINAL

    @property
    def n_via(self) -> int:
        """N, the via-points per joint of X0."""
        return int(self.x0.shape[0])


def validate_request(arm: ArmParameters, start, goal, duration, method: str,
                     joint_names: Sequence[str] | None = None, *, seed: int = 0,
                     n_via: int = 3, allowed_planning_time: float | None = None,
                     payload: float = 0.0, band: RobustnessBand | None = None) -> PlanRequest:
    """Check a planning request for ``arm``; return it as a :class:`PlanRequest` with X0,
    the motion scale and Q for ``n_via`` via-points.  ``payload``: kg the request carries at
    the tip besides the arm file's (:func:`check_payload`); ``arm`` is the arm carrying it
    (:meth:`Planner.for_payload`), whose motor limits the quintic is checked against.
    ``band``: the robustness band (None: none); the payload must lie in its payload interval,
    and the quintic must keep the motor limits also at its heaviest payload.

    ``start``/``goal``: (n,) positions at rest or (n, 3) states; ``duration`` s; empty or
    None ``joint_names`` mean the arm's order; ``allowed_planning_time`` s or None (no limit).
    Checked in this order: method (exactly one of
    METHODS, no padding or other case), joint names, start, goal (finite, positions inside the
    joint limits, |velocity| <= MAX_JOINT_SPEED, |acceleration| <= MAX_JOINT_ACCELERATION of
    :mod:`flexarm_planner.physics.bounds`), duration, seed, allowed planning time, and last that the QC quintic
    between them (the reference every method corrects, and the centre of the PSO box) stays
    inside the joint limits (at its via points and at QC_LIMIT_SAMPLES times) and keeps the
    motor limits (else MotorLimitError with the shortest feasible duration).  Raises
    PlanningRequestError with one precise message per failure."""
    n = arm.n
    if not isinstance(method, str) or method not in METHODS:
        raise PlanningRequestError(f"method {method!r} is unknown; choose one of {', '.join(METHODS)}")
    if joint_names is not None and len(joint_names) > 0:
        names = list(joint_names)
        if len(names) != n:
            raise PlanningRequestError(f"joint_names: expected {n} joints {list(arm.joint_names)}, "
                                       f"got {len(names)} {names}")
        if names != list(arm.joint_names):
            raise PlanningRequestError(f"joint_names: expected {list(arm.joint_names)} in this "
                                       f"order, got {names}")
    s = as_state(start, n, "start")
    g = as_state(goal, n, "goal")
    for name, st in (("start", s), ("goal", g)):
        if not np.all(np.isfinite(st)):
            j, c = (int(x[0]) for x in np.nonzero(~np.isfinite(st)))
            raise PlanningRequestError(f"{name} {_COMPONENTS[c]} of joint {j + 1} "
                                       f"({arm.joint_names[j]}) is not a finite number: {st[j, c]}")
        out = (st[:, 0] < arm.lower) | (st[:, 0] > arm.upper)
        if out.any():
            j = int(np.argmax(out))
            raise PlanningRequestError(
                f"{name} position of joint {j + 1} ({arm.joint_names[j]}) = {st[j, 0]:.6g} rad is "
                f"outside the joint limits [{arm.lower[j]:.6g}, {arm.upper[j]:.6g}]")
        for c, bound, unit in _BOUNDS:
            out = np.abs(st[:, c]) > bound
            if out.any():
                j = int(np.argmax(out))
                raise PlanningRequestError(
                    f"{name} {_COMPONENTS[c]} of joint {j + 1} ({arm.joint_names[j]}) = "
                    f"{st[j, c]:.6g} {unit} exceeds the bound +-{bound:g} {unit} "
                    "(flexarm_planner.physics.bounds)")
    T = finite_number(duration, "duration", "number of seconds")
    if T <= 0:
        raise PlanningRequestError(f"duration must be positive, got {T:g} s")
    if not MIN_DURATION <= T <= MAX_DURATION:
        raise PlanningRequestError(f"duration {T:g} s is outside [{MIN_DURATION:g}, "
                                   f"{MAX_DURATION:g}] s")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlanningRequestError(f"seed must be a non-negative integer, got {seed!r}")
    allowed = None
    if allowed_planning_time is not None:
        try:
            allowed = float(allowed_planning_time)
        except (TypeError, ValueError):
            raise PlanningRequestError(f"allowed_planning_time: expected a number of seconds, "
                                       f"got {allowed_planning_time!r}") from None
        if not (math.isfinite(allowed) and allowed > 0):
            raise PlanningRequestError(f"allowed_planning_time must be a positive, finite number "
                                       f"of seconds, got {allowed_planning_time!r}")
    p = check_payload(payload)
    band = NOMINAL if band is None else band
    if not isinstance(band, RobustnessBand):
        raise PlanningRequestError(f"band: expected a RobustnessBand, got {band!r}")
    band.check_payload(p)
    x0 = x0_via_points(s, g, T, n_via)
    qc = qc_trajectory(s, g, T)
    _check_qc_inside_limits(arm, qc, x0)
    _check_qc_motor_limits(arm, qc, s, g, p)
    if band.payload_upper > p:  # the band's heaviest arm must be able to move it too
        heavy = band.payload_upper
        _check_qc_motor_limits(dataclasses.replace(arm, payload=arm.payload - p + heavy), qc,
                               s, g, heavy)
    scale = motion_scale(s, g, T, n_via)
    features = request_features(s, g, T)
    for a in (s, g, x0, scale, features):
        a.setflags(write=False)
    return PlanRequest(start=s, goal=g, duration=T, method=method,
                       joint_names=tuple(arm.joint_names), seed=int(seed),
                       allowed_planning_time=allowed, x0=x0, scale=scale,
                       features=features, payload=p, band=band)


def _check_qc_inside_limits(arm: ArmParameters, qc: Trajectory, x0: np.ndarray) -> None:
    """Raise PlanningRequestError if the QC quintic ``qc`` of the request leaves the joint
    limits (boundary velocities or accelerations too large for its duration): at the via
    points X0 ``x0`` (N, n, 3) exactly, and at QC_LIMIT_SAMPLES times."""
    T = qc.duration
    t = np.linspace(0.0, T, QC_LIMIT_SAMPLES)
    pos = qc.at_time(t)[0]                                               # (S, n)
    pos = np.concatenate([pos, x0[..., 0]])
    out = (pos < arm.lower) | (pos > arm.upper)
    if out.any():
        j = int(np.nonzero(out.any(axis=0))[0][0])
        worst = pos[:, j][np.argmax(np.maximum(pos[:, j] - arm.upper[j], arm.lower[j] - pos[:, j]))]
        raise PlanningRequestError(
            f"the quintic (qc) from start to goal in {T:g} s leaves the joint limits: joint "
            f"{j + 1} ({arm.joint_names[j]}) reaches {worst:.6g} rad, limits "
            f"[{arm.lower[j]:.6g}, {arm.upper[j]:.6g}]; the boundary velocities or "
            "accelerations are too large for this duration")


def _check_qc_motor_limits(arm: ArmParameters, qc: Trajectory, start: np.ndarray,
                           goal: np.ndarray, payload: float = 0.0) -> None:
    """Raise MotorLimitError (a PlanningRequestError carrying the shortest feasible duration)
    unless the request's QC quintic keeps the arm's velocity, acceleration and torque limits
    (:func:`flexarm_planner.physics.limits.check_trajectory`): every plan is anchored at X0 and
    moves at least as hard as QC, so a request whose QC breaks them is refused before any
    search (docs/planning.md, "Motor limits")."""
    violation = check_trajectory(arm, qc)
    if violation is None:
        return
    T = shortest_feasible_duration(arm, start, goal)
    shortest = (f"the shortest feasible duration is {T:.3f} s" if np.isfinite(T) else
                "no duration up to 60 s keeps them")
    carrying = f" carrying a payload of {payload:g} kg" if payload > 0.0 else ""
    raise MotorLimitError(f"a motion of {qc.duration:g} s from start to goal{carrying} cannot "
                          f"keep the arm's motor limits: its quintic's {violation.message}; "
                          f"{shortest}", T)
