"""One planning API over the three methods: ``qc``, ``pso`` and ``bpnn``.

    planner = Planner(arm, model="models/default.npz")
    result = planner.plan(start, goal, duration=1.0, method="bpnn")
    result.trajectory.at_time(0.5); result.objective; result.objective_qc; result.warnings
    result.candidate  # Candidate: which candidate was kept (str: "network x0.75")
    result.fallback   # True when a fallback answered (each has a warning)

A plan is one checked request (:class:`PlanRequest`, :func:`validate_request`;
:meth:`Planner.request` picks the via-point count), candidate generation per method
(``pso``: the search; ``bpnn``: the network's correction and the nearest database exemplars,
or, outside the model's training domain, a short PSO search seeded with the network's output,
settings ``fallback_pso``) and one selection step (:meth:`Planner.plan_request`).

Selection: the plan is never worse than QC under the paper's model and never leaves the joint
limits or the arm's motor limits (velocity, acceleration, torque on the dense check of
:mod:`flexarm_planner.physics.limits`).  A request whose QC quintic breaks the motor limits is
refused by :func:`validate_request` before any candidate is made (:class:`MotorLimitError`, with the shortest duration at
which the quintic keeps them): the search is anchored at X0 and a via-point plan moves harder
than its quintic (the database's peak accelerations: docs/planning.md, "Motor limits").  The candidates of the first round are scored in one compiled call together with QC
and the best feasible one no worse than QC is kept; for the network these are its correction
(via-points - X0), three quarters and half of it, the model's other heads (``BpnnModel.heads``)
and the exemplars, for PSO its result.  If
none qualifies, the correction is scaled towards X0 (``bpnn``: by 0.25; ``pso``: by 0.5, then
0.25) and only then replaced by the QC trajectory, each time with a warning and
``fallback = True``.

Online refinement (``bpnn`` inside the domain, ``refine`` steps, default :data:`REFINE_STEPS`):
from the first round's best candidate (or from X0 when none beats QC) damped Gauss-Newton steps
on the paper model's J (:func:`~flexarm_planner.physics.kernels.gauss_newton_kernel`: the fast
stepper with the tangents of the deflection with respect to the 27 via-point values), each
tried at full length, then at half length if that fails, with the same checks, and kept only
when it lowers J; the kept candidate counts its steps (``Candidate.refined``,
``"network x0.75 +gn2"``).  With ``refine_model="linearized"`` (the default) the paper steps
are less damped (:data:`LINEARIZED_REFINE_DAMPING`) and ``blended_steps`` steps (default
:data:`BLENDED_STEPS`) follow on the blended cost with the coupled model linearised about the
motion (:data:`REFINE_MODELS`; exact steps of at most ``linear_step``, :data:`LINEAR_STEP`),
each kept when it lowers that cost and stays no worse than QC under the paper model (the full
step tried first, the half only if it fails; the count includes them); the plan is the point
of least blended cost that the linearised model puts no worse than QC (else the last one).
The coupled check (``coupled_check``) then runs it and its quintic on the coupled model itself
(RK4 at :data:`COUPLED_CHECK_STEP`, again at half the step when that puts the plan above
:data:`COUPLED_CHECK_DOUBT` x the quintic's J, since that step damps the arm's stiff mode) and,
if it rings more, answers the last earlier step that does not, else QC, with a ``note``; the
selection's second round, which is never refined, is checked the same way.  With
``refine_model="paper"`` the paper model's steps alone are taken and the coupled guard
(``coupled_guard``) checks the chosen plan under the linearised coupled model and, if it
predicts more vibration than QC's, takes a blended step from it, else answers the unrefined
candidate or QC, with a ``note``.

Bounded planning time (``allowed_planning_time``, s; None: no limit): the searches (``pso``,
and ``bpnn``'s fallback) are anytime and stop in time for the selection to finish within it,
answering their best so far with a warning and ``deadline_reached``.  Requests whose QC
already has negligible vibration (J_qc at most ``negligible_vibration`` times the motion's
spring energy, :func:`~flexarm_planner.planning.qc.motion_energy`; a motion that does not
vibrate at all) are answered with QC at once, no search (``negligible_vibration`` on the
result and a ``note``).
No ROS imports.
"""
from __future__ import annotations

import copy
import dataclasses
import enum
import functools
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from flexarm_planner.errors import NoModelError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import blended_cost, suppression
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.precompiled import (blended_gauss_newton_kernel, gauss_newton_kernel,
                                                 linear_objective_kernel, score_kernel)
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.trajectory import Trajectory, limit_check_times, via_point_times
from flexarm_planner.physics.vibration import n_steps, objective_step
from flexarm_planner.planning.bpnn import BpnnModel
from flexarm_planner.planning.pso import PsoResult, PsoSettings, SearchCut, pso_search
from flexarm_planner.planning.qc import (motion_energy, qc_trajectory,
                                         relative_vibration)
from flexarm_planner.planning.request import PlanRequest, check_payload, validate_request
from flexarm_planner.planning.settings import (BLENDED_STEPS, LINEAR_STEP, REFINE_MODEL,
                                              REFINE_MODELS, REFINE_STEPS, PlannerSettings)

__all__ = ["CandidateSource", "Candidate", "PlanResult", "Planner", "SELECTION_RESERVE",
           "linear_per_segment",
           # the settings and their defaults live in planning.settings; here too, for callers
           # that reach them through the planner
           "PlannerSettings", "REFINE_STEPS", "REFINE_MODELS", "REFINE_MODEL", "BLENDED_STEPS",
           "LINEAR_STEP"]

#: Seconds a search leaves of the allowed planning time for the selection step (scoring the
#: result and QC, building the trajectory; its cost: benchmarks/bench_deadline.py, docs/history.md).
SELECTION_RESERVE = 1e-3

