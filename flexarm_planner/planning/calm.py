"""The fastest calm move: the shortest duration whose plan stays calm after the stop.

    result = fastest_calm_move(planner, start, goal, "pso", tolerance=0.2)
    result.status        # CalmStatus.MET (else NOT_MET / DEADLINE, and no plan)
    result.duration      # the chosen duration T, s
    result.residual      # its predicted residual end-effector amplitude, m (<= tolerance)
    result.plan          # the PlanResult of the method at T (its trajectory, J, warnings ...)

The residual measure (:func:`residual_amplitude`) is the **residual end-effector amplitude**,
m: the largest distance between the actual tip (link angles theta + delta) and the commanded
tip (theta) over ``window`` seconds after the stop, with the commanded arm holding the goal
(``VibrationResponse.metrics()["residual_amplitude"]``).  It is what an engineer sees: how far
the tip still swings once the motion is over.  Neither model has damping, so the swing does
not decay; the window (default 3 s, four periods of the slowest mode of the default arm at
theta = 0, 0.74 s) is where its largest excursion is looked for.  Two models
(``CalmSettings.model``):

* ``paper``: the paper's vibration model (Theorem 1, the fast stepper of
  :func:`~flexarm_planner.physics.vibration.paper_response` at ``dt``);
* ``both`` (default): the larger of the paper model's and the coupled model's
  (:func:`~flexarm_planner.physics.coupled.simulate`, RK4 at ``coupled_dt``, the simulator's
  dynamics).  The paper's model drops the inertial coupling between the joints, and on the
  quintic the coupled arm's residual is several times the paper model's (figures:
  docs/planning.md, "Fastest calm move"): a move calm only on the paper's model shakes on the
  simulator.  RK4 at 2 ms gives the residual of the 0.1 ms simulation closely at a small cost
  per plan (figures in docs/history.md, "Fastest calm move").

The search (:func:`fastest_calm_move`): durations from the shortest at which the request's
quintic keeps the arm's motor limits (:func:`~flexarm_planner.physics.limits.
shortest_feasible_duration`; no plan of any method is answered below it, docs/planning.md
"Motor limits") upwards on a geometric grid (ratio ``growth``) up to ``max_duration``; at each
the method's plan (:meth:`Planner.plan`: qc, pso or bpnn, the same seed) and its residual.  The
first grid duration that meets the tolerance and the last one that did not bracket the
answer, which is then bisected to ``resolution`` seconds (the invariant: the lower end fails,
the upper end meets; the upper end is answered).  The residual is not monotone in the
duration (an undamped mode stopped at a multiple of its period stays still), so the answer is
the shortest duration that meets the tolerance on the grid and within its bracket, not
necessarily the global shortest: a dip narrower than one grid step below the answer can be
missed.  A looser tolerance never gives a longer duration (the grid is the same, and a
bisection step that meets the tighter tolerance meets the looser one; tested).

Bounded planning time: ``allowed_planning_time`` (s) bounds the whole search; each plan gets
what is left of it, and no plan starts after it.  Cut during the bisection, the shortest
duration found so far that meets the tolerance is answered (``deadline_reached``); cut before
any met it, the result has status DEADLINE and no plan.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import time
from typing import Sequence

import numpy as np

from flexarm_planner.errors import MotorLimitError, PlanningRequestError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.limits import shortest_feasible_duration
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.planning.planner import PlanResult, Planner
from flexarm_planner.planning.request import MAX_DURATION, MIN_DURATION

__all__ = ["RESIDUAL_MODELS", "CalmSettings", "CalmStatus", "CalmResult", "residual_amplitude",
           "predicted_residual", "validate_tolerance", "calm_requested", "fastest_calm_move", "DEFAULT_RESIDUAL_TOLERANCE"]

#: Default residual tolerance of the planner node (m): ``calm.residual_tolerance``.  For
#: scale: the quintic from rest at 0 to [1, 0.5, -1] leaves 0.80 m (paper model) at 1 s, and
#: 0.25 m (paper) / 0.55 m (coupled) at 1.2 s on the paper's arm.
DEFAULT_RESIDUAL_TOLERANCE = 0.2

#: The models a residual is predicted with (CalmSettings.model).
RESIDUAL_MODELS = ("paper", "both")


@dataclasses.dataclass(frozen=True)
class CalmSettings:
    """Settings of the search (defaults: docs/planning.md, "Fastest calm move").

    Attributes:
        model: one of :data:`RESIDUAL_MODELS`: ``paper``, or ``both`` (the larger of the paper
            and coupled models' residuals).
        window: s after the stop over which the residual amplitude is taken (> 0).
        dt: step of the paper model's response that measures it, s (> 0).
        coupled_dt: RK4 step of the coupled model's, s (> 0; stable below about 5 ms).
        growth: ratio of consecutive grid durations (> 1).
        resolution: the bisection stops when its bracket is at most this long, s (> 0).
        max_duration: the longest duration tried, s (in [MIN_DURATION, MAX_DURATION]).
    Raises ValueError for a value outside these ranges.
    """

    model: str = "both"
    window: float = 3.0
    dt: float = 1e-3
    coupled_dt: float = 2e-3
    growth: float = 1.1
    resolution: float = 0.01
    max_duration: float = 10.0

    def __post_init__(self) -> None:
        if self.model not in RESIDUAL_MODELS:
            raise ValueError(f"model {self.model!r} is unknown; choose one of "
                             f"{', '.join(RESIDUAL_MODELS)}")
        for name in ("window", "dt", "coupled_dt", "resolution"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive, finite number of seconds, got {v!r}")
        if not (math.isfinite(self.growth) and self.growth > 1.0):
            raise ValueError(f"growth must be a finite ratio above 1, got {self.growth!r}")
        if not MIN_DURATION <= self.max_duration <= MAX_DURATION:
            raise ValueError(f"max_duration must be in [{MIN_DURATION:g}, {MAX_DURATION:g}] s, "
                             f"got {self.max_duration!r}")


class CalmStatus(str, enum.Enum):
    """How a search ended."""

    #: a duration meeting the tolerance was found; the result has its plan
    MET = "met"
    #: no duration from the shortest feasible one up to ``max_duration`` meets the tolerance
    NOT_MET = "not_met"
    #: the allowed planning time ran out before any duration met the tolerance
    DEADLINE = "deadline"


@dataclasses.dataclass
class CalmResult:
    """Outcome of :func:`fastest_calm_move`.

    Attributes:
        status: see :class:`CalmStatus`.
        tolerance: the residual tolerance, m.
        shortest_feasible: the shortest duration at which the quintic keeps the motor limits,
            s (the search's lower bound; MIN_DURATION if that is longer).
        duration: the chosen duration, s (MET), else NaN.
        residual: its predicted residual end-effector amplitude, m (MET), else NaN: the
            larger of ``residual_paper`` and ``residual_coupled`` (model ``both``), or
            ``residual_paper`` (model ``paper``).
        residual_paper, residual_coupled: the two models' residuals of the plan, m (NaN if
            not MET; the coupled one NaN under model ``paper``).
        model: the residual model (:data:`RESIDUAL_MODELS`).
        plan: the method's plan at ``duration`` (MET), else None.
        durations, residuals: every duration tried (s) and its residual (m; NaN where no plan
            was made at that duration, see ``refusals``), in the order tried, shape (E,).
        refusals: messages of the durations at which the request itself was refused (the
            quintic leaves the joint limits for a moving start at a short duration).
        best_duration, best_residual: the duration with the smallest residual tried (s, m):
            what the message of a NOT_MET result quotes.
        planning_time: wall-clock time of the whole search, s.
        allowed_planning_time: the limit, s (None: none).
        deadline_reached: the limit stopped the search early.
        method: the method of every plan.
    """

    status: CalmStatus
    tolerance: float
    shortest_feasible: float
    duration: float
    residual: float
    residual_paper: float
    residual_coupled: float
    model: str
    plan: PlanResult | None
    durations: np.ndarray
    residuals: np.ndarray
    refusals: list[str]
    best_duration: float
    best_residual: float
    planning_time: float
    allowed_planning_time: float | None
    deadline_reached: bool
    method: str

    @property
    def met(self) -> bool:
        return self.status is CalmStatus.MET

    @property
    def message(self) -> str:
        """One sentence on the outcome (the service's message, the CLI's line)."""
        tried = len(self.durations)
        if self.met:
            models = ("paper model" if self.model == "paper" else
                      f"paper model {self.residual_paper:.4g} m, coupled model "
                      f"{self.residual_coupled:.4g} m")
            text = (f"fastest calm move ({self.method}): {self.duration:.3f} s, predicted "
                    f"residual end-effector amplitude {self.residual:.4g} m ({models}) <= "
                    f"tolerance "
                    f"{self.tolerance:.4g} m (shortest feasible {self.shortest_feasible:.3f} s, "
                    f"{tried} durations tried in {self.planning_time:.2f} s)")
            if self.deadline_reached:
                text += ("; the allowed planning time ended the bisection: the shortest "
                         "duration found so far")
            return text
        best = (f"; the smallest residual found is {self.best_residual:.4g} m at "
                f"{self.best_duration:.3f} s" if math.isfinite(self.best_residual) else "")
        if self.status is CalmStatus.NOT_MET:
            return (f"no duration from {self.shortest_feasible:.3f} s (the shortest within the "
                    f"motor limits) to {self.durations.max() if tried else math.nan:.3f} s "
                    f"meets the residual tolerance {self.tolerance:.4g} m with method "
                    f"{self.method}{best}")
        return (f"the allowed planning time of {self.allowed_planning_time:g} s ran out after "
                f"{tried} durations, before any met the residual tolerance "
                f"{self.tolerance:.4g} m with method {self.method}{best}")


def residual_amplitude(arm: ArmParameters, trajectory: Trajectory,
                       settings: CalmSettings | None = None) -> tuple[float, float]:
    """Residual end-effector amplitudes (paper model, coupled model), m: max over
    (tf, tf + window] of |p(theta + delta) - p(theta)| (p the planar tip position, forward
    kinematics), the commanded arm at rest at the goal after tf.  The paper's model
    (Theorem 1) by the fast stepper at ``settings.dt``; the coupled model by RK4 at
    ``settings.coupled_dt``, NaN unless ``settings.model`` is ``both``.  ``trajectory`` ends at
    rest (the arm holds its goal)."""
    s = settings or CalmSettings()
    paper = float(paper_response(arm, trajectory, s.dt, t_after=s.window).metrics()[
        "residual_amplitude"])
    if s.model == "paper":
        return paper, math.nan
    coupled = float(simulate(arm, trajectory, s.coupled_dt, t_after=s.window).metrics()[
        "residual_amplitude"])
    return paper, coupled


def predicted_residual(paper: float, coupled: float) -> float:
    """The residual the tolerance is checked against, m: the larger of the two (a NaN coupled
    one, model ``paper``, is ignored)."""
    return paper if math.isnan(coupled) else max(paper, coupled)


def _tolerance_number(tolerance) -> float:
    """``tolerance`` as a float (m); PlanningRequestError unless it is a number (a bool is
    not a number here)."""
    if isinstance(tolerance, bool):
        raise PlanningRequestError(f"residual_tolerance: expected a number of metres, got "
                                   f"{tolerance!r}")
    try:
        return float(tolerance)
    except (TypeError, ValueError):
        raise PlanningRequestError(f"residual_tolerance: expected a number of metres, got "
                                   f"{tolerance!r}") from None


def validate_tolerance(tolerance) -> float:
    """The residual tolerance as a float, m.  Raises PlanningRequestError unless it is a
    positive, finite number (a bool is not a number here)."""
    tol = _tolerance_number(tolerance)
    if not math.isfinite(tol):
        raise PlanningRequestError(f"residual_tolerance must be a finite number of metres, got "
                                   f"{tolerance!r}")
    if tol <= 0:
        raise PlanningRequestError(f"residual_tolerance must be positive, got {tol:g} m")
    return tol


def calm_requested(duration, residual_tolerance) -> bool:
    """Whether a service request asks for the fastest calm move: ``duration`` 0 (s).  A
    ``residual_tolerance`` (m) is then 0 (the node's default) or checked by
    :func:`validate_tolerance`; with any other duration it must be 0.  Raises
    PlanningRequestError for a tolerance that is not a number, negative or non-finite, or
    given with a duration (the duration itself is checked by ``validate_request``)."""
    tol = _tolerance_number(residual_tolerance)
    try:
        calm = float(duration) == 0.0
    except (TypeError, ValueError):
        calm = False  # validate_request names the bad duration
    if not calm:
        if tol != 0.0:
            raise PlanningRequestError(
                f"residual_tolerance ({residual_tolerance!r} m) applies only to the fastest "
                f"calm move (duration 0); this request has duration {duration!r} s: give 0 "
                "as the tolerance or as the duration")
        return False
    if tol != 0.0:
        validate_tolerance(tol)
    return True


def fastest_calm_move(planner: Planner, start, goal, method: str, tolerance: float, *,
                      seed: int = 0, joint_names: Sequence[str] | None = None,
                      allowed_planning_time: float | None = None,
                      settings: CalmSettings | None = None) -> CalmResult:
    """The shortest duration (s) at which ``method``'s plan from ``start`` to ``goal`` keeps
    the predicted residual end-effector amplitude (:func:`residual_amplitude`) at or below
    ``tolerance`` (m), searched as the module docstring says.

    ``start``: (n,) positions at rest or an (n, 3) state; ``goal`` likewise, at rest (zero
    velocity and acceleration: the arm stops there).  ``seed``, ``joint_names`` and
    ``allowed_planning_time`` (s, None = no limit, counted from this call) as in
    :meth:`Planner.plan`.

    Raises PlanningRequestError (one message per failure) for a bad tolerance, a request that
    :func:`validate_request` refuses (method, joint names, states, seed, allowance: checked at
    ``settings.max_duration``), a goal that is not at rest, or NoModelError; MotorLimitError
    (with the shortest feasible duration) when not even ``settings.max_duration`` keeps the
    motor limits.  A tolerance no
    duration meets, or a deadline before any met it, is a result (status NOT_MET / DEADLINE)."""
    t0 = time.perf_counter()
    settings = settings or CalmSettings()
    tol = validate_tolerance(tolerance)
    # every scanned duration is a plan of its own: a rescue search per duration would multiply
    # the scan's time for the same answer (docs/planning.md, "Fastest calm move")
    planner = planner.without_rescue()
    arm = planner.arm
    req = planner.request(start, goal, settings.max_duration, method, seed,
                          joint_names=joint_names, allowed_planning_time=allowed_planning_time)
    moving = np.nonzero(req.goal[:, 1:])
    if moving[0].size:
        j, c = int(moving[0][0]), int(moving[1][0]) + 1
        raise PlanningRequestError(
            f"the fastest calm move needs a goal at rest: goal "
            f"{('velocity', 'acceleration')[c - 1]} of joint {j + 1} ({arm.joint_names[j]}) is "
            f"{req.goal[j, c]:.6g}, not 0")
    T_lo = shortest_feasible_duration(arm, req.start, req.goal, settings.max_duration)
    if not math.isfinite(T_lo):
        raise MotorLimitError(f"no duration up to {settings.max_duration:g} s keeps the arm's "
                              "motor limits from start to goal", T_lo)
    T_lo = max(T_lo, MIN_DURATION)
    allowed = req.allowed_planning_time
    deadline = None if allowed is None else t0 + allowed

    durations: list[float] = []
    residuals: list[float] = []
    refusals: list[str] = []
    plans: dict[float, tuple[PlanResult, tuple[float, float]]] = {}

    def out_of_time() -> bool:
        return deadline is not None and time.perf_counter() >= deadline

    def evaluate(T: float) -> float:
        """The residual of the method's plan at T (m); inf if the request is refused there."""
        left = None if deadline is None else max(deadline - time.perf_counter(), 1e-6)
        durations.append(T)
        try:
            plan = planner.plan(req.start, req.goal, T, req.method, req.seed,
                                joint_names=req.joint_names, allowed_planning_time=left)
        except PlanningRequestError as exc:  # e.g. a moving start's quintic leaves the limits
            refusals.append(f"{T:.3f} s: {exc}")
            residuals.append(math.nan)
            return math.inf
        pair = residual_amplitude(arm, plan.trajectory, settings)
        r = predicted_residual(*pair)
        residuals.append(r)
        plans[T] = (plan, pair)
        return r

    def finish(status: CalmStatus, T: float = math.nan, cut: bool = False) -> CalmResult:
        d, r = np.array(durations), np.array(residuals)
        finite = np.isfinite(r)
        k = int(np.argmin(np.where(finite, r, np.inf))) if finite.any() else -1
        met = status is CalmStatus.MET
        plan, (paper, coupled) = plans[T] if met else (None, (math.nan, math.nan))
        cut = cut or bool(plan is not None and plan.deadline_reached)
        return CalmResult(status, tol, T_lo, T if met else math.nan,
                          predicted_residual(paper, coupled), paper, coupled, settings.model,
                          plan, d, r, refusals,
                          float(d[k]) if k >= 0 else math.nan,
                          float(r[k]) if k >= 0 else math.nan,
                          time.perf_counter() - t0, allowed, cut, req.method)

    # the grid: T_lo * growth^k, capped at max_duration
    lo, hi = math.nan, math.nan
    T = T_lo
    while True:
        if out_of_time():
            return finish(CalmStatus.DEADLINE, cut=True)
        if evaluate(T) <= tol:
            hi = T
            break
        if T >= settings.max_duration:
            return finish(CalmStatus.NOT_MET)
        lo, T = T, min(T * settings.growth, settings.max_duration)
    if math.isnan(lo):  # the shortest feasible duration itself meets it
        return finish(CalmStatus.MET, hi)
    while hi - lo > settings.resolution:
        if out_of_time():
            return finish(CalmStatus.MET, hi, cut=True)
        mid = 0.5 * (lo + hi)
        if evaluate(mid) <= tol:
            hi = mid
        else:
            lo = mid
    return finish(CalmStatus.MET, hi)
