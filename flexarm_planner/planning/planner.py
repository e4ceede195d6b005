"""One planning API over the three methods: ``qc``, ``pso`` and ``bpnn``.

    planner = Planner(arm, model="models/default.npz",
                      payload_model="models/general_families_payload.npz")
    result = planner.plan(start, goal, duration=1.0, method="bpnn")
    planner.plan(start, goal, 1.0, "bpnn", payload=50.0)  # planned by the payload model
    result.trajectory.at_time(0.5); result.objective; result.objective_qc; result.warnings
    result.candidate  # Candidate: which candidate was kept (str: "network x0.75")
    result.outcome    # PlanOutcome: how it was answered (PLANNED, OUTSIDE_DOMAIN, ...)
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

Online refinement (``bpnn`` inside the domain; :mod:`.refinement`): from the first round's best
candidate (or from X0 when none beats QC) damped Gauss-Newton steps, each kept only when it
makes the plan better; then the coupled check or the coupled guard (:mod:`.safeguards`) judges
the plan on the coupled arm and may answer an earlier one, or QC, with a ``note``.  A
candidate travels through them as a :class:`~.candidates.Scored` record.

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
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from flexarm_planner.errors import NoModelError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.planning.band import RobustnessBand
from flexarm_planner.planning.bpnn import BpnnModel, ModelFileError
from flexarm_planner.planning.candidates import (EXEMPLAR_RADIUS, QC_CANDIDATE, Candidate,
                                                 CandidateSource, Proposal, Scored,
                                                 boxed_proposal, round_candidates,
                                                 selection_rounds)
from flexarm_planner.planning.outcome import PlanOutcome, plan_outcome
from flexarm_planner.planning.pso import PsoResult, PsoSettings, SearchCut, pso_search
from flexarm_planner.planning.qc import motion_energy, qc_trajectory, relative_vibration
from flexarm_planner.planning.refinement import Refinement, linear_per_segment
from flexarm_planner.planning.request import PlanRequest, check_payload, validate_request
from flexarm_planner.planning.rescue import RESCUE_PSO, RescueSearch, rescue_reason
from flexarm_planner.planning.result import PlanResult
from flexarm_planner.planning.robust import RobustPlanning, band_arms
from flexarm_planner.planning.safeguards import Safeguards, ringing_note
from flexarm_planner.planning.scoring import SELECTION_RESERVE, Scoring, nearly_out_of_time
from flexarm_planner.planning.settings import (BLENDED_STEPS, LINEAR_STEP, REFINE_MODEL,
                                              REFINE_MODELS, REFINE_STEPS, PlannerSettings)

__all__ = ["CandidateSource", "Candidate", "Scored", "PlanResult", "PlanOutcome", "Planner",
           "SELECTION_RESERVE",
           "linear_per_segment",
           # the settings and their defaults live in planning.settings; here too, for callers
           # that reach them through the planner
           "PlannerSettings", "REFINE_STEPS", "REFINE_MODELS", "REFINE_MODEL", "BLENDED_STEPS",
           "LINEAR_STEP"]


def _loaded(model: BpnnModel | str | Path | None, arm: ArmParameters) -> BpnnModel | None:
    """``model`` (a BpnnModel, a path to a model file, or None) loaded and checked for
    ``arm``: ModelFileError for a file that cannot be read or a model of another arm."""
    if isinstance(model, (str, Path)):
        return BpnnModel.load(model, arm)
    if model is not None:
        model.check_arm(arm)
    return model


def _payload_model(model: BpnnModel | str | Path | None,
                   arm: ArmParameters) -> BpnnModel | None:
    """The payload model (:class:`Planner`'s ``payload_model``) loaded and checked: as
    :func:`_loaded`, and ModelFileError for one that declares no payload above 0 kg (its
    :attr:`~flexarm_planner.planning.bpnn.BpnnModel.payload_range` ends at 0: every payload
    request would be outside its domain)."""
    name = f"model file {model}" if isinstance(model, (str, Path)) else "the model given"
    model = _loaded(model, arm)
    if model is not None:
        lo, hi = model.payload_range
        if not hi > 0.0:
            raise ModelFileError(
                f"{name} cannot be the payload model: it declares the payload range "
                f"[{lo:g}, {hi:g}] kg, no payload above 0 kg (a payload model is trained with "
                "a payload input: `flexarm train general --payload-upper KG`)")
    return model


def _rooms(arm: ArmParameters, settings: PlannerSettings
           ) -> tuple[Scoring, Refinement, Safeguards]:
    """The scoring, the refinement and the safeguards of a planner with ``settings`` for
    ``arm``."""
    scoring = Scoring(arm, settings)
    refinement = Refinement(scoring, settings)
    return scoring, refinement, Safeguards(scoring, settings, refinement)


class Planner:
    """Plans trajectories for one arm.

    Args:
        arm: the arm the plans are for.
        model: a BpnnModel, a path to a model file, or None (then ``bpnn`` requests are refused).
            A model for another arm raises ModelFileError.
        settings: every setting, one :class:`~flexarm_planner.planning.settings.
            PlannerSettings` (default: its defaults, the shipped node's).
        payload_model: the model of the ``bpnn`` requests that carry a payload (a BpnnModel, a
            path to a model file, or None: ``model`` plans them too), loaded and checked as
            ``model`` is; one whose payload range ends at 0 kg (it plans no payload) raises
            ModelFileError.  Requests of payload 0 are planned with ``model``, those carrying a
            payload by the planners of :meth:`for_payload`, whose :attr:`model` is this one
            (the shipped payload model, :func:`~flexarm_planner.resources.
            default_payload_model_path`, takes the payload as a network input; the shipped
            default model declares no payload: docs/uncertainty.md).  Without it every
            request is planned with ``model``.
        **changes: settings to change from ``settings`` by name (``Planner(arm, model,
            refine=3)``), checked as ``PlannerSettings`` checks them.

    The settings in force are :attr:`settings`; the attributes ``pso``, ``refine``,
    ``blended_steps``, ``coupled_guard``, ``coupled_check``, ... are its values as this planner
    applies them (a refinement's knobs are off under the other refinement).

    Raises ValueError for invalid settings (PlannerSettings), TypeError for an unknown one, and
    ModelFileError for a model that cannot be used (missing, corrupt, or for another arm) and
    for a payload model that plans no payload.
    """

    def __init__(self, arm: ArmParameters, model: BpnnModel | str | Path | None = None,
                 settings: PlannerSettings | None = None, *,
                 payload_model: BpnnModel | str | Path | None = None, **changes):
        settings = settings if settings is not None else PlannerSettings()
        if changes:
            settings = settings.replace(**changes)
        self.settings = settings
        self.arm = arm
        #: the rooms that score, refine and check this planner's candidates, for its arm
        self.scoring, self.refinement, self.safeguards = _rooms(arm, settings)
        #: the model this planner's ``bpnn`` requests are planned with (a planner of
        #: :meth:`for_payload` carrying a payload: :attr:`payload_model` if there is one)
        self.model = _loaded(model, arm)
        #: the model of the requests carrying a payload (None: :attr:`model` plans them)
        self.payload_model = _payload_model(payload_model, arm)
        #: kg this planner's arm carries besides the arm file's payload (:meth:`for_payload`)
        self.extra_payload = 0.0
        self._payload_planners: dict[float, Planner] = {}
        #: band plannings per (band, payload) (:meth:`robust_planning`)
        self._band_plannings: dict[tuple[RobustnessBand, float], RobustPlanning] = {}
        self._no_rescue: Planner | None = None  # (:meth:`without_rescue`)

    # the settings as this planner applies them, derived (a refinement's knobs are off under
    # the other refinement: PlannerSettings.active_*)
    refine_model = property(lambda self: self.settings.refine_model)
    refine = property(lambda self: self.settings.refine)
    blended_steps = property(lambda self: self.settings.active_blended_steps)
    coupled_guard = property(lambda self: self.settings.active_coupled_guard)
    coupled_check = property(lambda self: self.settings.active_coupled_check)
    linear_step = property(lambda self: self.settings.linear_step)
    resolution_duration = property(lambda self: self.settings.resolution_duration)
    negligible_vibration = property(lambda self: self.settings.negligible_vibration)
    exemplars = property(lambda self: self.settings.exemplars)
    pso = property(lambda self: self.settings.pso)
    fallback_pso = property(lambda self: self.settings.fallback_pso)
    dt = property(lambda self: self.settings.dt)

    def warm_up(self, methods: Sequence[str] = ("qc", "pso", "bpnn")) -> None:
        """Load (or compile) the kernels that plans of ``methods`` use, so that the first real
        request, and its allowed planning time, does not pay for it (loading is slow in a fresh
        process: docs/physics.md): the same paths planned once each by a copy of this planner
        with a tiny search (2 particles, 1 iteration, 1 polish step), with and without an
        allowance, a negligible request, and ``bpnn`` in and outside the model's domain and
        for a robustness band (its own two kernels).  (A kernel is loaded per argument type: the request's arrays are read-only, so planning
        through :meth:`plan` is what warms them.)"""
        tiny = Planner(self.arm, model=self.model, settings=self.settings,
                       payload_model=self.payload_model,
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
            # a robustness band: its refinement sums the arms' systems and solves them itself
            tiny.plan(z, g, 1.0, "bpnn", band=RobustnessBand(0.1, stiffness_samples=3))
            if self.coupled_guard and self.refine:
                # the guard's rescue takes the linearised refinement's steps
                Planner(self.arm, model=self.model, settings=self.settings,
                        payload_model=self.payload_model,
                        refine_model="linearized").plan(z, g, 1.0, "bpnn")

    def without_rescue(self) -> "Planner":
        """This planner with the rescue search off (``rescue=False``; itself when it is off):
        for callers that plan many durations of one move and keep one of them (the fastest
        calm move's scan), where a search per scanned duration would multiply the time.  Made
        once and kept."""
        if not self.settings.rescue:
            return self
        if self._no_rescue is None:
            clone = copy.copy(self)
            clone.settings = self.settings.replace(rescue=False)
            clone.scoring, clone.refinement, clone.safeguards = _rooms(clone.arm, clone.settings)
            clone._payload_planners, clone._band_plannings = {}, {}
            clone._no_rescue = clone
            self._no_rescue = clone
        return self._no_rescue

    #: planners kept per request payload (:meth:`for_payload`), the least recently made dropped
    PAYLOAD_PLANNERS = 8

    def for_payload(self, payload: float) -> "Planner":
        """This planner (same settings and models) for the arm carrying ``payload`` kg at its tip
        besides the arm file's payload: the physics, the quintic, the motor limits, PSO, the
        refinement and the coupled check all see that arm.  ``payload`` 0 is this planner.  Its
        :attr:`model` is this planner's :attr:`payload_model` where there is one, else
        :attr:`model`: a ``bpnn`` request whose payload is outside that model's
        :attr:`~flexarm_planner.planning.bpnn.BpnnModel.payload_range` is outside its domain
        (the short PSO seeded by the network answers, with a warning).  Kept per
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
            clone.scoring, clone.refinement, clone.safeguards = _rooms(clone.arm, self.settings)
            clone.extra_payload = p
            if self.payload_model is not None:
                clone.model = self.payload_model
            clone._payload_planners = {}
            clone._band_plannings = {}  # its own arm's (a copy would share the parent's)
            clone._no_rescue = None
            if len(self._payload_planners) >= self.PAYLOAD_PLANNERS:
                self._payload_planners.pop(next(iter(self._payload_planners)))
        self._payload_planners[p] = clone
        return clone

    def request(self, start, goal, duration: float = 1.0, method: str = "bpnn", seed: int = 0,
                *, joint_names: Sequence[str] | None = None,
                allowed_planning_time: float | None = None,
                payload: float | None = None,
                band: RobustnessBand | None = None) -> PlanRequest:
        """The checked request (:func:`validate_request`) for the arm carrying ``payload`` kg
        at its tip besides the arm file's (None: this planner's :attr:`extra_payload`; the arm
        of :meth:`for_payload`), with the via-point count this planner uses for ``method``,
        and the robustness ``band`` the plan must tolerate (None: the settings' ``band``,
        none by default; :mod:`flexarm_planner.planning.robust`).  Raises PlanningRequestError, or NoModelError
        (a PlanningRequestError with its own code) for ``bpnn`` without a model."""
        planner = self if payload is None else self._carrying(payload)
        band = self.settings.band if band is None else band
        model = planner.model  # the payload model's for a payload, where there is one
        n_via = model.n_via if method == "bpnn" and model is not None else self.pso.n_via
        req = validate_request(planner.arm, start, goal, duration, method, joint_names,
                               seed=seed, n_via=n_via, allowed_planning_time=allowed_planning_time,
                               payload=planner.extra_payload, band=band)
        if req.method == "bpnn" and model is None:
            raise NoModelError("method 'bpnn' needs a trained model; none is loaded "
                               "(train one with `flexarm train`)")
        return req

    def plan(self, start, goal, duration: float = 1.0, method: str = "bpnn", seed: int = 0,
             *, joint_names: Sequence[str] | None = None,
             allowed_planning_time: float | None = None,
             payload: float | None = None,
             band: RobustnessBand | None = None) -> PlanResult:
        """Plan from ``start`` to ``goal``: (n,) positions at rest or (n, 3) states;
        ``duration`` s; ``allowed_planning_time`` s (None: no limit), counted from this call;
        ``payload`` kg at the tip besides the arm file's (None: this planner's, 0 for one made
        from an arm file; :meth:`for_payload`); ``band``: the robustness band the plan must
        tolerate (None: none).  :meth:`request` then :meth:`plan_request`; raises as they
        do."""
        t0 = time.perf_counter()
        req = self.request(start, goal, duration, method, seed, joint_names=joint_names,
                           allowed_planning_time=allowed_planning_time, payload=payload,
                           band=band)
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
            J_qc = float(self.scoring.score(req, req.x0[None][:0])[0][0])
            return self._qc_result(req, J_qc, t0, [])
        deadline = (None if req.allowed_planning_time is None
                    else t0 + req.allowed_planning_time - SELECTION_RESERVE)
        # the domain check first: it decides whether a bpnn request starts a search
        reasons = self._domain_reasons(req)
        if req.method == "pso" or reasons:  # a search would start: not for a negligible QC
            J_qc = float(self.scoring.score(req, req.x0[None][:0])[0][0])
            if self._is_negligible(req, J_qc):
                return self._negligible_result(req, J_qc, t0)
        if req.band.active:
            return self._plan_band(req, reasons, deadline, t0)
        proposal = (self._pso_candidates(req, deadline) if req.method == "pso"
                    else self._bpnn_candidates(req, reasons, deadline))
        return self._select(req, proposal, t0)

    # ------------------------------------------------------------------ robustness band
    #: band plannings kept (:meth:`robust_planning`), the least recently made dropped
    BAND_PLANNINGS = 8

    def robust_planning(self, band: RobustnessBand, payload: float) -> RobustPlanning:
        """The scoring, refinement and coupled check over ``band``'s arms for requests of this
        planner carrying ``payload`` kg (:mod:`flexarm_planner.planning.robust`), kept per
        (band, payload), the last :data:`BAND_PLANNINGS`."""
        cache = self._band_plannings
        key = (band, float(payload))
        robust = cache.pop(key, None)
        if robust is None:
            samples, arms = band_arms(self.arm, self.extra_payload, band, payload)
            robust = RobustPlanning(samples, arms, self.settings,
                                    (self.scoring, self.refinement, self.safeguards))
            if len(cache) >= self.BAND_PLANNINGS:
                cache.pop(next(iter(cache)))
        cache[key] = robust
        return robust

    def _plan_band(self, req: PlanRequest, reasons: list[str], deadline: float | None,
                   t0: float) -> PlanResult:
        """A request with a robustness band: the method's candidates (PSO searched on the
        band's arms) selected, refined and checked over them (:class:`RobustPlanning`)."""
        robust = self.robust_planning(req.band, req.payload)
        proposal = (self._pso_candidates(req, deadline, robust.arms) if req.method == "pso"
                    else self._bpnn_candidates(req, reasons, deadline, robust.arms))
        out, times, J_qc = robust.select(req, proposal, t0)
        planned = (f"planned for the robustness band ({req.band.describe()}; "
                   f"{len(robust.arms)} arms)")
        if out.best is None:
            note = f"{planned}: answered with the quintic (qc)" + (
                f"; {out.note}" if out.note else "")
            outcome = PlanOutcome.QC_RINGS_MORE if out.rings_more else PlanOutcome.QC_NOT_BEATEN
            return self._qc_result(req, J_qc, t0, list(out.warnings), fallback=outcome.fallback,
                                   note=note, deadline_reached=proposal.deadline_reached,
                                   outcome=outcome)
        best = out.best
        outcome = plan_outcome(proposal, out.round, out.note, best, None, False)
        note = (f"{planned}: J / J_qc {out.ratios.min():.3f}-{out.ratios.max():.3f} at its "
                f"arms (paper model), mean {out.objective:.3f}"
                + (f"; {out.note}" if out.note else ""))
        traj = Trajectory.from_coefficients(times, best.knots, best.coefficients,
                                            req.joint_names)
        return PlanResult(traj, best.objective, J_qc, req.method, time.perf_counter() - t0,
                          list(out.warnings), best.candidate, fallback=outcome.fallback,
                          allowed_planning_time=req.allowed_planning_time,
                          deadline_reached=proposal.deadline_reached, note=note,
                          outcome=outcome)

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
        once warms up for (:meth:`warm_up`): a search's polish imports scipy.optimize.  A
        ``bpnn`` request inside the domain may still start the rescue search (:mod:`.rescue`),
        which only its plan can tell: in a process that has not warmed up, that one plan
        also pays for the import."""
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
        return self._qc_result(req, J_qc, t0, [], negligible=True, note=note,
                               outcome=PlanOutcome.NEGLIGIBLE_VIBRATION)

    def _qc_result(self, req: PlanRequest, J_qc: float, t0: float, warnings: list[str], *,
                   fallback: bool = False, negligible: bool = False, note: str = "",
                   deadline_reached: bool = False,
                   outcome: PlanOutcome = PlanOutcome.PLANNED) -> PlanResult:
        """The quintic's answer; ``outcome`` says why it answered (PLANNED: method ``qc``)."""
        return PlanResult(qc_trajectory(req.start, req.goal, req.duration, req.joint_names),
                          J_qc, J_qc, req.method, time.perf_counter() - t0, warnings,
                          QC_CANDIDATE, fallback=fallback,
                          allowed_planning_time=req.allowed_planning_time,
                          deadline_reached=deadline_reached, negligible_vibration=negligible,
                          note=note, outcome=outcome)

    # ------------------------------------------------------------------ candidates per method
    def _pso_candidates(self, req: PlanRequest, deadline: float | None,
                        band_arms: Sequence[ArmParameters] | None = None) -> Proposal:
        """PSO's proposal (searched on ``band_arms``, a robustness band's arms, if given)."""
        res = pso_search(self.arm, req.start, req.goal, req.duration, self.pso, seed=req.seed,
                         deadline=deadline, band_arms=band_arms)
        warnings = (_cut_warning(res, self.pso, req, "PSO search"),) if res.deadline_reached else ()
        return Proposal(res.via_points, CandidateSource.PSO, req.x0[None][:0], False, warnings,
                        "pso", res.deadline_reached)

    def _bpnn_candidates(self, req: PlanRequest, reasons: list[str],
                         deadline: float | None,
                         band_arms: Sequence[ArmParameters] | None = None) -> Proposal:
        """The network's proposal; outside the model's domain (``reasons``, from
        ``domain_violations``) the seeded short PSO's (on ``band_arms``, if given)."""
        if reasons:
            via = self.model.predict_via_points(req.features, req.x0, req.scale,
                                                payload=req.payload)
            res = pso_search(self.arm, req.start, req.goal, req.duration, self.fallback_pso,
                             seed=req.seed, initial=via, deadline=deadline,
                             band_arms=band_arms)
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
                                                self.exemplars, radius, payload=req.payload)
        return Proposal(heads[0], CandidateSource.NETWORK, exemplars, False, (), "bpnn",
                        heads=heads[1:])

    # ------------------------------------------------------------------ refinement
    def _refine(self, req: PlanRequest, best: Scored, t0: float, J_qc: float,
                coeffs_qc: np.ndarray) -> tuple[Scored | None, str, float | None]:
        """``best`` refined (:meth:`Refinement.refine
        <flexarm_planner.planning.refinement.Refinement.refine>`), then judged by the coupled
        check (:meth:`Safeguards.check_refined
        <flexarm_planner.planning.safeguards.Safeguards.check_refined>`).  Returns (plan or
        None: QC answers, note: "" unless the check replaced the plan, the plan's coupled
        J / J_qc as the check measured it, None where it did not run)."""
        best, path = self.refinement.refine(req, best, t0, J_qc, coeffs_qc)
        return self.safeguards.check_refined(req, best, path, t0, coeffs_qc)

    # ------------------------------------------------------------------ selection
    def _select(self, req: PlanRequest, proposal: Proposal, t0: float) -> PlanResult:
        """Keep the best feasible candidate no worse than QC, round by round (:data:`ROUNDS`);
        the QC trajectory if none qualifies."""
        x0 = req.x0
        proposal = boxed_proposal(proposal, x0, self.arm.lower, self.arm.upper)
        via, warnings = proposal.via, list(proposal.warnings)
        times = self.scoring.times(req)
        for r, factors in enumerate(selection_rounds(proposal)):
            cands, labels = round_candidates(proposal, x0, via, r, factors)
            Js, feasible, knots, coeffs = self.scoring.score(req, cands)
            J_qc = float(Js[0])
            if (r == 0 and proposal.source is CandidateSource.NETWORK
                    and self._is_negligible(req, J_qc)):  # (a search checked before it began)
                return self._negligible_result(req, J_qc, t0)
            ok = feasible & (Js[1:] <= J_qc)
            i = self.scoring.first_within_limits(ok, Js[1:], times, coeffs[1:])
            refine = (r == 0 and proposal.source is CandidateSource.NETWORK
                      and (self.refine or self.blended_steps))
            rings = (self.safeguards.rings_more(req, t0, times, coeffs[0], coeffs[1 + i])
                     if i is not None and r > 0 and proposal.source is CandidateSource.NETWORK
                     else None)
            if rings is not None:  # a scaled correction is never refined: judged as it is
                note = ringing_note(labels[i], *rings, " (the network's correction scaled down)")
                warnings.append(f"{proposal.label} plan was worse than the quintic or left the "
                                "joint or motor limits, and its correction scaled down rings "
                                "more than the quintic on the coupled model: answered with the "
                                "QC trajectory")
                return self._rescued(
                    req, proposal, t0, times, (coeffs[0], J_qc), (None, None),
                    self._qc_result(req, J_qc, t0, warnings, fallback=True, note=note,
                                    deadline_reached=proposal.deadline_reached,
                                    outcome=PlanOutcome.QC_SCALED_RINGS_MORE))
            if i is not None:
                if r > 0:
                    warnings.append(f"{proposal.label} plan was worse than the quintic or left "
                                    f"the joint or motor limits: its via-point correction was "
                                    f"scaled by {factors[i]:g}")
                best = Scored(float(Js[1 + i]), labels[i], knots[1 + i], coeffs[1 + i], cands[i])
            elif refine:  # no first-round candidate beats QC: refine from X0 (the quintic) itself
                best = Scored(J_qc, QC_CANDIDATE, knots[0], coeffs[0], x0.copy())
            else:
                continue
            note = ""
            coupled_ratio = None
            if refine:
                unrefined = best
                best, note, coupled_ratio = self._refine(req, best, t0, J_qc, coeffs[0])
                if best is None:
                    return self._rescued(
                        req, proposal, t0, times, (coeffs[0], J_qc), (None, None),
                        self._qc_result(req, J_qc, t0, warnings, note=note,
                                        outcome=PlanOutcome.QC_RINGS_MORE))
            if i is None and not best.candidate.refined:  # the refinement did not beat QC either
                continue
            if r == 0 and proposal.source is CandidateSource.NETWORK and self.coupled_guard:
                best, note = self.safeguards.coupled_guard(req, times, best,
                                                           unrefined if refine else None, t0,
                                                           J_qc, coeffs[0])
                if best is None:
                    return self._qc_result(req, J_qc, t0, warnings, note=note,
                                           outcome=PlanOutcome.QC_RINGS_MORE)
            # the scored trajectory itself (what via_point_trajectory would build, tested)
            traj = Trajectory.from_coefficients(times, best.knots, best.coefficients,
                                                req.joint_names)
            result = PlanResult(traj, best.objective, J_qc, req.method,
                                time.perf_counter() - t0, warnings, best.candidate,
                                fallback=proposal.fallback or r > 0,
                                allowed_planning_time=req.allowed_planning_time,
                                deadline_reached=proposal.deadline_reached, note=note,
                                outcome=plan_outcome(proposal, r, note, best,
                                                     unrefined if refine else None,
                                                     guarded=self.coupled_guard))
            return self._rescued(req, proposal, t0, times, (coeffs[0], J_qc),
                                 (best, coupled_ratio), result)
        warnings.append(f"{proposal.label} plan was worse than the quintic (QC) or left the joint "
                        "or motor limits, also with its correction scaled down: answered with the "
                        "QC trajectory")
        return self._rescued(req, proposal, t0, times, (coeffs[0], J_qc), (None, None),
                             self._qc_result(req, J_qc, t0, warnings, fallback=True,
                                             deadline_reached=proposal.deadline_reached,
                                             outcome=PlanOutcome.QC_NOT_BEATEN))

    # ------------------------------------------------------------------ rescue search
    def _rescued(self, req: PlanRequest, proposal: Proposal, t0: float, times: np.ndarray,
                 qc: tuple[np.ndarray, float], plan: tuple[Scored | None, float | None],
                 result: PlanResult) -> PlanResult:
        """``result`` (the network path's answer; ``plan``: its Scored, None where the quintic
        answered, and its coupled J / J_qc as the coupled check measured it; ``qc``: the
        quintic's coefficients and J), or the rescue search's plan where
        :func:`~.rescue.rescue_reason` asks for one and it wins (:mod:`.rescue`).  Only for the
        network's own proposal with ``rescue`` on and the coupled check running (the
        ``linearized`` refinement), not for a fallback's or a band."""
        settings, (coeffs_qc, J_qc), (best, coupled_ratio) = self.settings, qc, plan
        # only where the coupled check runs: it judges the rescued plan too
        if (not settings.rescue or not settings.active_coupled_check
                or proposal.source is not CandidateSource.NETWORK
                or proposal.fallback or req.band.active or not J_qc > 0.0
                or nearly_out_of_time(req, t0)):
            return result
        reason = rescue_reason(best is None, 1.0 if best is None else best.objective / J_qc,
                               coupled_ratio, 0 if best is None else best.candidate.refined,
                               settings.refine + settings.active_blended_steps)
        if reason is None:
            return result
        deadline = (None if req.allowed_planning_time is None
                    else t0 + req.allowed_planning_time - SELECTION_RESERVE)
        found = RescueSearch(self.scoring, self.safeguards).run(
            req, reason, proposal.via if best is None else best.via_points, plan,
            times=times, coeffs_qc=coeffs_qc, J_qc=J_qc, deadline=deadline,
            label=str(result.candidate))
        if found is None:
            return result
        cut = found.search.deadline_reached
        # the network path's warnings were of the plan the search replaced: said in the note
        before = "".join(f"; {x}" for x in [result.note, *result.warnings] if x)
        return PlanResult(Trajectory.from_coefficients(times, found.knots, found.coefficients,
                                                       req.joint_names),
                          found.objective, J_qc, req.method, time.perf_counter() - t0,
                          [_cut_warning(found.search, RESCUE_PSO, req, "rescue search")]
                          if cut else [],
                          Candidate(CandidateSource.PSO), fallback=False,
                          allowed_planning_time=req.allowed_planning_time,
                          deadline_reached=cut, note=found.note + before,
                          outcome=PlanOutcome.SEARCHED)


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