#: Online refinement of a ``bpnn`` plan (beyond the paper): Gauss-Newton steps on J (paper
#: model) from the best first-round candidate (:func:`~flexarm_planner.physics.kernels.
#: gauss_newton_kernel`), each tried at full, then half length and kept only if it lowers J;
#: REFINE_STEPS steps by default, at REFINE_PER_SEGMENT fast-stepper steps per segment, with
#: Levenberg-Marquardt damping REFINE_DAMPING when no blended steps follow (``refine_model``
#: ``paper``, or ``blended_steps`` 0) and LINEARIZED_REFINE_DAMPING when they do (figures:
#: docs/planning.md; 5 steps at 0.01 since 2026-12-22's second session, 3 at 0.1 before).
#: Undamped, the paper model's steps find deep minima of its J that can ring on the coupled
#: arm; the blended steps that follow pull the plan back and the coupled check
#: (:data:`COUPLED_CHECK_STEP`) catches what they miss, so that they may go further.
REFINE_PER_SEGMENT = 15
REFINE_STRIDE = 3
REFINE_DAMPING = 0.1
LINEARIZED_REFINE_DAMPING = 0.01
#: Damping of the blended steps (and of the coupled guard's rescue steps).
BLENDED_DAMPING = 0.1
#: RK4 step of the coupled check (``Planner(coupled_check=True)``, node parameter
#: ``bpnn_coupled_check``), s: the refined plan and its quintic are run on the coupled model
#: itself, the simulator's dynamics.  The longest step whose ratio plan / QC still tells the
#: development requests' plans that ring more than QC from the others, where longer steps miss
#: some (measured against RK4 at 0.2 ms; figures in docs/history.md, "Bolder paper steps and
#: the coupled check").
COUPLED_CHECK_STEP = 2e-3
#: A plan the check's step puts above this multiple of the quintic's coupled J, but not above
#: it, is run again at half the step.  RK4 at 2 ms damps the arm's stiff mode (529 rad/s: by
#: a factor |R(i w h)|^2 = 0.983 per step, so all but nothing of its energy is left after a
#: second), so a plan whose vibration sits in that mode looks calmer than it is.  At 0.5 the
#: second look lets through no more ringing plans than running every plan at half the step
#: would, for a small share of the plans run again; a higher threshold lets more through
#: (benchmarks/coupled_audit.py; figures in docs/planning.md, "The check's blind spot").
COUPLED_CHECK_DOUBT = 0.5
REFINE_FACTORS = (1.0, 0.5)
#: A refinement whose first step fails at every length (:data:`REFINE_FACTORS`) is retried up
#: to this many times with its damping multiplied by :data:`DAMPING_GROWTH` each time
#: (Levenberg-Marquardt); once a step is kept the damping shrinks back by the same factor per
#: kept step, down to the refinement's own.  Only in the linearised refinement, whose coupled
#: check judges where the retried steps lead.  Measured with ``flexarm evaluate`` on
#: development sets (docs/planning.md, "Stuck starts").
REFINE_RETRIES = 2
DAMPING_GROWTH = 10.0
#: A general model scores its stored exemplars (the PSO database of the paper's slice) only for
#: requests at most this far from them in its normalised inputs: far away (another start, another
#: duration) a transferred correction is no candidate, and scoring it costs time.  The radius
#: takes in the paper-slice goals of the development sets and leaves out nearly every general
#: request (their nearest distances: docs/history.md, "From code comments").
EXEMPLAR_RADIUS = 0.75
LINEAR_STRIDE = 1
#: Longest exact step of the linearised coupled model in the coupled guard
#: (``Planner(coupled_guard=True)``, ``refine_model`` ``paper``): far cheaper per trajectory
#: than the refinement's step, still enough to tell most plans that ring more than their
#: quintic on the coupled arm, about as well as a finer step (measured on development requests
#: against RK4 at 0.5 ms; figures in docs/history.md)
GUARD_STEP = 4e-2
#: Blended Gauss-Newton steps the guard takes from a plan it catches (at most), and the
#: linearised model's step in them and in their check against QC, s (as tuned in 2026-12-21's
#: first session)
GUARD_RESCUE_STEPS = 1
GUARD_RESCUE_STEP = 1e-2


def linear_per_segment(duration: float, segments: int, step: float = LINEAR_STEP) -> int:
    """Exact steps per segment of the linearised model over ``segments`` equal segments of
    ``duration`` s: the fewest whose steps are at most ``step`` s long."""
    return max(1, math.ceil(duration / (segments * step) - 1e-9))


class CandidateSource(str, enum.Enum):
    """Where the kept via-points come from."""

    #: the plain quintic (method ``qc``, or the last fallback of the others)
    QC = "qc"
    #: a PSO search (method ``pso``, or ``bpnn`` outside the model's domain)
    PSO = "pso"
    #: the BPNN's correction
    NETWORK = "network"
    #: the correction of a nearest database request stored in the model
    EXEMPLAR = "exemplar"


@dataclasses.dataclass(frozen=True)
class Candidate:
    """The candidate a plan kept.

    Attributes:
        source: where it comes from.
        scale: factor of its correction (via-points - X0) that was kept, in (0, 1]; 1 for
            QC and the exemplars.
        exemplar: for ``EXEMPLAR``, its rank among the nearest database requests (1 = the
            nearest); None otherwise.
        head: for ``NETWORK``, which of the model's heads (``BpnnModel.heads``; 1 = the
            primary, the one the line search scales); 1 otherwise.

    ``str()`` is the service's ``candidate`` string: ``qc``, ``pso``, ``network``, a scaled
    one ``network x0.75``, another head ``network head 3``, ``exemplar 1``; :meth:`parse`
    reads it back."""

    source: CandidateSource
    scale: float = 1.0
    exemplar: int | None = None
    #: Gauss-Newton refinement steps applied to it online (:data:`REFINE_STEPS`); 0: none
    refined: int = 0
    head: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "source", CandidateSource(self.source))
        if int(self.refined) < 0:
            raise ValueError(f"refined counts steps, >= 0, got {self.refined}")
        if (self.source is CandidateSource.EXEMPLAR) != (self.exemplar is not None):
            raise ValueError("exemplar rank is given for, and only for, source 'exemplar'")
        if self.exemplar is not None and self.exemplar < 1:
            raise ValueError(f"exemplar rank counts from 1, got {self.exemplar}")
        if int(self.head) < 1 or (self.head != 1 and self.source is not CandidateSource.NETWORK):
            raise ValueError(f"head {self.head!r} is not valid for source {self.source.value} "
                             "(heads count from 1, and only the network has several)")
        if not 0.0 < self.scale <= 1.0 or (self.scale != 1.0 and self.source in (
                CandidateSource.QC, CandidateSource.EXEMPLAR)):
            raise ValueError(f"scale {self.scale!r} is not valid for source {self.source.value}")

    def __str__(self) -> str:
        gn = f" +gn{self.refined}" if self.refined else ""
        if self.source is CandidateSource.EXEMPLAR:
            return f"exemplar {self.exemplar}{gn}"
        head = f" head {self.head}" if self.head != 1 else ""
        if self.scale == 1.0:
            return self.source.value + head + gn
        return f"{self.source.value}{head} x{self.scale:g}{gn}"

    @classmethod
    def parse(cls, text: str) -> "Candidate":
        """The inverse of ``str()``; raises ValueError for any other text."""
        base, sep, gn = text.partition(" +gn")
        if sep:
            try:
                refined = int(gn)
                if refined < 1 or str(refined) != gn:
                    raise ValueError(gn)
            except ValueError:
                raise ValueError(f"not a candidate: {text!r}") from None
            return dataclasses.replace(cls.parse(base), refined=refined)
        source, _, rest = text.partition(" ")
        try:
            if source == CandidateSource.EXEMPLAR.value:
                return cls(CandidateSource.EXEMPLAR, exemplar=int(rest))
            words = rest.split(" ") if rest else []
            head = 1
            if words[:1] == ["head"] and len(words) >= 2:
                head = int(words[1])  # (0, 1 and "02" fail the round trip below)
                words = words[2:]
            if len(words) > 1 or (words and not words[0].startswith("x")):
                raise ValueError(rest)
            candidate = cls(CandidateSource(source), scale=float(words[0][1:]) if words else 1.0,
                            head=head)
            if str(candidate) != text:  # one spelling per candidate (e.g. no "x1")
                raise ValueError(text)
            return candidate
        except ValueError:
            raise ValueError(f"not a candidate: {text!r}") from None


