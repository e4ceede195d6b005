"""The online refinement of a ``bpnn`` plan, beyond the paper (:class:`Refinement`).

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
What then judges the plan on the coupled arm is :mod:`flexarm_planner.planning.safeguards`;
the defaults :data:`REFINE_STEPS`, :data:`BLENDED_STEPS`, :data:`REFINE_MODELS` and
:data:`LINEAR_STEP` live in :mod:`flexarm_planner.planning.settings`.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from flexarm_planner.physics.cost import blended_cost
from flexarm_planner.physics.kernel_types import BlendedCost
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.precompiled import (blended_gauss_newton_kernel, gauss_newton_kernel,
                                                 linear_objective_kernel,
                                                 linear_objective_stiffness_kernel)
from flexarm_planner.planning.candidates import Scored, stepped_via
from flexarm_planner.planning.request import PlanRequest
from flexarm_planner.planning.scoring import Scoring, nearly_out_of_time
from flexarm_planner.planning.settings import LINEAR_STEP, PlannerSettings

__all__ = ["Refinement", "linear_per_segment", "REFINE_PER_SEGMENT", "REFINE_STRIDE",
           "REFINE_DAMPING", "LINEARIZED_REFINE_DAMPING", "BLENDED_DAMPING", "REFINE_FACTORS",
           "REFINE_RETRIES", "DAMPING_GROWTH", "LINEAR_STRIDE"]

#: Online refinement of a ``bpnn`` plan (beyond the paper): Gauss-Newton steps on J (paper
#: model) from the best first-round candidate (:func:`~flexarm_planner.physics.kernels.
#: gauss_newton_kernel`), each tried at full, then half length and kept only if it lowers J;
#: REFINE_STEPS steps by default, at REFINE_PER_SEGMENT fast-stepper steps per segment, with
#: Levenberg-Marquardt damping REFINE_DAMPING when no blended steps follow (``refine_model``
#: ``paper``, or ``blended_steps`` 0) and LINEARIZED_REFINE_DAMPING when they do (figures:
#: docs/planning.md; 5 steps at 0.01 since 2026-12-22's second session, 3 at 0.1 before).
#: Undamped, the paper model's steps find deep minima of its J that can ring on the coupled
#: arm; the blended steps that follow pull the plan back and the coupled check
#: (:data:`~flexarm_planner.planning.safeguards.COUPLED_CHECK_STEP`) catches what they miss, so that they may go further.
REFINE_PER_SEGMENT = 15
REFINE_STRIDE = 3
REFINE_DAMPING = 0.1
LINEARIZED_REFINE_DAMPING = 0.01
#: Damping of the blended steps (and of the coupled guard's rescue steps).
BLENDED_DAMPING = 0.1
#: Lengths each step is tried at, as fractions of the Gauss-Newton step (the full one first).
REFINE_FACTORS = (1.0, 0.5)
#: A refinement whose first step fails at every length (:data:`REFINE_FACTORS`) is retried up
#: to this many times with its damping multiplied by :data:`DAMPING_GROWTH` each time
#: (Levenberg-Marquardt); once a step is kept the damping shrinks back by the same factor per
#: kept step, down to the refinement's own.  Only in the linearised refinement, whose coupled
#: check judges where the retried steps lead.  Measured with ``flexarm evaluate`` on
#: development sets (docs/planning.md, "Stuck starts").
REFINE_RETRIES = 2
DAMPING_GROWTH = 10.0
#: The linearised model's Gauss-Newton rows are taken every LINEAR_STRIDE exact steps.
LINEAR_STRIDE = 1


def linear_per_segment(duration: float, segments: int, step: float = LINEAR_STEP) -> int:
    """Exact steps per segment of the linearised model over ``segments`` equal segments of
    ``duration`` s: the fewest whose steps are at most ``step`` s long."""
    return max(1, math.ceil(duration / (segments * step) - 1e-9))


@dataclasses.dataclass(frozen=True)
class Refinement:
    """The online refinement of one planner: its arm (through ``scoring``, which also scores
    the steps' candidates) and its settings (``refine``, ``refine_model``, ``blended_steps``,
    ``linear_step``, ``pso.paper_weight``)."""

    scoring: Scoring
    settings: PlannerSettings

    def linear_J(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray,
                 step: float) -> np.ndarray:
        """J of the linearised coupled model (exact steps of at most ``step`` s) of
        trajectories coeffs (B, K, n, 6) over ``times``, (B,)."""
        steps = linear_per_segment(req.duration, coeffs.shape[1], step) * coeffs.shape[1]
        J = np.empty(len(coeffs))
        linear_objective_kernel(times, np.ascontiguousarray(coeffs), req.duration / steps, steps,
                                self.scoring.arm.arrays(), J)
        return J

    def linear_J_stiffnesses(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray,
                             step: float, k_arms: np.ndarray) -> np.ndarray:
        """J (F, B) of :meth:`linear_J` on F arms that are this refinement's arm with the
        spring stiffnesses k_arms (F, n), N m/rad: what :meth:`linear_J` of each such arm
        gives, bit for bit, with the commanded motion's matrices computed once for all F
        (:func:`~flexarm_planner.physics.kernels.linear_objective_stiffness_kernel`)."""
        steps = linear_per_segment(req.duration, coeffs.shape[1], step) * coeffs.shape[1]
        J = np.empty((len(k_arms), len(coeffs)))
        linear_objective_stiffness_kernel(times, np.ascontiguousarray(coeffs),
                                          req.duration / steps, steps, self.scoring.arm.arrays(),
                                          np.ascontiguousarray(k_arms, dtype=float), J)
        return J

    def blended_gain(self, req: PlanRequest, times: np.ndarray, J: float, inside: bool,
                     coeffs: np.ndarray, *, w: float, J_qc: float, Jl_qc: float,
                     cost_best: float, step: float) -> tuple[float, float] | None:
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
        Jl = self.linear_J(req, times, coeffs, step)
        cost = float(blended_cost(w, np.array([J]), J_qc, Jl, Jl_qc, np.zeros(1), 0.0, 1)[0])
        if cost < cost_best and limit_ratio(self.scoring.arm, times, coeffs)[0] <= 1.0:
            return cost, float(Jl[0])
        return None

    def refine(self, req: PlanRequest, best: Scored, t0: float, J_qc: float,
               coeffs_qc: np.ndarray) -> tuple[Scored, list[Scored]]:
        """The paper model's ``refine`` steps (:meth:`refine_steps`) from ``best``, then
        ``blended_steps`` steps on the blended cost from their result (none unless
        ``refine_model`` is ``linearized``).  Returns (the visited point of least blended cost
        that the linearised coupled model puts no worse than QC, else the last one; every
        visited point, ``best`` first, in the order visited: what the coupled check steps back
        through, :meth:`~flexarm_planner.planning.safeguards.Safeguards.check_refined`)."""
        path = [best]
        best = self.refine_steps(req, best, t0, J_qc, coeffs_qc, linear=False, path=path)[0]
        blended_steps = self.settings.active_blended_steps
        if blended_steps:
            last, certified = self.refine_steps(req, best, t0, J_qc, coeffs_qc, linear=True,
                                                steps=blended_steps, path=path)
            if last is not None:
                best = last if certified is None else certified
        return best, path

    def refine_steps(self, req: PlanRequest, best: Scored, t0: float, J_qc: float,
                     coeffs_qc: np.ndarray, *, linear: bool, steps: int | None = None,
                     linear_step: float | None = None, path: list[Scored] | None = None
                     ) -> tuple[Scored | None, Scored | None]:
        """Up to ``steps`` (None: ``refine``) Gauss-Newton steps from ``best``, on the paper
        model or (``linear``) on the blended cost with the linearised model at exact steps of
        at most ``linear_step`` s (None: the settings' ``linear_step``); a step is kept only if
        one of its lengths (:data:`REFINE_FACTORS`) keeps the joint and motor limits and lowers
        J (``linear``: lowers the blended cost and stays no worse than QC under the paper
        model, :meth:`blended_gain`), so the plan never gets worse.  Stops early when a step
        does not help, or when the allowed planning time would run out.  Every kept point is
        appended to ``path``.

        Returns (the last point, the point of least blended cost no worse than QC under the
        linearised model: ``linear`` only, else None; None if no visited point is).  ``linear``
        with J_qc or the linearised QC J 0 (nothing to blend): (None, None) and no step."""
        settings = self.settings
        arm = self.scoring.arm
        point = best
        J_best, label, coeffs_b, via = (best.objective, best.candidate, best.coefficients,
                                        best.via_points)
        times = self.scoring.times(req)
        step = np.empty_like(via)
        start = np.ascontiguousarray(req.start)
        goal = np.ascontiguousarray(req.goal)
        first = label.refined  # steps already taken (the paper model's, before the blended)
        h_lin = settings.linear_step if linear_step is None else linear_step
        # an unjudged start (the allowed planning time ran out first) stands, unchecked
        certified = best if linear else None
        if linear:  # QC's linearised J (its blended cost is 1 by definition)
            if not J_qc > 0.0:
                return None, None
            w = settings.pso.paper_weight
            Jl_qc = float(self.linear_J(req, times, coeffs_qc[None], h_lin)[0])
            if not Jl_qc > 0.0:
                return None, None
            Jl_seed = np.empty(1)  # the start's, from the first step's own run of the model
        damping = (BLENDED_DAMPING if linear else
                   LINEARIZED_REFINE_DAMPING if settings.active_blended_steps else REFINE_DAMPING)
        # Levenberg-Marquardt: a start whose first step fails at every length is retried with
        # the damping grown (a shorter, steeper-descent step), as a proposal whose full step
        # leaves the joint or motor limits or overshoots would otherwise not move at all.  Only
        # in the linearised refinement, whose coupled check judges where they lead: the
        # coupled guard's coarse linearisation lets some through (test_coupled_guard.py, TO_QC)
        retry_budget = REFINE_RETRIES if settings.refine_model == "linearized" else 0
        lam, retries, k, budget = damping, 0, 0, settings.refine if steps is None else steps
        while k < budget:
            if nearly_out_of_time(req, t0):
                break
            if linear:
                blend = BlendedCost(w, J_qc,
                                    linear_per_segment(req.duration, len(via) + 1, h_lin),
                                    LINEAR_STRIDE, Jl_qc)
                blended_gauss_newton_kernel(start, goal, np.ascontiguousarray(via),
                                            float(req.duration), REFINE_PER_SEGMENT,
                                            self.scoring.arm.arrays(), lam, REFINE_STRIDE, blend,
                                            step, Jl_seed)
                if k == 0 and retries == 0:  # the blended cost of the start
                    if not np.isfinite(Jl_seed[0]):
                        Jl_seed = self.linear_J(req, times, coeffs_b[None], h_lin)
                    cost_best = float(blended_cost(w, np.array([J_best]), J_qc, Jl_seed, Jl_qc,
                                                   np.zeros(1), 0.0, 1)[0])
                    if not Jl_seed[0] <= Jl_qc:
                        certified = None
            else:
                gauss_newton_kernel(start, goal, np.ascontiguousarray(via), float(req.duration),
                                    REFINE_PER_SEGMENT, self.scoring.arm.arrays(), lam,
                                    REFINE_STRIDE, step)
            if not np.all(np.isfinite(step)):
                break
            i = None  # one length at a time, the full step first: most steps need only it
            for f in REFINE_FACTORS:
                cands = stepped_via(via, f * step, arm.lower, arm.upper)[None]
                Js, inside, knots, coeffs = self.scoring.score(req, cands, with_qc=False)
                if linear:
                    gain = self.blended_gain(req, times, float(Js[0]), bool(inside[0]), coeffs,
                                             w=w, J_qc=J_qc, Jl_qc=Jl_qc, cost_best=cost_best,
                                             step=h_lin)
                    i = None if gain is None else 0
                else:
                    i = self.scoring.first_within_limits(inside & (Js < J_best), Js, times,
                                                         coeffs)
                if i is not None:
                    break
            if i is None:
                if k == 0 and retries < retry_budget:
                    lam, retries = lam * DAMPING_GROWTH, retries + 1
                    continue
                break
            via = cands[i]
            J_best, coeffs_b = float(Js[i]), coeffs[i]
            label = dataclasses.replace(label, refined=first + k + 1)
            point = Scored(J_best, label, knots[i], coeffs_b, via)
            k += 1
            lam = max(damping, lam / DAMPING_GROWTH)
            if linear:
                cost_best, Jl_i = gain
                if Jl_i <= Jl_qc:
                    certified = point
            if path is not None:
                path.append(point)
        return point, certified
