"""Plans for a robustness band: candidates, refinement and the coupled check over the band's
sampled arms (:class:`RobustPlanning`).

A request with an active :class:`~flexarm_planner.planning.band.RobustnessBand` is planned on
the K arms the band samples (:meth:`RobustnessBand.samples`; the nominal arm, the planner's
own, first).  Each candidate's trajectory is scored on every one of them (J, eq. 53, paper's
model), as a multiple of that arm's quintic: r_k = J_k / J_qc,k.  The band's objective is their
mean, and a candidate qualifies only if r_k <= 1 at every sampled arm, keeps the joint limits
and keeps the motor limits at every sampled payload.

* Selection: the method's candidates (the network's heads and scaled correction and the
  exemplars; PSO's result, searched on the band: :func:`~flexarm_planner.planning.pso.
  pso_search` with ``band_arms``) round by round as the nominal selection
  (:data:`~flexarm_planner.planning.candidates.ROUNDS`); the best qualifying one by the band's
  objective, else X0 (the quintic) as the refinement's start.
* Refinement (``bpnn`` inside the domain): the damped Gauss-Newton steps of
  :mod:`.refinement` on the band's objective, the systems of the K arms summed
  (:func:`~flexarm_planner.physics.kernels.blended_normal_equations_kernel`, each weighted by
  1 / J_qc,k), first on the paper model (``refine`` steps), then on the blended cost with the
  linearised coupled model (``blended_steps``, ``linearized`` refinement); a step is kept when
  it lowers the band's (blended) objective and stays no worse than QC at every arm.
* Coupled check (``coupled_check``): the plan is run on the coupled model of every sampled arm
  (:meth:`Safeguards.coupled_ratios <flexarm_planner.planning.safeguards.Safeguards.
  coupled_ratios>`); if it rings more than the quintic on any, the refinement's earlier points
  are, last first, and the first that rings less everywhere answers; else the quintic.

What a band costs and buys (vibration at the nominal arm, plan time; figures: docs/planning.md,
"Robustness band"): K times the scoring, the refinement's systems and the checks.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import blended_cost
from flexarm_planner.physics.kernel_types import BlendedCost
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.precompiled import (blended_normal_equations_kernel,
                                                 lm_solve_kernel)
from flexarm_planner.planning.band import BandSample, RobustnessBand
from flexarm_planner.planning.candidates import (QC_CANDIDATE, CandidateSource, Proposal, Scored,
                                                 boxed_proposal, round_candidates,
                                                 selection_rounds, stepped_via)
from flexarm_planner.planning.refinement import (BLENDED_DAMPING, DAMPING_GROWTH,
                                                 LINEAR_STRIDE, LINEARIZED_REFINE_DAMPING,
                                                 REFINE_DAMPING, REFINE_FACTORS,
                                                 REFINE_PER_SEGMENT, REFINE_RETRIES,
                                                 REFINE_STRIDE, Refinement, linear_per_segment)
from flexarm_planner.planning.request import PlanRequest
from flexarm_planner.planning.safeguards import Safeguards
from flexarm_planner.planning.scoring import Scoring, nearly_out_of_time
from flexarm_planner.planning.settings import PlannerSettings

__all__ = ["RobustPlanning", "BandOutcome", "band_arms"]


def band_arms(arm: ArmParameters, extra_payload: float, band: RobustnessBand,
              payload: float) -> tuple[tuple[BandSample, ...], tuple[ArmParameters, ...]]:
    """The band's samples for a request carrying ``payload`` kg and their arms: ``arm`` is the
    planner's (carrying ``extra_payload`` kg besides the arm file's payload), each sample's arm
    the arm file's with every stiffness scaled and its payload.  The first sample is the
    nominal one and its arm is ``arm`` itself when it carries ``payload``."""
    samples = band.samples(payload)
    base = arm.payload - extra_payload
    arms = []
    for s in samples:
        if s.stiffness_factor == 1.0 and s.payload == extra_payload:
            arms.append(arm)
            continue
        a = arm if s.stiffness_factor == 1.0 else arm.scaled(stiffness_factor=s.stiffness_factor)
        arms.append(dataclasses.replace(a, payload=base + s.payload))
    return samples, tuple(arms)


@dataclasses.dataclass(frozen=True)
class BandOutcome:
    """A band plan as the planner's selection hands it on: the kept candidate (None: the
    quintic answers), the band's objective and r_k (K,) of it (paper model), the coupled
    check's note ("" when the plan stood), the warnings, the selection's round that answered
    (0: the first; later: a scaled correction) and, where the quintic answers, whether it is
    because the plan rang more on the coupled model (else no candidate beat the quintic)."""

    best: Scored | None
    objective: float
    ratios: np.ndarray
    note: str
    warnings: tuple[str, ...]
    round: int = 0
    rings_more: bool = False


class RobustPlanning:
    """Scoring, refinement and coupled check of one planner's requests over a band's arms.

    Args:
        samples, arms: the band's samples and their arms (:func:`band_arms`), nominal first.
        settings: the planner's settings (``refine``, ``blended_steps``, ``linear_step``,
            ``pso.paper_weight``, ``coupled_check``).
        rooms: the nominal arm's (Scoring, Refinement, Safeguards), the planner's own.
    """

    def __init__(self, samples: Sequence[BandSample], arms: Sequence[ArmParameters],
                 settings: PlannerSettings, rooms: tuple[Scoring, Refinement, Safeguards]):
        self.samples = tuple(samples)
        self.arms = tuple(arms)
        self.settings = settings
        self.scorings, self.refinements, self.safeguards = [rooms[0]], [rooms[1]], [rooms[2]]
        for a in self.arms[1:]:
            sc = Scoring(a, settings)
            rf = Refinement(sc, settings)
            self.scorings.append(sc)
            self.refinements.append(rf)
            self.safeguards.append(Safeguards(sc, settings, rf))
        # the motor limits depend on the payload only: one arm per sampled payload
        seen: dict[float, ArmParameters] = {}
        for s, a in zip(self.samples, self.arms):
            seen.setdefault(s.payload, a)
        self.payload_arms = tuple(seen.values())

    # ------------------------------------------------------------------ scoring
    def score(self, req: PlanRequest, via_sets: np.ndarray, with_qc: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """J (K, C+1) of QC (column 0, unless ``with_qc`` is False) and of each via-point set
        (C, N, n, 3) on every sampled arm; inside the joint limits (C,); knots and
        coefficients of the trajectories as :meth:`Scoring.score` gives them."""
        J0, inside, knots, coeffs = self.scorings[0].score(req, via_sets, with_qc)
        Js = [J0] + [sc.score(req, via_sets, with_qc)[0] for sc in self.scorings[1:]]
        return np.stack(Js), inside, knots, coeffs

    def within_limits(self, times: np.ndarray, coeffs: np.ndarray) -> bool:
        """Whether the trajectory coeffs (1, K, n, 6) keeps the motor limits at every sampled
        payload."""
        return all(limit_ratio(a, times, coeffs)[0] <= 1.0 for a in self.payload_arms)

    def first_within_limits(self, ok: np.ndarray, rank: np.ndarray, times: np.ndarray,
                            coeffs: np.ndarray) -> int | None:
        """The index of the lowest ``rank`` among the candidates ``ok`` whose trajectory keeps
        the motor limits at every sampled payload, checked in rank order; None if none."""
        for i in np.flatnonzero(ok)[np.argsort(rank[ok], kind="stable")]:
            if self.within_limits(times, coeffs[i:i + 1]):
                return int(i)
        return None

    # ------------------------------------------------------------------ selection
    def select(self, req: PlanRequest, proposal: Proposal, t0: float
               ) -> tuple[BandOutcome, np.ndarray, float]:
        """The band plan of ``proposal`` (see the module docstring): returns (the outcome, the
        knot times, the nominal arm's J of QC)."""
        x0 = req.x0
        arm = self.scorings[0].arm  # the joint limits are every band arm's
        proposal = boxed_proposal(proposal, x0, arm.lower, arm.upper)
        via, warnings = proposal.via, list(proposal.warnings)
        times = self.scorings[0].times(req)
        network = proposal.source is CandidateSource.NETWORK
        rounds = selection_rounds(proposal)
        settings = self.settings
        refine_on = network and bool(settings.refine or settings.active_blended_steps)
        J_qc0 = np.nan
        for r, factors in enumerate(rounds):
            cands, labels = round_candidates(proposal, x0, via, r, factors)
            Js, inside, knots, coeffs = self.score(req, cands)
            J_qc = Js[:, 0]
            J_qc0 = float(J_qc[0])
            ratios = _ratios(Js[:, 1:], J_qc)
            ok = inside & np.all(ratios <= 1.0, axis=0)
            objective = ratios.mean(axis=0)
            i = self.first_within_limits(ok, objective, times, coeffs[1:])
            refine = r == 0 and refine_on
            if i is not None:
                if r > 0:
                    warnings.append(f"{proposal.label} plan was worse than the quintic at an arm "
                                    "of the band or left the joint or motor limits: its "
                                    f"via-point correction was scaled by {factors[i]:g}")
                best = Scored(float(Js[0, 1 + i]), labels[i], knots[1 + i], coeffs[1 + i],
                              cands[i])
                best_ratios = ratios[:, i]
            elif refine:  # no candidate qualifies: refine from X0 (the quintic) itself
                best = Scored(J_qc0, QC_CANDIDATE, knots[0], coeffs[0], x0.copy())
                best_ratios = np.ones(len(self.arms))
            else:
                continue
            path = [best]
            if refine:
                best, best_ratios, path = self.refine(req, best, best_ratios, t0, J_qc,
                                                      coeffs[0])
            if i is None and not best.candidate.refined:
                continue
            checked, note = self.check(req, best, path, t0, coeffs[0])
            if checked is None:
                return (BandOutcome(None, 1.0, np.ones(len(self.arms)), note, tuple(warnings),
                                    r, rings_more=True), times, J_qc0)
            if checked is not best:
                Jc, _, _, _ = self.score(req, checked.via_points[None], with_qc=False)
                best, best_ratios = checked, _ratios(Jc[:, 0], J_qc)
            return (BandOutcome(best, float(best_ratios.mean()), best_ratios, note,
                                tuple(warnings), r), times, J_qc0)
        warnings.append(f"{proposal.label} plan was worse than the quintic (QC) at an arm of the "
                        "band or left the joint or motor limits, also with its correction scaled "
                        "down: answered with the QC trajectory")
        return (BandOutcome(None, 1.0, np.ones(len(self.arms)), "", tuple(warnings),
                            len(rounds)), times, J_qc0)

    # ------------------------------------------------------------------ refinement
    def refine(self, req: PlanRequest, best: Scored, best_ratios: np.ndarray, t0: float,
               J_qc: np.ndarray, coeffs_qc: np.ndarray
               ) -> tuple[Scored, np.ndarray, list[Scored]]:
        """The paper model's ``refine`` steps on the band's objective from ``best``, then
        ``blended_steps`` steps on the band's blended cost (``linearized`` refinement only).
        Returns (the plan: the last point, or after blended steps the last one the linearised
        model puts no worse than QC at every arm, if any; its r_k (K,); every kept point,
        ``best`` first)."""
        settings = self.settings
        path = [best]
        point, ratios, _ = self.steps(req, best, best_ratios, t0, J_qc, coeffs_qc, linear=False,
                                      budget=settings.refine, path=path)
        if settings.active_blended_steps:
            last, last_ratios, certified = self.steps(
                req, point, ratios, t0, J_qc, coeffs_qc, linear=True,
                budget=settings.active_blended_steps, path=path)
            if certified is not None:
                point, ratios = certified
            elif last is not None:
                point, ratios = last, last_ratios
        return point, ratios, path

    def steps(self, req: PlanRequest, best: Scored, best_ratios: np.ndarray, t0: float,
              J_qc: np.ndarray, coeffs_qc: np.ndarray, *, linear: bool, budget: int,
              path: list[Scored]
              ) -> tuple[Scored, np.ndarray, tuple[Scored, np.ndarray] | None]:
        """Up to ``budget`` Gauss-Newton steps from ``best`` on the band's objective (paper
        model, or ``linear``: the blended cost with the linearised model), each tried at the
        lengths :data:`~.refinement.REFINE_FACTORS` and kept only where it lowers the objective,
        stays no worse than QC at every arm (paper model) and keeps the joint limits and the
        motor limits at every payload; the first step retried with more damping as
        :meth:`Refinement.refine_steps` does.  Returns (last point, its r_k, ``linear`` only:
        the last kept point (and its r_k) the linearised model puts no worse than QC at every
        arm, else None)."""
        settings = self.settings
        K = len(self.arms)
        times = self.scorings[0].times(req)
        start, goal = np.ascontiguousarray(req.start), np.ascontiguousarray(req.goal)
        T = float(req.duration)
        h_lin = settings.linear_step
        w = settings.pso.paper_weight if linear else 1.0
        if not np.all(J_qc > 0.0):
            return best, best_ratios, None
        if linear:
            Jl_qc = np.array([float(rf.linear_J(req, times, coeffs_qc[None], h_lin)[0])
                              for rf in self.refinements])
            if not np.all(Jl_qc > 0.0):
                return best, best_ratios, None
            lps = linear_per_segment(req.duration, len(best.via_points) + 1, h_lin)
            Jl = np.array([float(rf.linear_J(req, times, best.coefficients[None], h_lin)[0])
                           for rf in self.refinements])
            cost_best = _band_blended_cost(w, best_ratios, Jl, Jl_qc)
            certified = (best, best_ratios) if np.all(Jl <= Jl_qc) else None
            damping = BLENDED_DAMPING
        else:
            Jl_qc, lps = np.ones(K), 1
            cost_best = float(best_ratios.mean())
            certified = None
            damping = (LINEARIZED_REFINE_DAMPING if settings.active_blended_steps
                       else REFINE_DAMPING)
        retry_budget = REFINE_RETRIES if settings.refine_model == "linearized" else 0
        point, ratios, via = best, best_ratios, best.via_points
        label = best.candidate
        P = via.size
        arm = self.scorings[0].arm  # (the joint limits are every band arm's)
        step = np.empty_like(via)
        seed = np.empty(1)
        lam, retries, k = damping, 0, 0
        while k < budget:
            if nearly_out_of_time(req, t0):
                break
            A = np.zeros((P, P))
            b = np.zeros(P)
            v = np.ascontiguousarray(via)
            for a, jq, jlq in zip(self.arms, J_qc, Jl_qc):
                blend = BlendedCost(w, float(jq), lps, LINEAR_STRIDE, float(jlq))
                blended_normal_equations_kernel(start, goal, v, T, REFINE_PER_SEGMENT,
                                                a.arrays(), REFINE_STRIDE, blend, A, b, seed)
            lm_solve_kernel(A, b, lam, step)
            if not np.all(np.isfinite(step)):
                break
            kept = None
            for f in REFINE_FACTORS:
                cand = stepped_via(via, f * step, arm.lower, arm.upper)[None]
                Js, inside, knots, coeffs = self.score(req, cand, with_qc=False)
                r = _ratios(Js[:, 0], J_qc)
                if not (inside[0] and np.all(r <= 1.0)):
                    continue
                if linear:
                    Jl = np.array([float(rf.linear_J(req, times, coeffs, h_lin)[0])
                                   for rf in self.refinements])
                    cost = _band_blended_cost(w, r, Jl, Jl_qc)
                else:
                    cost = float(r.mean())
                if cost < cost_best and self.within_limits(times, coeffs):
                    kept = (cand[0], r, float(Js[0, 0]), knots[0], coeffs[0], cost,
                            Jl if linear else None)
                    break
            if kept is None:
                if k == 0 and retries < retry_budget:
                    lam, retries = lam * DAMPING_GROWTH, retries + 1
                    continue
                break
            via, ratios, J_nominal, knots_k, coeffs_k, cost_best, Jl_k = kept
            label = dataclasses.replace(label, refined=label.refined + 1)
            point = Scored(J_nominal, label, knots_k, coeffs_k, via)
            path.append(point)
            k += 1
            lam = max(damping, lam / DAMPING_GROWTH)
            if linear and np.all(Jl_k <= Jl_qc):
                certified = (point, ratios)
        return point, ratios, certified

    # ------------------------------------------------------------------ coupled check
    def check(self, req: PlanRequest, best: Scored, path: list[Scored], t0: float,
              coeffs_qc: np.ndarray) -> tuple[Scored | None, str]:
        """The coupled check over the band (``coupled_check`` on): ``best`` if it rings no more
        than the quintic on the coupled model of every sampled arm; else the last earlier point
        of ``path`` that does (X0 excepted), else None (the quintic answers).  Skipped for X0
        itself and when the allowed planning time would run out.  Returns (plan or None,
        note)."""
        if (not self.settings.active_coupled_check or best.candidate == QC_CANDIDATE
                or nearly_out_of_time(req, t0)):
            return best, ""
        times = self.scorings[0].times(req)
        worst, where = self._coupled_worst(times, coeffs_qc, best.coefficients)
        if worst <= 1.0:
            return best, ""
        why = (f"the coupled model predicts that the {best.candidate} plan rings more than the "
               f"quintic at the band's arm {where} ({worst:.3f} x)")
        # the steps before it, last first (X0 excepted), each judged only until an arm fails
        for p in path[::-1]:
            if p.candidate.refined >= best.candidate.refined or p.candidate == QC_CANDIDATE:
                continue
            r, _ = self._coupled_worst(times, coeffs_qc, p.coefficients)
            if r <= 1.0:
                return p, f"{why}: answered with the {p.candidate} plan (at most {r:.3f} x)"
        return None, f"{why}, and so do the steps before it: answered with the quintic (qc)"


    def _coupled_worst(self, times: np.ndarray, coeffs_qc: np.ndarray, coeffs: np.ndarray
                       ) -> tuple[float, str]:
        """The largest coupled J / J_qc of the trajectory coeffs (K, n, 6) over the band's arms,
        nominal first, and the arm's sample (as text); stops at the first arm where it rings
        more than the quintic."""
        worst, where = 0.0, ""
        for s, sg in zip(self.samples, self.safeguards):
            r = float(sg.coupled_ratios(times, coeffs_qc, coeffs[None])[0][0])
            if r > worst:
                worst, where = r, str(s)
            if worst > 1.0:
                break
        return worst, where


def _band_blended_cost(w: float, ratios: np.ndarray, Jl: np.ndarray, Jl_qc: np.ndarray
                       ) -> float:
    """The band's blended cost: the mean over its arms of each arm's blended cost
    (:func:`~flexarm_planner.physics.cost.blended_cost`) from its paper-model ratio r_k = J_k /
    J_qc,k and its linearised J (K,) against the quintic's (K,)."""
    return float(np.mean(blended_cost(w, ratios, 1.0, Jl, Jl_qc, np.zeros(len(ratios)), 0.0,
                                      1)))


def _ratios(J: np.ndarray, J_qc: np.ndarray) -> np.ndarray:
    """J / J_qc per arm (J (K,) or (K, C), J_qc (K,)); an arm whose quintic does not vibrate
    (J_qc 0) gives 0 for a plan that does not either, inf otherwise."""
    J_qc = J_qc.reshape((-1,) + (1,) * (J.ndim - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = J / J_qc
    return np.where(J_qc > 0.0, r, np.where(J > 0.0, np.inf, 0.0))