QC_CANDIDATE = Candidate(CandidateSource.QC)

#: Factors of the correction scored per round, by source: the first round is the normal
#: answer (for the network a line search towards X0: the correction overshoots on some
#: requests; figures in docs/planning.md), a later one a fallback with a warning.
ROUNDS = {CandidateSource.NETWORK: ((1.0, 0.75, 0.5), (0.25,)),
          CandidateSource.PSO: ((1.0,), (0.5, 0.25))}
#: The network's rounds when the model has several heads: its heads are the first round's
#: candidates, unscaled: the line search of the primary head bought no suppression on general
#: development requests and let one more plan ring more than QC, for two more candidates
#: (figures in docs/history.md, "Several heads").
HEAD_ROUNDS = ((1.0,), (0.25,))


@dataclasses.dataclass
class PlanResult:
    """A planned trajectory and its predicted vibration (paper model, at the planner's ``dt``).

    Attributes:
        trajectory: the plan.
        objective: J (eq. 53) of the plan; objective_qc: J of the QC quintic.
        method: the request's method (one of qc, pso, bpnn), whatever answered it.
        planning_time: wall-clock time of candidate generation and selection, s.
        warnings: non-fatal issues, one sentence each (every fallback has one).
        candidate: which candidate was kept.
        fallback: True when the answer is not the method's own first-round result: ``bpnn``
            outside the model's domain (a seeded PSO answered), a correction scaled down
            after failing, or the QC trajectory replacing a plan worse than QC.
        allowed_planning_time: the request's limit, s (None: none).
        deadline_reached: the limit stopped a search before its end (its best so far was
            kept; a warning says where it stopped).
        negligible_vibration: QC's vibration was negligible, so QC answered at once and no
            search ran (not a fallback; ``note`` says so).
        note: an informational sentence about how the request was answered ("" if none).
    """

    trajectory: Trajectory
    objective: float
    objective_qc: float
    method: str
    planning_time: float
    warnings: list[str]
    candidate: Candidate = QC_CANDIDATE
    fallback: bool = False
    allowed_planning_time: float | None = None
    deadline_reached: bool = False
    negligible_vibration: bool = False
    note: str = ""

    @property
    def suppression(self) -> float:
        """1 - J / J_qc (:func:`flexarm_planner.physics.cost.suppression`; NaN without motion)."""
        return suppression(self.objective, self.objective_qc)

    def to_dict(self) -> dict:
        """The trajectory JSON plus objective, objective_qc, method, planning_time, warnings,
        candidate (its string), fallback, allowed_planning_time (null: no limit),
        deadline_reached and negligible_vibration (the service's fields; the note is in the
        service's message)."""
        d = self.trajectory.to_dict()
        d.update(objective=self.objective, objective_qc=self.objective_qc, method=self.method,
                 planning_time=self.planning_time, warnings=list(self.warnings),
                 candidate=str(self.candidate), fallback=bool(self.fallback),
                 allowed_planning_time=self.allowed_planning_time,
                 deadline_reached=bool(self.deadline_reached),
                 negligible_vibration=bool(self.negligible_vibration))
        return d


@dataclasses.dataclass(frozen=True)
class Proposal:
    """What a method's candidate generation hands to the selection step.

    via: the proposed via-points (N, n, 3); source: PSO or NETWORK (picks :data:`ROUNDS`);
    exemplars: further candidates of the first round (E, N, n, 3); fallback: the generation
    itself was a fallback; warnings: its warnings; label: what the warnings call the plan;
    deadline_reached: the allowed planning time stopped its search; heads: the network's
    other heads (heads - 1, N, n, 3), scored in the first round as they are (None: none)."""

    via: np.ndarray
    source: CandidateSource
    exemplars: np.ndarray
    fallback: bool
    warnings: tuple[str, ...]
    label: str
    deadline_reached: bool = False
    heads: np.ndarray | None = None


@functools.lru_cache(maxsize=64)
def _duration_constants(duration: float, n_via: int, dt: float
                        ) -> tuple[np.ndarray, float, int, np.ndarray]:
    """Knot times (N+2,), objective step h and step count, and the joint-limit check's local
    sample times (LIMIT_CHECK_SAMPLES,) of a plan of ``duration`` s: the same values as
    ``via_point_times``, ``batch_arguments`` and ``limit_violation`` use."""
    times = np.ascontiguousarray(via_point_times(0.0, duration, n_via))
    steps = n_steps(times[-1] - times[0], dt)
    tau = limit_check_times(duration, n_via + 1)
    for a in (times, tau):
        a.setflags(write=False)
    return times, (times[-1] - times[0]) / steps, steps, tau


