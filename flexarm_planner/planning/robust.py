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
  :mod:`.refinement` on the band's objective, first on the paper model (at most
  :data:`BAND_REFINE_STEPS`), then on the blended cost with the linearised coupled model (at
  most :data:`BAND_BLENDED_STEPS`, ``linearized`` refinement).  Each step's system is the sum
  of the band's corner arms' (:attr:`RobustPlanning.corners`: the nominal arm and the softest
  and stiffest at each sampled payload, each weighted by 1 / J_qc,k; those of one payload from
  one run of the commanded motion, :func:`~flexarm_planner.physics.kernels.
  band_normal_equations_kernel`, as :func:`~flexarm_planner.physics.kernels.
  blended_normal_equations_kernel` of each in turn gives them), and the linearised model's
  share of the blended cost their mean; a step is kept when it lowers that objective and stays
  no worse than QC (paper model) at every sampled arm.
* Coupled check (``coupled_check``): the plan is run on the coupled model of the nominal arm
  and of every other sampled arm where the linearised coupled model does not already put it
  below :data:`BAND_CHECK_GATE` x that arm's quintic (:meth:`Safeguards.coupled_ratios
  <flexarm_planner.planning.safeguards.Safeguards.coupled_ratios>`; such an arm at the finer
  step at once, since the gate lets through plans near their quintic); if it rings more than the
  quintic on any, the refinement's earlier points are, last first, and the first that rings
  less everywhere answers; else the quintic.

What a band costs and buys (vibration at the nominal arm, plan time): docs/uncertainty.md,
and ``benchmarks/bench_planner.py`` part 8.  The steps' budgets, the corner arms and the gate
are there for plan time, while every sampled arm still bounds the answer: K scorings per tried
point, the corner arms' systems per step.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import blended_cost
from flexarm_planner.physics.kernel_types import BandCost
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.precompiled import band_normal_equations_kernel, lm_solve_kernel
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

__all__ = ["RobustPlanning", "BandOutcome", "band_arms", "BAND_REFINE_STEPS",
           "BAND_BLENDED_STEPS", "BAND_CHECK_GATE"]

#: One request's linearised coupled J, by (arm index, the trajectory's coefficients as bytes)
LinearCache = dict[tuple[int, bytes], float]

#: Paper-model Gauss-Newton steps of a band plan, at most (and at most the planner's
#: ``refine``): each tried point is scored on every sampled arm, so a band's step costs several
#: nominal ones.  Fewer steps than a nominal plan's, for plan time, at some vibration at the
#: nominal arm (both measured in docs/uncertainty.md).
BAND_REFINE_STEPS = 2
#: Blended steps (linearised coupled model) of a band plan, at most (and at most the planner's
#: ``blended_steps``).
BAND_BLENDED_STEPS = 2
#: The coupled check runs a plan on an arm of the band other than the nominal one only where
#: the linearised coupled model puts it above this multiple of that arm's quintic (how the band's
#: plans then measure on the coupled simulator: docs/uncertainty.md).  The nominal arm is always
#: run, as a nominal plan is.
BAND_CHECK_GATE = 0.5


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
        # the corners: the nominal arm, and the softest and the stiffest arm at each payload
        factors = np.array([x.stiffness_factor for x in self.samples])
        payloads = np.array([x.payload for x in self.samples])
        corners = [0]
        for q in dict.fromkeys(payloads.tolist()):
            at = np.flatnonzero(payloads == q)
            for k in (at[np.argmin(factors[at])], at[np.argmax(factors[at])]):
                if int(k) not in corners:
                    corners.append(int(k))
        #: indices into ``arms`` of the arms whose systems a band step sums (nominal first)
        self.corners = tuple(corners)
        # arms that differ in their springs only (one payload) share the commanded dynamics of
        # the paper model's steps: (the index of one of them, the others' indices besides the
        # nominal arm's, their stiffnesses (F, n)) per group
        groups: dict[bytes, list[int]] = {}
        for j, a in enumerate(self.arms):
            A = a.arrays()
            groups.setdefault(A.l.tobytes() + A.m.tobytes() + A.lg.tobytes(), []).append(j)
        self.stiffness_groups = tuple(
            (idx[0], np.array(rest), np.stack([self.arms[j].arrays().k for j in rest]))
            for idx in groups.values() for rest in [[j for j in idx if j != 0]] if rest)
        #: per arm, the indices of the arms that differ from it in their springs only (itself
        #: among them): the linearised model runs them together (:meth:`_linear_Js`)
        self.spring_mates = tuple(
            next(tuple(idx) for idx in groups.values() if j in idx) for j in range(len(arms)))
        # the corners in runs of consecutive spring mates, (first, last + 1) into ``corners``:
        # a step's systems are summed in the corners' order, a run's from one shared run of the
        # commanded motion (band_normal_equations_kernel)
        runs: list[list[int]] = []
        for at, c in enumerate(self.corners):
            if runs and c in self.spring_mates[self.corners[runs[-1][0]]]:
                runs[-1][1] = at + 1
            else:
                runs.append([at, at + 1])
        self.corner_runs = tuple((lo, hi) for lo, hi in runs)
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
        Js = np.empty((len(self.arms), len(J0)))
        Js[0] = J0
        for j, rest, k_arms in self.stiffness_groups:
            Js[rest] = self.scorings[j].objective_stiffnesses(req, coeffs, k_arms)
        return Js, inside, knots, coeffs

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
        lin: LinearCache = {}  # this request's linearised J by arm and trajectory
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
                                                      coeffs[0], lin)
            if i is None and not best.candidate.refined:
                continue
            checked, note = self.check(req, best, path, t0, coeffs[0], lin)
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
               J_qc: np.ndarray, coeffs_qc: np.ndarray, lin: LinearCache
               ) -> tuple[Scored, np.ndarray, list[Scored]]:
        """The paper model's steps on the band's objective from ``best`` (at most
        :data:`BAND_REFINE_STEPS` and ``refine``), then steps on the band's blended cost (at
        most :data:`BAND_BLENDED_STEPS` and ``blended_steps``; ``linearized`` refinement only).
        ``lin``: the request's linearised J cache (:meth:`_linear_J`).  Returns (the
        plan: the last point, or after blended steps the last one the linearised model puts no
        worse than QC at every corner arm, if any; its r_k (K,); every kept point, ``best``
        first)."""
        settings = self.settings
        path = [best]
        point, ratios, _ = self.steps(req, best, best_ratios, t0, J_qc, coeffs_qc, linear=False,
                                      budget=min(settings.refine, BAND_REFINE_STEPS), path=path,
                                      lin=lin)
        blended = min(settings.active_blended_steps, BAND_BLENDED_STEPS)
        if blended:
            last, last_ratios, certified = self.steps(
                req, point, ratios, t0, J_qc, coeffs_qc, linear=True,
                budget=blended, path=path, lin=lin)
            if certified is not None:
                point, ratios = certified
            elif last is not None:
                point, ratios = last, last_ratios
        return point, ratios, path

    def steps(self, req: PlanRequest, best: Scored, best_ratios: np.ndarray, t0: float,
              J_qc: np.ndarray, coeffs_qc: np.ndarray, *, linear: bool, budget: int,
              path: list[Scored], lin: LinearCache
              ) -> tuple[Scored, np.ndarray, tuple[Scored, np.ndarray] | None]:
        """Up to ``budget`` Gauss-Newton steps from ``best`` on the band's objective (paper
        model, or ``linear``: the blended cost with the linearised model), each tried at the
        lengths :data:`~.refinement.REFINE_FACTORS` and kept only where it lowers the objective,
        stays no worse than QC at every arm (paper model) and keeps the joint limits and the
        motor limits at every payload; the first step retried with more damping as
        :meth:`Refinement.refine_steps` does.  Returns (last point, its r_k, ``linear`` only:
        the last kept point (and its r_k) the linearised model puts no worse than QC at every
        corner arm, else None).  The systems are the corner arms' (:attr:`corners`), and so is
        the linearised model's share of the blended cost: the mean over them of J_lin / J_lin,qc
        (``lin``: the request's linearised J cache, :meth:`_linear_J`)."""
        settings = self.settings
        times = self.scorings[0].times(req)
        start, goal = np.ascontiguousarray(req.start), np.ascontiguousarray(req.goal)
        T = float(req.duration)
        h_lin = settings.linear_step
        w = settings.pso.paper_weight if linear else 1.0
        if not np.all(J_qc > 0.0):
            return best, best_ratios, None
        corners = self.corners
        if linear:
            Jl_qc = self._corner_linear_J(req, times, coeffs_qc, lin)
            if not np.all(Jl_qc > 0.0):
                return best, best_ratios, None
            lps = linear_per_segment(req.duration, len(best.via_points) + 1, h_lin)
            Jl = self._corner_linear_J(req, times, best.coefficients, lin)
            cost_best = _band_blended_cost(w, best_ratios, Jl, Jl_qc)
            certified = (best, best_ratios) if np.all(Jl <= Jl_qc) else None
            damping = BLENDED_DAMPING
        else:
            Jl_qc, lps = np.ones(len(corners)), 1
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
        seeds = np.empty(len(corners))  # (the linearised model's J of the seed, unused)
        lam, retries, k = damping, 0, 0
        while k < budget:
            if nearly_out_of_time(req, t0):
                break
            A = np.zeros((P, P))
            b = np.zeros(P)
            v = np.ascontiguousarray(via)
            for lo, hi in self.corner_runs:
                run = corners[lo:hi]
                cost = BandCost(w, lps, LINEAR_STRIDE,
                                np.stack([self.arms[c].arrays().k for c in run]),
                                np.ascontiguousarray(J_qc[list(run)], dtype=float),
                                np.ascontiguousarray(Jl_qc[lo:hi], dtype=float))
                band_normal_equations_kernel(start, goal, v, T, REFINE_PER_SEGMENT,
                                             self.arms[run[0]].arrays(), REFINE_STRIDE, cost, A,
                                             b, seeds[:hi - lo])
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
                    Jl = self._corner_linear_J(req, times, coeffs[0], lin)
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

    # ------------------------------------------------------------------ linearised model
    def _linear_Js(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray,
                   ks: Sequence[int], lin: LinearCache) -> np.ndarray:
        """The linearised coupled J of the trajectory coeffs (K, n, 6) on the arms ``ks``
        (exact steps of at most the planner's ``linear_step``), (len(ks),), from the request's
        cache ``lin`` (by arm and the trajectory's coefficients) or computed and added there:
        the steps, the gate and the check look at the same trajectories (the quintic, the kept
        points) on the same arms.  The missing arms that differ in their springs only are run
        together (:meth:`Refinement.linear_J_stiffnesses`: each arm's own J, bit for bit)."""
        traj = coeffs.tobytes()
        missing = [k for k in dict.fromkeys(ks) if (k, traj) not in lin]
        while missing:
            mates = [j for j in missing if j in self.spring_mates[missing[0]]]
            J = self.refinements[mates[0]].linear_J_stiffnesses(
                req, times, coeffs[None], self.settings.linear_step,
                np.stack([self.arms[j].arrays().k for j in mates]))
            for j, Jj in zip(mates, J[:, 0]):
                lin[(j, traj)] = float(Jj)
            missing = [j for j in missing if j not in mates]
        return np.array([lin[(k, traj)] for k in ks])

    def _linear_J(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray, k: int,
                  lin: LinearCache) -> float:
        """:meth:`_linear_Js` on arm ``k`` alone; the other arms the check's gate may ask
        next (the arms besides the nominal one that differ from ``k`` in their springs only)
        are run with it."""
        mates = [j for j in self.spring_mates[k] if j != 0 or k == 0]
        return float(self._linear_Js(req, times, coeffs, [k] + mates, lin)[0])

    def _corner_linear_J(self, req: PlanRequest, times: np.ndarray, coeffs: np.ndarray,
                         lin: LinearCache) -> np.ndarray:
        """The linearised J of the trajectory coeffs (K, n, 6) on each corner arm, (corners,)."""
        return self._linear_Js(req, times, coeffs, self.corners, lin)

    # ------------------------------------------------------------------ coupled check
    def check(self, req: PlanRequest, best: Scored, path: list[Scored], t0: float,
              coeffs_qc: np.ndarray, lin: LinearCache) -> tuple[Scored | None, str]:
        """The coupled check over the band (``coupled_check`` on): ``best`` if it rings no more
        than the quintic on the coupled model of every sampled arm the check runs (the nominal
        one, and each other one where the linearised model does not put it below
        :data:`BAND_CHECK_GATE` x that arm's quintic); else the last earlier point of ``path``
        that does (X0 excepted), else None (the quintic answers).  Skipped for X0 itself and
        when the allowed planning time would run out.  ``lin``: the request's linearised J
        cache (:meth:`_linear_J`).  Returns (plan or None, note)."""
        if (not self.settings.active_coupled_check or best.candidate == QC_CANDIDATE
                or nearly_out_of_time(req, t0)):
            return best, ""
        times = self.scorings[0].times(req)
        qc_J: list[dict[float, float]] = [{} for _ in self.arms]  # per arm: run QC once a step
        gated = _Gate(self, req, times, coeffs_qc, lin)
        worst, where = self._coupled_worst(times, coeffs_qc, best.coefficients, qc_J, gated)
        if worst <= 1.0:
            return best, ""
        why = (f"the coupled model predicts that the {best.candidate} plan rings more than the "
               f"quintic at the band's arm {where} ({worst:.3f} x)")
        # the steps before it, last first (X0 excepted), each judged only until an arm fails
        for p in path[::-1]:
            if p.candidate.refined >= best.candidate.refined or p.candidate == QC_CANDIDATE:
                continue
            r, _ = self._coupled_worst(times, coeffs_qc, p.coefficients, qc_J, gated)
            if r <= 1.0:
                return p, f"{why}: answered with the {p.candidate} plan (at most {r:.3f} x)"
        return None, f"{why}, and so do the steps before it: answered with the quintic (qc)"


    def _coupled_worst(self, times: np.ndarray, coeffs_qc: np.ndarray, coeffs: np.ndarray,
                       qc_J: list[dict[float, float]], gate: "_Gate") -> tuple[float, str]:
        """The largest coupled J / J_qc of the trajectory coeffs (K, n, 6) over the band's arms
        that ``gate`` lets through, nominal first, and the arm's sample (as text); stops at the
        first arm where it rings more than the quintic.  ``qc_J``: per arm, the quintic's
        coupled J by RK4 step (:meth:`Safeguards.coupled_ratios`)."""
        worst, where = 0.0, ""
        for k, (s, sg, qj) in enumerate(zip(self.samples, self.safeguards, qc_J)):
            if k > 0 and gate.calm(k, coeffs):
                continue
            # an arm past the gate is near its quintic: at the finer step at once
            r = float(sg.coupled_ratios(times, coeffs_qc, coeffs[None], qj, fine=k > 0)[0][0])
            if r > worst:
                worst, where = r, str(s)
            if worst > 1.0:
                break
        return worst, where


@dataclasses.dataclass(frozen=True)
class _Gate:
    """Which arms the band's coupled check runs: :meth:`calm` says where the linearised coupled
    model already puts a plan below :data:`BAND_CHECK_GATE` x the arm's quintic (one
    request's quintic and its linearised J cache, ``lin``)."""

    planning: RobustPlanning
    req: PlanRequest
    times: np.ndarray
    coeffs_qc: np.ndarray
    lin: LinearCache

    def calm(self, k: int, coeffs: np.ndarray) -> bool:
        """Whether the trajectory coeffs (K, n, 6) is below the gate on arm ``k``."""
        p, req, times, lin = self.planning, self.req, self.times, self.lin
        Jl_qc = p._linear_J(req, times, self.coeffs_qc, k, lin)
        return bool(Jl_qc > 0.0
                    and p._linear_J(req, times, coeffs, k, lin) < BAND_CHECK_GATE * Jl_qc)


def _band_blended_cost(w: float, ratios: np.ndarray, Jl: np.ndarray, Jl_qc: np.ndarray
                       ) -> float:
    """The band's blended cost (:func:`~flexarm_planner.physics.cost.blended_cost`): w times
    the mean over the sampled arms of the paper-model ratio r_k = J_k / J_qc,k (K,), plus 1 - w
    times the mean over the corner arms of the linearised J (corners,) as a multiple of the
    quintic's."""
    return float(blended_cost(w, np.array([ratios.mean()]), 1.0,
                              np.array([np.mean(Jl / Jl_qc)]), 1.0, np.zeros(1), 0.0, 1)[0])


def _ratios(J: np.ndarray, J_qc: np.ndarray) -> np.ndarray:
    """J / J_qc per arm (J (K,) or (K, C), J_qc (K,)); an arm whose quintic does not vibrate
    (J_qc 0) gives 0 for a plan that does not either, inf otherwise."""
    J_qc = J_qc.reshape((-1,) + (1,) * (J.ndim - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = J / J_qc
    return np.where(J_qc > 0.0, r, np.where(J > 0.0, np.inf, 0.0))

