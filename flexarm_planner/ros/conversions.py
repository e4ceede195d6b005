"""Conversions between ROS 2 messages and the pure core (Trajectory, (n, 3) states, PlanResult).

Imports only message packages (no rclpy node machinery), so it is cheap and unit-testable.
Conventions (docs/interfaces.md):
- a ``trajectory_msgs/JointTrajectoryPoint`` state: ``positions`` (n), ``velocities`` and
  ``accelerations`` either empty (= zero) or n long; ``time_from_start`` ignored for states;
- a ``trajectory_msgs/JointTrajectory`` mirrors :meth:`Trajectory.to_dict`: one point per knot.
A request is only converted here; :func:`flexarm_planner.planning.request.validate_request`
checks it.  A state that cannot be converted raises
:class:`flexarm_planner.errors.PlanningRequestError` naming the field; errors in a trajectory
message raise ``ValueError``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_planner.errors import ErrorCode, PlanningRequestError
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.planning.band import NO_BAND_FOR_CALM, NOMINAL, RobustnessBand
from flexarm_planner.planning.calm import CalmResult
from flexarm_planner.planning.candidates import Candidate
from flexarm_planner.planning.outcome import PlanOutcome
from flexarm_planner.planning.planner import PlanResult

__all__ = ["duration_to_msg", "duration_from_msg", "trajectory_to_msg", "trajectory_from_msg",
           "point_to_state", "request_to_plan_args", "request_to_calm_args", "result_to_response",
           "calm_result_to_response", "error_to_response",
           "response_to_result", "response_to_dict",
           "trajectory_from_response"]


# ---------------------------------------------------------------------------- durations

def duration_to_msg(seconds: float):
    """float seconds -> builtin_interfaces/Duration (nanosecond resolution, rounded)."""
    ns = int(round(float(seconds) * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def duration_from_msg(d) -> float:
    return float(d.sec) + 1e-9 * float(d.nanosec)


# ---------------------------------------------------------------------------- trajectories

def trajectory_to_msg(traj: Trajectory, stamp=None):
    """Core Trajectory -> trajectory_msgs/JointTrajectory (positions, velocities, accelerations
    and time_from_start per knot)."""
    msg = JointTrajectory()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.joint_names = list(traj.joint_names)
    points = []
    for t, knot in zip(traj.knot_times, traj.knots):
        p = JointTrajectoryPoint()
        p.positions = knot[:, 0].tolist()
        p.velocities = knot[:, 1].tolist()
        p.accelerations = knot[:, 2].tolist()
        p.time_from_start = duration_to_msg(t)
        points.append(p)
    msg.points = points
    return msg


def _point_components(points, attr: str, n: int, required: bool) -> np.ndarray:
    """(K, n) array of one component (``positions``, ``velocities``, ``accelerations``) of all
    points, vectorised (one join of the float64 buffers); an empty optional entry is zero.
    Raises ValueError naming the first point of a wrong length."""
    rows = [getattr(p, attr) for p in points]
    lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    bad = (lens != n) & ((lens != 0) | required)
    if bad.any():
        i = int(np.argmax(bad))
        if required:
            raise ValueError(f"point {i}.{attr}: expected {n} values (one per joint), "
                             f"got {int(lens[i])}")
        raise ValueError(f"point {i}.{attr}: expected {n} values (one per position) or none "
                         f"(= zero), got {int(lens[i])}")
    out = np.zeros((len(rows), n))
    full = lens == n
    if not full.any():
        return out
    sel = rows if full.all() else [r for r, f in zip(rows, full) if f]
    try:  # rclpy gives array.array('d'): join the raw buffers
        flat = np.frombuffer(b"".join(sel), dtype=np.float64)
    except TypeError:  # plain sequences
        flat = np.asarray([list(r) for r in sel], dtype=float).ravel()
    out[full] = flat.reshape(-1, n)
    return out


def trajectory_from_msg(msg, expected_names: Sequence[str] | None = None) -> Trajectory:
    """trajectory_msgs/JointTrajectory -> core Trajectory.

    With ``expected_names`` the message's joints must be the same set; they are reordered to
    ``expected_names`` (as a joint_trajectory_controller does).  Empty velocities/accelerations
    mean zero.  Vectorised over the points (a 10,000-point message converts in milliseconds).
    Raises ValueError with a precise message (naming the first offending point)."""
    names = list(msg.joint_names)
    n = len(names)
    if n == 0:
        raise ValueError("trajectory has no joint_names")
    if len(set(names)) != n:
        raise ValueError(f"trajectory joint_names are not unique: {names}")
    order = list(range(n))
    out_names = names
    if expected_names is not None:
        expected = list(expected_names)
        if len(expected) != n:
            raise ValueError(f"trajectory has {n} joints {names}, expected {len(expected)} "
                             f"{expected}")
        if set(expected) != set(names):
            unknown = [j for j in names if j not in expected]
            raise ValueError(f"trajectory joint_names {names}: unknown joint(s) {unknown}, "
                             f"expected {expected}")
        order = [names.index(j) for j in expected]
        out_names = expected
    points = msg.points
    if len(points) < 2:
        raise ValueError(f"trajectory needs at least 2 points (start and goal), got "
                         f"{len(points)}")
    knots = np.stack([_point_components(points, "positions", n, True),
                      _point_components(points, "velocities", n, False),
                      _point_components(points, "accelerations", n, False)], axis=-1)[:, order]
    finite = np.isfinite(knots).all(axis=(1, 2))
    if not finite.all():
        raise ValueError(f"point {int(np.argmin(finite))} has a non-finite value")
    durs = [p.time_from_start for p in points]
    times = (np.fromiter((d.sec for d in durs), dtype=float, count=len(durs))
             + 1e-9 * np.fromiter((d.nanosec for d in durs), dtype=float, count=len(durs)))
    step_ok = np.diff(times) > 0
    if not step_ok.all():
        i = int(np.argmin(step_ok)) + 1
        raise ValueError(f"trajectory time_from_start must be strictly increasing: point {i} at "
                         f"{times[i]:.9g} s is not after point {i - 1} at {times[i - 1]:.9g} s")
    return Trajectory(times, knots, out_names)


# ---------------------------------------------------------------------------- requests

def point_to_state(point, name: str, n: int | None = None) -> np.ndarray:
    """A JointTrajectoryPoint state -> (m, 3) (theta, omega, alpha), m = len(positions);
    empty velocities or accelerations mean zero.  For a request only converts (n None:
    whether m is the arm's joint count is checked by ``validate_request``); with ``n`` (a
    trajectory message, which no later check sees) the positions must be n long.  Raises
    PlanningRequestError (a ValueError) naming the field when velocities or accelerations
    are neither empty nor m long (no state to convert), or the positions not n long."""
    positions = list(point.positions)
    m = len(positions)
    if n is not None and m != n:
        raise PlanningRequestError(f"{name}.positions: expected {n} values (one per joint), "
                                   f"got {m}")
    out = np.zeros((m, 3))
    out[:, 0] = positions
    for c, field in ((1, "velocities"), (2, "accelerations")):
        values = list(getattr(point, field))
        if not values:
            continue
        if len(values) != m:
            raise PlanningRequestError(f"{name}.{field}: expected {m} values (one per position) "
                                       f"or none (= zero), got {len(values)}")
        out[:, c] = values
    return out


def request_to_plan_args(request, default_method: str,
                         default_allowed_planning_time: float | None = None,
                         default_band: RobustnessBand = NOMINAL) -> dict:
    """PlanTrajectory.Request -> keyword arguments of :meth:`Planner.request` (start, goal,
    duration, method, seed, joint_names, allowed_planning_time, payload, band).  Converts only
    (an empty method becomes ``default_method``, an allowed planning time of 0
    ``default_allowed_planning_time``, empty joint names None, the band
    :func:`request_band` of ``default_band``); :func:`validate_request` checks the rest (a
    negative or non-finite allowance is refused there)."""
    allowed = float(request.allowed_planning_time)
    return {
        "payload": float(request.payload),
        "allowed_planning_time": default_allowed_planning_time if allowed == 0.0 else allowed,
        "start": point_to_state(request.start, "start"),
        "goal": point_to_state(request.goal, "goal"),
        "duration": float(request.duration),
        "method": request.method or default_method,  # not stripped: " bpnn " is refused
        "seed": int(request.seed),
        "joint_names": list(request.joint_names) or None,
        "band": request_band(request, default_band),
    }


def request_band(request, default: RobustnessBand) -> RobustnessBand | None:
    """The robustness band of a PlanTrajectory.Request (:meth:`RobustnessBand.of_request`: its
    ``stiffness_uncertainty``, ``payload_lower`` and ``payload_upper``, 0 meaning the node's
    ``default``; None when all are 0).  Raises PlanningRequestError for values out of
    range."""
    return RobustnessBand.of_request(request.stiffness_uncertainty, request.payload_lower,
                                     request.payload_upper, default)


def request_to_calm_args(request, default_method: str, default_allowed_planning_time: float,
                         default_residual_tolerance: float) -> dict:
    """A fastest-calm-move PlanTrajectory.Request (duration 0) -> keyword arguments of
    :func:`flexarm_planner.planning.calm.fastest_calm_move` after the planner (start, goal,
    method, tolerance, seed, joint_names, allowed_planning_time); a residual_tolerance of 0
    becomes ``default_residual_tolerance`` (m).  Converts only, like
    :func:`request_to_plan_args`."""
    args = request_to_plan_args(request, default_method, default_allowed_planning_time)
    del args["duration"]
    if args.pop("band") is not None:
        raise PlanningRequestError(NO_BAND_FOR_CALM)
    tol = float(request.residual_tolerance)
    args["tolerance"] = default_residual_tolerance if tol == 0.0 else tol
    return args


# ---------------------------------------------------------------------------- responses

def result_to_response(result: PlanResult, response, message: str = ""):
    """Fill a PlanTrajectory.Response from a core PlanResult (success, error_code SUCCESS):
    its fields, the outcome (``PlanOutcome``'s value) and the kept candidate both as the
    ``candidate`` string and as fields (:meth:`Candidate.fields`)."""
    response.success = True
    response.error_code = int(ErrorCode.SUCCESS)
    response.message = message
    response.trajectory = trajectory_to_msg(result.trajectory)
    response.objective = float(result.objective)
    response.objective_qc = float(result.objective_qc)
    response.planning_time = float(result.planning_time)
    response.method = str(result.method)
    response.fallback = bool(result.fallback)
    response.candidate = str(result.candidate)
    response.warnings = [str(w) for w in result.warnings]
    response.allowed_planning_time = float(result.allowed_planning_time or 0.0)  # 0: no limit
    response.deadline_reached = bool(result.deadline_reached)
    response.negligible_vibration = bool(result.negligible_vibration)
    response.outcome = int(PlanOutcome(result.outcome))
    for name, value in result.candidate.fields().items():
        setattr(response, name, value)
    response.duration = float(result.trajectory.duration)
    response.residual_amplitude = float("nan")
    response.residual_tolerance = float("nan")
    return response


def calm_result_to_response(result: CalmResult, response, message: str = ""):
    """Fill a PlanTrajectory.Response from a fastest calm move that met its tolerance: its
    plan as :func:`result_to_response` does, the chosen duration, the predicted residual and
    the tolerance; planning_time and allowed_planning_time are the whole search's, and
    deadline_reached whether the allowance cut it."""
    if not result.met:
        raise ValueError(f"calm_result_to_response needs a result that met its tolerance, got "
                         f"{result.status.value}")
    result_to_response(result.plan, response, message)
    response.planning_time = float(result.planning_time)
    response.allowed_planning_time = float(result.allowed_planning_time or 0.0)
    response.deadline_reached = bool(result.deadline_reached)
    response.duration = float(result.duration)
    response.residual_amplitude = float(result.residual)
    response.residual_tolerance = float(result.tolerance)
    return response


def error_to_response(code: ErrorCode, message: str, response):
    """Fill a PlanTrajectory.Response for a request that was not planned (success false)."""
    if code == ErrorCode.SUCCESS:
        raise ValueError("error_to_response needs a failure code, got SUCCESS")
    response.success = False
    response.error_code = int(code)
    response.message = message
    return response


def trajectory_from_response(response) -> Trajectory:
    return trajectory_from_msg(response.trajectory)


def response_to_result(response) -> PlanResult:
    """A PlanTrajectory.Response that carries a plan (error_code SUCCESS or EXECUTION_FAILED)
    -> the PlanResult the planner made, read from the fields: the trajectory, J, the outcome
    (``outcome``), the candidate (``candidate_source``, ``candidate_head``,
    ``candidate_exemplar``, ``candidate_scale``, ``refinement_steps``; the ``candidate`` string
    only where ``candidate_source`` is empty), the flags and the warnings; an allowed planning time of 0 is None (no
    limit).  The note is not a field of its own (it is part of ``message``): "".  Raises
    ValueError for a response without a plan, or with an outcome or candidate this client does
    not know (a newer planner's)."""
    if not response.trajectory.points:
        raise ValueError(f"the response carries no plan (error_code {response.error_code}: "
                         f"{response.message})")
    try:
        outcome = PlanOutcome(int(response.outcome))
    except ValueError:
        raise ValueError(f"unknown outcome {int(response.outcome)} (a newer planner?)") from None
    if response.candidate_source:
        candidate = Candidate.from_fields(str(response.candidate_source),
                                          int(response.candidate_head),
                                          int(response.candidate_exemplar),
                                          float(response.candidate_scale),
                                          int(response.refinement_steps))
    elif response.candidate:  # a server that fills the text only (an older planner)
        candidate = Candidate.parse(str(response.candidate))
    else:
        raise ValueError("the response names no candidate (candidate_source and candidate "
                         "empty): not a plan of a flexarm planner")
    return PlanResult(trajectory_from_response(response), float(response.objective),
                      float(response.objective_qc), str(response.method),
                      float(response.planning_time), [str(w) for w in response.warnings],
                      candidate, fallback=bool(response.fallback),
                      allowed_planning_time=float(response.allowed_planning_time) or None,
                      deadline_reached=bool(response.deadline_reached),
                      negligible_vibration=bool(response.negligible_vibration), outcome=outcome)


def response_to_dict(response) -> dict:
    """A successful PlanTrajectory.Response -> the same JSON document as PlanResult.to_dict()
    (:func:`response_to_result`'s: ``candidate`` rendered from the candidate's fields, as the
    planner rendered the response's string)."""
    return response_to_result(response).to_dict()