class Planner:
    """Plans trajectories for one arm.

    Args:
        arm: the arm the plans are for.
        model: a BpnnModel, a path to a model file, or None (then ``bpnn`` requests are refused).
            A model for another arm raises ModelFileError.
        settings: every setting, one :class:`~flexarm_planner.planning.settings.
            PlannerSettings` (default: its defaults, the shipped node's).
        **changes: settings to change from ``settings`` by name (``Planner(arm, model,
            refine=3)``), checked as ``PlannerSettings`` checks them.

    The settings in force are :attr:`settings`; the attributes ``pso``, ``refine``,
    ``blended_steps``, ``coupled_guard``, ``coupled_check``, ... are its values as this planner
    applies them (a refinement's knobs are off under the other refinement).

    Raises ValueError for invalid settings (PlannerSettings), TypeError for an unknown one, and
    ModelFileError for a model that cannot be used (missing, corrupt, or for another arm).
    """

    def __init__(self, arm: ArmParameters, model: BpnnModel | str | Path | None = None,
                 settings: PlannerSettings | None = None, **changes):
        settings = settings if settings is not None else PlannerSettings()
        if changes:
            settings = settings.replace(**changes)
        self.settings = settings
        self.refine_model = settings.refine_model
        self.coupled_guard = settings.active_coupled_guard
        self.refine = settings.refine
        self.blended_steps = settings.active_blended_steps
        self.coupled_check = settings.active_coupled_check
        self.linear_step = settings.linear_step
        self.resolution_duration = settings.resolution_duration
        self.negligible_vibration = settings.negligible_vibration
        self.arm = arm
        self.exemplars = settings.exemplars
        if isinstance(model, (str, Path)):
            model = BpnnModel.load(model, arm)
        elif model is not None:
            model.check_arm(arm)
        self.model = model
        self.pso = settings.pso
        self.fallback_pso = settings.fallback_pso
        self.dt = settings.dt
        #: kg this planner's arm carries besides the arm file's payload (:meth:`for_payload`)
        self.extra_payload = 0.0
        self._payload_planners: dict[float, Planner] = {}

    def _score(self, req: PlanRequest, via_sets: np.ndarray, with_qc: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """J (paper model) of QC (entry 0, via X0) and of each via-point set (C, N, n, 3);
        whether each set stays inside the joint limits, (C,); and the knots (C+1, N+2, n, 3)
        and quintic coefficients (C+1, N+1, n, 6) of the C+1 trajectories.  ``with_qc=False``:
        the sets alone (C >= 1), every array with C entries (the refinement knows QC's J).

        One compiled call (:func:`~flexarm_planner.physics.kernels.score_kernel`) doing what ``via_point_coefficients``,
        ``objective_batch`` and ``limit_violation`` do, bit for bit: an online plan is a
        handful of such small steps, and right after other work (a simulation) every
        separate numpy call costs several times its warm time."""
        sets = np.ascontiguousarray(via_sets, dtype=float)
        x0, sets = (req.x0, sets) if with_qc else (np.ascontiguousarray(sets[0]), sets[1:])
        times, h, steps, tau = _duration_constants(req.duration, x0.shape[0], self._dt(req))
        C, (N, n) = len(sets), x0.shape[:2]
        J, excursion = np.empty(C + 1), np.empty(C + 1)
        knots, coeffs = np.empty((C + 1, N + 2, n, 3)), np.empty((C + 1, N + 1, n, 6))
        score_kernel(req.start, req.goal, x0, sets, times, h, steps, tau, self.arm.arrays(), J,
                     excursion, knots, coeffs)
        inside = excursion == 0.0
        return J, inside[1:] if with_qc else inside, knots, coeffs

    def _first_within_limits(self, ok: np.ndarray, rank: np.ndarray, times: np.ndarray,
                             coeffs: np.ndarray) -> int | None:
        """The index of the lowest ``rank`` (C,) among the candidates ``ok`` (C,) whose
        trajectory (coeffs[i]) keeps the motor limits
        (:func:`~flexarm_planner.physics.limits.limit_ratio` <= 1), checked one by one in rank
        order, ties by index (the dense check costs about as much as scoring: only the best
        candidates that keep the joint limits are checked); None if none does."""
        for i in np.flatnonzero(ok)[np.argsort(rank[ok], kind="stable")]:
            if limit_ratio(self.arm, times, coeffs[i:i + 1])[0] <= 1.0:
                return int(i)
        return None

    def warm_up(self, methods: Sequence[str] = ("qc", "pso", "bpnn")) -> None:
        """Load (or compile) the kernels that plans of ``methods`` use, so that the first real
        request, and its allowed planning time, does not pay for it (loading is slow in a fresh
        process: docs/physics.md): the same paths planned once each by a copy of this planner
        with a tiny search (2 particles, 1 iteration, 1 polish step), with and without an
        allowance, a negligible request, and ``bpnn`` in and outside the model's domain.  (A
        kernel is loaded per argument type: the request's arrays are read-only, so planning
        through :meth:`plan` is what warms them.)"""
        tiny = Planner(self.arm, model=self.model, settings=self.settings,
                       pso=dataclasses.replace(self.pso, particles=2, iterations=1,
                                               polish_iterations=1),
                       fallback_pso=dataclasses.replace(self.fallback_pso, particles=2,
                                                        iterations=1, polish_iterations=1))
        z = np.zeros(self.arm.n)
        g = np.full(self.arm.n, 0.1)
        tiny.plan(z, g, 1.0, "qc")
        searched = [m for m in methods if m == "pso" or (m == "bpnn" and self.model is not None)]
        for m in searched:
            for allowed in (None, 60.0):
                tiny.plan(z, g, 1.0, m, allowed_planning_time=allowed)
            tiny.plan(z, z, 1.0, m)  # negligible: QC at once
        if "bpnn" in searched:  # outside the domain of any model: the start moves
            moving = np.zeros((self.arm.n, 3))
            moving[:, 1] = 0.1
            tiny.plan(moving, -g, 1.0, "bpnn", allowed_planning_time=60.0)
            if self.coupled_guard and self.refine:
                # the guard's rescue takes the linearised refinement's steps
                Planner(self.arm, model=self.model, settings=self.settings,
                        refine_model="linearized").plan(z, g, 1.0, "bpnn")

    #: planners kept per request payload (:meth:`for_payload`), the least recently made dropped
    PAYLOAD_PLANNERS = 8

    def for_payload(self, payload: float) -> "Planner":
        """This planner (same settings and model) for the arm carrying ``payload`` kg at its tip
        besides the arm file's payload: the physics, the quintic, the motor limits, PSO, the
        refinement and the coupled check all see that arm.  ``payload`` 0 is this planner.  The
        model was trained for the arm without it: a ``bpnn`` request whose payload is outside
        the model's :attr:`~flexarm_planner.planning.bpnn.BpnnModel.payload_range` is outside
        its domain (the short PSO seeded by the network answers, with a warning).  Kept per
        payload (the last :data:`PAYLOAD_PLANNERS`).  Raises PlanningRequestError for a
        negative or non-finite payload."""
        p = check_payload(payload)
        if p == self.extra_payload:
            return self
        if self.extra_payload != 0.0:
            raise ValueError(f"this planner's arm carries {self.extra_payload:g} kg: ask the "
                             f"planner of the arm file's arm for {p:g} kg")
        clone = self._payload_planners.pop(p, None)
        if clone is None:
            clone = copy.copy(self)
            clone.arm = dataclasses.replace(self.arm, payload=self.arm.payload + p)
            clone.extra_payload = p
            clone._payload_planners = {}
            if len(self._payload_planners) >= self.PAYLOAD_PLANNERS:
                self._payload_planners.pop(next(iter(self._payload_planners)))
        self._payload_planners[p] = clone
        return clone

    def _dt(self, req: PlanRequest) -> float:
        """The step at which this planner scores ``req``'s trajectories."""
        return objective_step(req.duration, self.dt, self.resolution_duration)

    def request(self, start, goal, duration: float = 1.0, method: str = "bpnn", seed: int = 0,
                joint_names: Sequence[str] | None = None,
                allowed_planning_time: float | None = None,
                payload: float | None = None) -> PlanRequest:
        """The checked request (:func:`validate_request`) for the arm carrying ``payload`` kg
        at its tip besides the arm file's (None: this planner's :attr:`extra_payload`; the arm
        of :meth:`for_payload`), with the via-point count this planner uses for ``method``.
        Raises PlanningRequestError, or NoModelError (a PlanningRequestError with its own
        code) for ``bpnn`` without a model."""
        planner = self if payload is None else self._carrying(payload)
        n_via = self.model.n_via if method == "bpnn" and self.model is not None else self.pso.n_via
        req = validate_request(planner.arm, start, goal, duration, method, joint_names,
                               seed=seed, n_via=n_via, allowed_planning_time=allowed_planning_time,
                               payload=planner.extra_payload)
        if req.method == "bpnn" and self.model is None:
            raise NoModelError("method 'bpnn' needs a trained model; none is loaded "
                               "(train one with `flexarm train`)")
        return req

    def plan(self, start, goal, duration: float = 1.0, method: str = "bpnn", seed: int = 0,
             joint_names: Sequence[str] | None = None,
             allowed_planning_time: float | None = None,
             payload: float | None = None) -> PlanResult:
        """Plan from ``start`` to ``goal``: (n,) positions at rest or (n, 3) states;
        ``duration`` s; ``allowed_planning_time`` s (None: no limit), counted from this call;
        ``payload`` kg at the tip besides the arm file's (None: this planner's, 0 for one made
        from an arm file; :meth:`for_payload`).  :meth:`request` then :meth:`plan_request`;
        raises as they do."""
        t0 = time.perf_counter()
        req = self.request(start, goal, duration, method, seed, joint_names,
                           allowed_planning_time, payload)
        return self._carrying(req.payload)._plan(req, t0)

    def plan_request(self, req: PlanRequest) -> PlanResult:
        """Plan a request made by :meth:`request` (of this planner: its via-point count), for
        the arm carrying its payload; its allowed planning time counts from this call."""
        return self._carrying(req.payload)._plan(req, time.perf_counter())

    def _carrying(self, payload: float) -> "Planner":
        """This planner, or the one of :meth:`for_payload` for ``payload`` kg."""
        return self if payload == self.extra_payload else self.for_payload(payload)

    def _plan(self, req: PlanRequest, t0: float) -> PlanResult:
        if req.method == "qc":
            J_qc = float(self._score(req, req.x0[None][:0])[0][0])
            return self._qc_result(req, J_qc, t0, [])
        deadline = (None if req.allowed_planning_time is None
                    else t0 + req.allowed_planning_time - SELECTION_RESERVE)
        # the domain check first: it decides whether a bpnn request starts a search
        reasons = self._domain_reasons(req)
        if req.method == "pso" or reasons:  # a search would start: not for a negligible QC
            J_qc = float(self._score(req, req.x0[None][:0])[0][0])
            if self._is_negligible(req, J_qc):
                return self._negligible_result(req, J_qc, t0)
        proposal = (self._pso_candidates(req, deadline) if req.method == "pso"
                    else self._bpnn_candidates(req, reasons, deadline))
        return self._select(req, proposal, t0)

    def _domain_reasons(self, req: PlanRequest) -> list[str]:
        """Why a ``bpnn`` request is outside the model's domain ([] inside it, and for other
        methods)."""
        if req.method != "bpnn":
            return []
        return self.model.domain_violations(req.start, req.goal, req.duration,
                                            payload=req.payload)

    def searches(self, req: PlanRequest) -> bool:
        """Whether planning ``req`` (from :meth:`request`) starts a PSO search: ``pso``, or
        ``bpnn`` outside the model's domain (the seeded short search).  What a caller planning
        once warms up for (:meth:`warm_up`): a search's polish imports scipy.optimize."""
        return req.method == "pso" or bool(self._domain_reasons(req))

    # ------------------------------------------------------------------ negligible vibration
    def _is_negligible(self, req: PlanRequest, J_qc: float) -> bool:
        """QC's vibration is negligible: J_qc / motion_energy <= negligible_vibration."""
        energy = motion_energy(self.arm.stiffness, req.start, req.goal, req.x0)
        return relative_vibration(J_qc, energy) <= self.negligible_vibration

    def _negligible_result(self, req: PlanRequest, J_qc: float, t0: float) -> PlanResult:
        if J_qc <= 0.0:
            note = ("the request does not make the arm vibrate (J_qc = 0): answered with the "
                    "quintic (qc) at once, no search")
        else:
            ratio = relative_vibration(
                J_qc, motion_energy(self.arm.stiffness, req.start, req.goal, req.x0))
            note = (f"the quintic's vibration is negligible (J_qc = {J_qc:.3g}, {ratio:.2g} of "
                    f"the motion's spring energy, at most {self.negligible_vibration:g}): "
                    "answered with the quintic (qc) at once, no search")
        return self._qc_result(req, J_qc, t0, [], negligible=True, note=note)

    def _qc_result(self, req: PlanRequest, J_qc: float, t0: float, warnings: list[str], *,
                   fallback: bool = False, negligible: bool = False, note: str = "",
                   deadline_reached: bool = False) -> PlanResult:
        return PlanResult(qc_trajectory(req.start, req.goal, req.duration, req.joint_names),
                          J_qc, J_qc, req.method, time.perf_counter() - t0, warnings,
                          QC_CANDIDATE, fallback=fallback,
                          allowed_planning_time=req.allowed_planning_time,
                          deadline_reached=deadline_reached, negligible_vibration=negligible,
                          note=note)

    # ------------------------------------------------------------------ candidates per method
    def _pso_candidates(self, req: PlanRequest, deadline: float | None) -> Proposal:
        res = pso_search(self.arm, req.start, req.goal, req.duration, self.pso, seed=req.seed,
                         deadline=deadline)
        warnings = (_cut_warning(res, self.pso, req, "PSO search"),) if res.deadline_reached else ()
        return Proposal(res.via_points, CandidateSource.PSO, req.x0[None][:0], False, warnings,
                        "pso", res.deadline_reached)

    def _bpnn_candidates(self, req: PlanRequest, reasons: list[str],
                         deadline: float | None) -> Proposal:
        """The network's proposal; outside the model's domain (``reasons``, from
        ``domain_violations``) the seeded short PSO's."""
        if reasons:
            via = self.model.predict_via_points(req.features, req.x0, req.scale)
            res = pso_search(self.arm, req.start, req.goal, req.duration, self.fallback_pso,
                             seed=req.seed, initial=via, deadline=deadline)
            warnings = ("request outside the model's training domain (" + "; ".join(reasons)
                        + "): answered with a short PSO search seeded by the network "
                        f"({self.fallback_pso.particles} particles x "
                        f"{self.fallback_pso.iterations} iterations)",)
            if res.deadline_reached:
                warnings += (_cut_warning(res, self.fallback_pso, req, "short PSO search"),)
            return Proposal(res.via_points, CandidateSource.PSO, req.x0[None][:0], True,
                            warnings, "bpnn (PSO fallback)", res.deadline_reached)
        # a general model's exemplars (the paper's slice) only where they are near the request
        radius = EXEMPLAR_RADIUS if self.model.inputs == "general" else None
        heads, exemplars = self.model.proposals(req.features, req.x0, req.scale,
                                                self.exemplars, radius)
        return Proposal(heads[0], CandidateSource.NETWORK, exemplars, False, (), "bpnn",
                        heads=heads[1:])

    # ------------------------------------------------------------------ refinement
    def _linear_J(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray,
                  step: float) -> np.ndarray:
        """J of the linearised coupled model (exact steps of at most ``step`` s) of
        trajectories coeffs (B, K, n, 6) over ``times``, (B,)."""
        steps = linear_per_segment(req.duration, coeffs.shape[1], step) * coeffs.shape[1]
        J = np.empty(len(coeffs))
        linear_objective_kernel(times, np.ascontiguousarray(coeffs), req.duration / steps, steps,
                                self.arm.arrays(), J)
        return J

    def _blended_gain(self, req: PlanRequest, times: np.ndarray, J: float, inside: bool,
                      coeffs: np.ndarray, w: float, J_qc: float, Jl_qc: float, cost_best: float,
                      step: float) -> tuple[float, float] | None:
        """(blended cost, J of the linearised model at exact steps of at most ``step`` s) of one
        candidate of a blended step (coeffs (1, K, n, 6), paper-model J ``J``) that keeps the
        joint limits (``inside``), is no worse than QC under the paper model, lowers the blended
        cost below ``cost_best`` and keeps the motor limits; None if it does not.  The
        linearised J is computed only for a candidate that gets that far (it costs as much as
        the rest of the step).  Whether it is also no worse than QC under the linearised model
        is the caller's check (a step may pass through a point that rings more than QC on the
        way to one that does not)."""
        if not (inside and J <= J_qc):
            return None
        Jl = self._linear_J(req, times, coeffs, step)
        cost = float(blended_cost(w, np.array([J]), J_qc, Jl, Jl_qc, np.zeros(1), 0.0, 1)[0])
        if cost < cost_best and limit_ratio(self.arm, times, coeffs)[0] <= 1.0:
            return cost, float(Jl[0])
        return None

    @staticmethod
    def _nearly_out_of_time(req: PlanRequest, t0: float) -> bool:
        """Whether the allowed planning time of ``req`` (planning began at ``t0``,
        perf_counter s) would run out before another refinement step or coupled check and the
        selection: less than 2 x :data:`SELECTION_RESERVE` left.  False without a limit."""
        return (req.allowed_planning_time is not None and time.perf_counter() - t0
                > req.allowed_planning_time - 2 * SELECTION_RESERVE)

    def _refine(self, req: PlanRequest, best: tuple, t0: float, J_qc: float,
                coeffs_qc: np.ndarray) -> tuple[tuple | None, str]:
        """The paper model's ``refine`` steps (:meth:`_refine_steps`), then ``blended_steps``
        steps on the blended cost from their result (none unless ``refine_model`` is
        ``linearized``): the visited point of least blended cost that the linearised coupled
        model puts no worse than QC, else the last one.  With ``coupled_check`` the answer is
        then checked against QC under the coupled model itself (:meth:`_coupled_ratios`); if
        it rings more, the visited points before it are, from the last back to ``best`` itself
        (X0 excepted), and the first that does not answers; if none, None (QC).  The check is
        skipped when the answer is X0 itself (no step kept from the quintic), and when the
        allowed planning time would run out (as the steps stop then).  Returns (plan or None,
        note: "" unless the check replaced the plan)."""
        path = [best]
        best = self._refine_steps(req, best, t0, J_qc, coeffs_qc, linear=False, path=path)[0]
        if self.blended_steps:
            last, certified = self._refine_steps(req, best, t0, J_qc, coeffs_qc, linear=True,
                                                 steps=self.blended_steps, path=path)
            if last is not None:
                best = last if certified is None else certified
        # X0 itself, no step kept: the quintic cannot ring more than itself
        if (not self.coupled_check or best[1] == QC_CANDIDATE
                or self._nearly_out_of_time(req, t0)):
            return best, ""
        times = _duration_constants(req.duration, req.x0.shape[0], self._dt(req))[0]
        ratios, steps = self._coupled_ratios(times, coeffs_qc, best[3][None])
        if ratios[0] <= 1.0:
            return best, ""
        why = _ringing_note(best[1], float(ratios[0]), float(steps[0]))
        # the steps before it, last first; not X0 (the refinement started from QC): QC answers
        earlier = [p for p in path[::-1]
                   if p[1].refined < best[1].refined and p[1] != QC_CANDIDATE]
        if earlier:
            ratios, steps = self._coupled_ratios(times, coeffs_qc,
                                                 np.stack([p[3] for p in earlier]))
            for p, r, h in zip(earlier, ratios, steps):
                if r <= 1.0:
                    return p, (f"{why}: answered with the {p[1]} plan ({r:.3f} x at "
                               f"{1e3 * h:g} ms)")
        return None, f"{why}, and so do the steps before it: answered with the quintic (qc)"

    def _rings_more(self, req: PlanRequest, t0: float, times: np.ndarray,
                    coeffs_qc: np.ndarray, coeffs: np.ndarray) -> tuple[float, float] | None:
        """(ratio, step s) where the coupled check (on: ``coupled_check`` with refinement
        steps, and the allowed planning time not nearly out) finds that the plan coeffs (K, n,
        6) rings more than the quintic coeffs_qc (:meth:`_coupled_ratios`), else None: for a
        candidate of the selection's later rounds, which no refinement step, and so no check of
        :meth:`_refine`, has looked at."""
        if (not (self.coupled_check and (self.refine or self.blended_steps))
                or self._nearly_out_of_time(req, t0)):
            return None
        ratios, steps = self._coupled_ratios(times, coeffs_qc, coeffs[None])
        return (float(ratios[0]), float(steps[0])) if ratios[0] > 1.0 else None

    def _coupled_ratios(self, times: np.ndarray, coeffs_qc: np.ndarray, coeffs: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """J of the coupled model of each trajectory coeffs (B, K, n, 6) over ``times`` as a
        multiple of the quintic's (coeffs_qc (K, n, 6)), (B,): RK4 at :data:`COUPLED_CHECK_STEP`,
        and where that puts a plan above :data:`COUPLED_CHECK_DOUBT` x the quintic but not above
        it (that step damps the arm's stiff mode away), again at half the step; and the step each
        ratio was taken at, s (B,)."""
        J = coupled_objective_batch(self.arm, times, np.concatenate([coeffs_qc[None], coeffs]),
                                    COUPLED_CHECK_STEP)
        ratios = J[1:] / J[0]
        steps = np.full(len(ratios), COUPLED_CHECK_STEP)
        doubt = (ratios > COUPLED_CHECK_DOUBT) & (ratios <= 1.0)
        if doubt.any():
            J = coupled_objective_batch(self.arm, times,
                                        np.concatenate([coeffs_qc[None], coeffs[doubt]]),
                                        COUPLED_CHECK_STEP / 2)
            ratios[doubt] = J[1:] / J[0]
            steps[doubt] = COUPLED_CHECK_STEP / 2
        return ratios, steps

    def _refine_steps(self, req: PlanRequest, best: tuple, t0: float, J_qc: float,
                      coeffs_qc: np.ndarray, linear: bool, steps: int | None = None,
                      linear_step: float | None = None, path: list | None = None
                      ) -> tuple[tuple | None, tuple | None]:
        """Up to ``steps`` (None: ``refine``) Gauss-Newton steps from ``best`` = (J, candidate,
        knots, coeffs, via (N, n, 3)), on the paper model or (``linear``) on the blended cost
        with the linearised model at exact steps of at most ``linear_step`` s (None:
        ``self.linear_step``); a step is kept only if one of its lengths
        (:data:`REFINE_FACTORS`) keeps the joint and motor limits and lowers J (``linear``:
        lowers the blended cost and stays no worse than QC under the paper model,
        :meth:`_blended_gain`), so the plan never gets worse.  Stops early when a step does
        not help, or when the allowed planning time would run out.  Every kept point is
        appended to ``path``.

        Returns (the last point, the point of least blended cost no worse than QC under the
        linearised model: ``linear`` only, else None; None if no visited point is).  ``linear``
        with J_qc or the linearised QC J 0 (nothing to blend): (None, None) and no step."""
        J_best, label, knots_b, coeffs_b, via = best
        times = _duration_constants(req.duration, req.x0.shape[0], self._dt(req))[0]
        step = np.empty_like(via)
        start = np.ascontiguousarray(req.start)
        goal = np.ascontiguousarray(req.goal)
        first = best[1].refined  # steps already taken (the paper model's, before the blended)
        h_lin = self.linear_step if linear_step is None else linear_step
        # an unjudged start (the allowed planning time ran out first) stands, unchecked
        certified = best if linear else None
        if linear:  # QC's linearised J (its blended cost is 1 by definition)
            if not J_qc > 0.0:
                return None, None
            w = self.pso.paper_weight
            Jl_qc = float(self._linear_J(req, times, coeffs_qc[None], h_lin)[0])
            if not Jl_qc > 0.0:
                return None, None
            Jl_seed = np.empty(1)  # the start's, from the first step's own run of the model
        damping = (BLENDED_DAMPING if linear else
                   LINEARIZED_REFINE_DAMPING if self.blended_steps else REFINE_DAMPING)
        # Levenberg-Marquardt: a start whose first step fails at every length is retried with
        # the damping grown (a shorter, steeper-descent step), as a proposal whose full step
        # leaves the joint or motor limits or overshoots would otherwise not move at all.  Only
        # in the linearised refinement, whose coupled check judges where they lead: the
        # coupled guard's coarse linearisation lets some through (test_coupled_guard.py, TO_QC)
        retry_budget = REFINE_RETRIES if self.refine_model == "linearized" else 0
        lam, retries, k, budget = damping, 0, 0, self.refine if steps is None else steps
        while k < budget:
            if self._nearly_out_of_time(req, t0):
                break
            if linear:
                blended_gauss_newton_kernel(start, goal, np.ascontiguousarray(via),
                                            float(req.duration), REFINE_PER_SEGMENT,
                                            self.arm.arrays(), lam, REFINE_STRIDE, w,
                                            J_qc,
                                            linear_per_segment(req.duration, len(via) + 1, h_lin),
                                            LINEAR_STRIDE, Jl_qc, step, Jl_seed)
                if k == 0 and retries == 0:  # the blended cost of the start
                    if not np.isfinite(Jl_seed[0]):
                        Jl_seed = self._linear_J(req, times, coeffs_b[None], h_lin)
                    cost_best = float(blended_cost(w, np.array([J_best]), J_qc, Jl_seed, Jl_qc,
                                                   np.zeros(1), 0.0, 1)[0])
                    if not Jl_seed[0] <= Jl_qc:
                        certified = None
            else:
                gauss_newton_kernel(start, goal, np.ascontiguousarray(via), float(req.duration),
                                    REFINE_PER_SEGMENT, self.arm.arrays(), lam,
                                    REFINE_STRIDE, step)
            if not np.all(np.isfinite(step)):
                break
            i = None  # one length at a time, the full step first: most steps need only it
            for f in REFINE_FACTORS:
                cands = (via + f * step)[None]
                Js, inside, knots, coeffs = self._score(req, cands, with_qc=False)
                if linear:
                    gain = self._blended_gain(req, times, float(Js[0]), bool(inside[0]), coeffs,
                                              w, J_qc, Jl_qc, cost_best, h_lin)
                    i = None if gain is None else 0
                else:
                    i = self._first_within_limits(inside & (Js < J_best), Js, times, coeffs)
                if i is not None:
                    break
            if i is None:
                if k == 0 and retries < retry_budget:
                    lam, retries = lam * DAMPING_GROWTH, retries + 1
                    continue
                break
            via = cands[i]
            J_best, knots_b, coeffs_b = float(Js[i]), knots[i], coeffs[i]
            label = dataclasses.replace(label, refined=first + k + 1)
            k += 1
            lam = max(damping, lam / DAMPING_GROWTH)
            if linear:
                cost_best, Jl_i = gain
                if Jl_i <= Jl_qc:
                    certified = (J_best, label, knots_b, coeffs_b, via)
            if path is not None:
                path.append((J_best, label, knots_b, coeffs_b, via))
        return (J_best, label, knots_b, coeffs_b, via), certified

    def _coupled_guard(self, req: PlanRequest, times: np.ndarray, best: tuple,
                       unrefined: tuple | None, t0: float, J_qc: float, coeffs_qc: np.ndarray
                       ) -> tuple[tuple | None, str]:
        """The plan ``best`` unless the linearised coupled model (exact steps of at most
        :data:`GUARD_STEP`) predicts that it rings more than the quintic on the coupled arm.
        Then, in this order: ``best`` refined by up to :data:`GUARD_RESCUE_STEPS` Gauss-Newton
        steps on the blended cost (as ``refine_model`` ``linearized`` takes them, each kept
        only if no worse than QC under the linearised model at :data:`GUARD_RESCUE_STEP`); its
        ``unrefined`` first-round candidate if that one does not ring more than QC; else None
        (QC).  Returns (plan or None, note: "" when ``best`` stands)."""
        label = best[1]
        Jl_qc, Jl = self._linear_J(req, times, np.stack([coeffs_qc, best[3]]), GUARD_STEP)
        if not Jl > Jl_qc:  # (also when the model is not finite: nothing to judge by)
            return best, ""
        why = (f"the coupled guard: the linearised coupled model predicts that the {label} plan "
               f"rings more than the quintic on the arm (J {Jl / Jl_qc:.3f} x the quintic's)")
        if self.refine:
            rescued = self._refine_steps(req, best, t0, J_qc, coeffs_qc, linear=True,
                                         steps=GUARD_RESCUE_STEPS,
                                         linear_step=GUARD_RESCUE_STEP)[1]
            taken = 0 if rescued is None else rescued[1].refined - label.refined
            if taken:
                return rescued, (f"{why}: refined on the blended cost with the linearised model "
                                 f"instead ({taken} step{'s' if taken > 1 else ''})")
        if (unrefined is not None and unrefined[1].source is not CandidateSource.QC
                and label.refined):
            Jl_u = self._linear_J(req, times, unrefined[3][None], GUARD_STEP)[0]
            if Jl_u <= Jl_qc:
                return unrefined, (f"{why}: answered with the unrefined {unrefined[1]} plan "
                                   f"({Jl_u / Jl_qc:.3f} x)")
        return None, f"{why}: answered with the quintic (qc)"

    # ------------------------------------------------------------------ selection
    def _select(self, req: PlanRequest, proposal: Proposal, t0: float) -> PlanResult:
        """Keep the best feasible candidate no worse than QC, round by round (:data:`ROUNDS`);
        the QC trajectory if none qualifies."""
        warnings = list(proposal.warnings)
        x0 = req.x0
        via = proposal.via.copy()
        clipped = (via[..., 0] < self.arm.lower) | (via[..., 0] > self.arm.upper)
        if clipped.any():
            via[..., 0] = np.clip(via[..., 0], self.arm.lower, self.arm.upper)
            warnings.append("via-point positions clipped to the joint limits")
        # the first round also scores the other heads and the exemplars, as they are
        heads = x0[None][:0] if proposal.heads is None else proposal.heads
        extra = np.concatenate([heads, proposal.exemplars])
        times = _duration_constants(req.duration, x0.shape[0], self._dt(req))[0]
        rounds = HEAD_ROUNDS if len(heads) else ROUNDS[proposal.source]
        for r, factors in enumerate(rounds):
            cands = np.concatenate([np.stack([x0 + f * (via - x0) for f in factors]),
                                    extra if r == 0 else extra[:0]])
            labels = [Candidate(proposal.source, scale=f) for f in factors]
            if r == 0:
                labels += [Candidate(CandidateSource.NETWORK, head=k + 2)
                           for k in range(len(heads))]
            labels += [Candidate(CandidateSource.EXEMPLAR, exemplar=k + 1)
                       for k in range(len(cands) - len(labels))]
            Js, feasible, knots, coeffs = self._score(req, cands)
            J_qc = float(Js[0])
            if (r == 0 and proposal.source is CandidateSource.NETWORK
                    and self._is_negligible(req, J_qc)):  # (a search checked before it began)
                return self._negligible_result(req, J_qc, t0)
            ok = feasible & (Js[1:] <= J_qc)
            i = self._first_within_limits(ok, Js[1:], times, coeffs[1:])
            refine = (r == 0 and proposal.source is CandidateSource.NETWORK
                      and (self.refine or self.blended_steps))
            rings = (self._rings_more(req, t0, times, coeffs[0], coeffs[1 + i])
                     if i is not None and r > 0 and proposal.source is CandidateSource.NETWORK
                     else None)
            if rings is not None:  # a scaled correction is never refined: judged as it is
                note = _ringing_note(labels[i], *rings, " (the network's correction scaled down)")
                warnings.append(f"{proposal.label} plan was worse than the quintic or left the "
                                "joint or motor limits, and its correction scaled down rings "
                                "more than the quintic on the coupled model: answered with the "
                                "QC trajectory")
                return self._qc_result(req, J_qc, t0, warnings, fallback=True, note=note,
                                       deadline_reached=proposal.deadline_reached)
            if i is not None:
                if r > 0:
                    warnings.append(f"{proposal.label} plan was worse than the quintic or left "
                                    f"the joint or motor limits: its via-point correction was "
                                    f"scaled by {factors[i]:g}")
                best = (float(Js[1 + i]), labels[i], knots[1 + i], coeffs[1 + i], cands[i])
            elif refine:  # no first-round candidate beats QC: refine from X0 (the quintic) itself
                best = (J_qc, QC_CANDIDATE, knots[0], coeffs[0], x0.copy())
            else:
                continue
            note = ""
            if refine:
                unrefined = best
                best, note = self._refine(req, best, t0, J_qc, coeffs[0])
                if best is None:
                    return self._qc_result(req, J_qc, t0, warnings, note=note)
            J_best, label, knots_b, coeffs_b, _ = best
            if i is None and not label.refined:  # the refinement did not beat QC either
                continue
            if r == 0 and proposal.source is CandidateSource.NETWORK and self.coupled_guard:
                best, note = self._coupled_guard(req, times, best,
                                                 unrefined if refine else None, t0, J_qc,
                                                 coeffs[0])
                if best is None:
                    return self._qc_result(req, J_qc, t0, warnings, note=note)
                J_best, label, knots_b, coeffs_b, _ = best
            # the scored trajectory itself (what via_point_trajectory would build, tested)
            traj = Trajectory.from_coefficients(times, knots_b, coeffs_b, req.joint_names)
            return PlanResult(traj, J_best, J_qc, req.method, time.perf_counter() - t0,
                              warnings, label, fallback=proposal.fallback or r > 0,
                              allowed_planning_time=req.allowed_planning_time,
                              deadline_reached=proposal.deadline_reached, note=note)
        warnings.append(f"{proposal.label} plan was worse than the quintic (QC) or left the joint "
                        "or motor limits, also with its correction scaled down: answered with the "
                        "QC trajectory")
        return self._qc_result(req, J_qc, t0, warnings, fallback=True,
                               deadline_reached=proposal.deadline_reached)


def _ringing_note(candidate: Candidate, ratio: float, step: float, what: str = "") -> str:
    """The coupled check's note on a plan that rings ``ratio`` x more than its quintic under
    the coupled model at RK4 step ``step`` s (``what``: said of the plan after its label)."""
    return (f"the coupled model (RK4 at {1e3 * step:g} ms) predicts that the {candidate} "
            f"plan{what} rings more than the quintic on the arm ({ratio:.3f} x)")


def _cut_warning(res: PsoResult, settings: PsoSettings, req: PlanRequest, search: str) -> str:
    """The warning of a search the allowed planning time stopped (where, and what answered)."""
    if res.cut_during is SearchCut.POLISH:
        where = f"during its polish, after all {res.swarm_iterations} swarm iterations"
    elif res.swarm_iterations == 0:
        where = "before its first swarm iteration (in its initial swarm)"
    else:
        where = (f"after {res.swarm_iterations} of {settings.iterations} swarm iterations, "
                 "before the polish")
    return (f"the allowed planning time of {req.allowed_planning_time:g} s ended the {search} "
            f"{where}: answered with its best so far")
