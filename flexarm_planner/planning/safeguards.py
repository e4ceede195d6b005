"""The safeguards that judge a refined ``bpnn`` plan on the coupled arm, which the paper
model's J does not see (:class:`Safeguards`).

After the refinement (:mod:`flexarm_planner.planning.refinement`), the coupled check
(``coupled_check``) runs the plan and its quintic on the coupled model itself
(RK4 at :data:`COUPLED_CHECK_STEP`, again at half the step when that puts the plan above
:data:`COUPLED_CHECK_DOUBT` x the quintic's J, since that step damps the arm's stiff mode) and,
if it rings more, answers the last earlier step that does not, else QC, with a ``note``; the
selection's second round, which is never refined, is checked the same way.  With
``refine_model="paper"`` the paper model's steps alone are taken and the coupled guard
(``coupled_guard``) checks the chosen plan under the linearised coupled model and, if it
predicts more vibration than QC's, takes a blended step from it, else answers the unrefined
candidate or QC, with a ``note``.

No ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.planning.candidates import QC_CANDIDATE, Candidate, CandidateSource, Scored
from flexarm_planner.planning.refinement import Refinement
from flexarm_planner.planning.request import PlanRequest
from flexarm_planner.planning.scoring import Scoring, nearly_out_of_time
from flexarm_planner.planning.settings import PlannerSettings

__all__ = ["Safeguards", "ringing_note", "COUPLED_CHECK_STEP", "COUPLED_CHECK_DOUBT",
           "GUARD_STEP", "GUARD_RESCUE_STEPS", "GUARD_RESCUE_STEP"]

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
#: second look let through no more ringing plans than running every plan at half the step
#: would, for a small share of the plans run again; a higher threshold lets more through
#: (benchmarks/coupled_audit.py; figures in docs/planning.md, "The check's blind spot").  0.4
#: since the joint limits by construction (issue 34): the STIFF request's plan of
#: test_coupled_check.py then came out below 0.5 at 2 ms and rang more than QC.
COUPLED_CHECK_DOUBT = 0.4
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


def ringing_note(candidate: Candidate, ratio: float, step: float, what: str = "") -> str:
    """The coupled check's note on a plan that rings ``ratio`` x more than its quintic under
    the coupled model at RK4 step ``step`` s (``what``: said of the plan after its label)."""
    return (f"the coupled model (RK4 at {1e3 * step:g} ms) predicts that the {candidate} "
            f"plan{what} rings more than the quintic on the arm ({ratio:.3f} x)")



@dataclasses.dataclass(frozen=True)
class Safeguards:
    """The coupled check and the coupled guard of one planner: its arm (through ``scoring``),
    its settings (``coupled_check``, ``coupled_guard``, ``refine``, ``blended_steps``) and its
    refinement (the guard's rescue steps, the linearised model's J)."""

    scoring: Scoring
    settings: PlannerSettings
    refinement: Refinement

    def check_refined(self, req: PlanRequest, best: Scored, path: list[Scored], t0: float,
                      coeffs_qc: np.ndarray) -> tuple[Scored | None, str, float | None]:
        """The refined plan ``best`` (:meth:`~flexarm_planner.planning.refinement.Refinement.
        refine`, which visited ``path``), checked with ``coupled_check`` against QC (the
        quintic coeffs_qc) under the coupled model itself (:meth:`coupled_ratios`); if it rings
        more, the visited points before it are, from the last back to the first-round
        candidate itself (X0 excepted), and the first that does not answers; if none, None
        (QC).  The check is skipped when the answer is X0 itself (no step kept from the
        quintic), and when the allowed planning time would run out (as the steps stop then).
        Returns (plan or None, note: "" unless the check replaced the plan, the answered
        plan's coupled J / J_qc as the check measured it: None where it did not run or the
        quintic answers)."""
        # X0 itself, no step kept: the quintic cannot ring more than itself
        if (not self.settings.active_coupled_check or best.candidate == QC_CANDIDATE
                or nearly_out_of_time(req, t0)):
            return best, "", None
        times = self.scoring.times(req)
        qc_J: dict[float, float] = {}
        ratios, steps = self.coupled_ratios(times, coeffs_qc, best.coefficients[None], qc_J)
        if ratios[0] <= 1.0:
            return best, "", float(ratios[0])
        why = ringing_note(best.candidate, float(ratios[0]), float(steps[0]))
        # the steps before it, last first; not X0 (the refinement started from QC): QC answers
        earlier = [p for p in path[::-1]
                   if p.candidate.refined < best.candidate.refined
                   and p.candidate != QC_CANDIDATE]
        if earlier:
            ratios, steps = self.coupled_ratios(times, coeffs_qc,
                                                np.stack([p.coefficients for p in earlier]), qc_J)
            for p, r, h in zip(earlier, ratios, steps):
                if r <= 1.0:
                    return p, (f"{why}: answered with the {p.candidate} plan ({r:.3f} x at "
                               f"{1e3 * h:g} ms)"), float(r)
        return (None, f"{why}, and so do the steps before it: answered with the quintic (qc)",
                None)

    def rings_more(self, req: PlanRequest, t0: float, times: np.ndarray,
                   coeffs_qc: np.ndarray, coeffs: np.ndarray) -> tuple[float, float] | None:
        """(ratio, step s) where the coupled check (on: ``coupled_check`` with refinement
        steps, and the allowed planning time not nearly out) finds that the plan coeffs (K, n,
        6) rings more than the quintic coeffs_qc (:meth:`coupled_ratios`), else None: for a
        candidate of the selection's later rounds, which no refinement step, and so no check of
        :meth:`check_refined`, has looked at."""
        settings = self.settings
        if (not (settings.active_coupled_check
                 and (settings.refine or settings.active_blended_steps))
                or nearly_out_of_time(req, t0)):
            return None
        ratios, steps = self.coupled_ratios(times, coeffs_qc, coeffs[None])
        return (float(ratios[0]), float(steps[0])) if ratios[0] > 1.0 else None

    def coupled_ratios(self, times: np.ndarray, coeffs_qc: np.ndarray, coeffs: np.ndarray,
                       qc_J: dict[float, float] | None = None, *, fine: bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
        """J of the coupled model of each trajectory coeffs (B, K, n, 6) over ``times`` as a
        multiple of the quintic's (coeffs_qc (K, n, 6)), (B,): RK4 at :data:`COUPLED_CHECK_STEP`,
        and where that puts a plan above :data:`COUPLED_CHECK_DOUBT` x the quintic but not above
        it (that step damps the arm's stiff mode away), again at half the step; and the step each
        ratio was taken at, s (B,).  ``fine``: at half the step at once, for plans already known
        to be near their quintic (a band's arm that the linearised model's gate lets through:
        the first step would send nearly every one of them to the second).

        ``qc_J`` (RK4 step s -> the quintic's coupled J on this arm): the quintic's J at a step
        found there is not run again, and a step it is run at is added, so that the checks of
        one request's several plans run its quintic once per step."""
        arm = self.scoring.arm
        qc_J = {} if qc_J is None else qc_J

        def ratios_at(step: float, batch: np.ndarray) -> np.ndarray:
            if step in qc_J:
                return coupled_objective_batch(arm, times, batch, step) / qc_J[step]
            J = coupled_objective_batch(arm, times, np.concatenate([coeffs_qc[None], batch]),
                                        step)
            qc_J[step] = float(J[0])
            return J[1:] / J[0]

        if fine:
            return (ratios_at(COUPLED_CHECK_STEP / 2, coeffs),
                    np.full(len(coeffs), COUPLED_CHECK_STEP / 2))
        ratios = ratios_at(COUPLED_CHECK_STEP, coeffs)
        steps = np.full(len(ratios), COUPLED_CHECK_STEP)
        doubt = (ratios > COUPLED_CHECK_DOUBT) & (ratios <= 1.0)
        if doubt.any():
            ratios[doubt] = ratios_at(COUPLED_CHECK_STEP / 2, coeffs[doubt])
            steps[doubt] = COUPLED_CHECK_STEP / 2
        return ratios, steps

    def coupled_guard(self, req: PlanRequest, times: np.ndarray, best: Scored,
                      unrefined: Scored | None, t0: float, J_qc: float, coeffs_qc: np.ndarray
                      ) -> tuple[Scored | None, str]:
        """The plan ``best`` unless the linearised coupled model (exact steps of at most
        :data:`GUARD_STEP`) predicts that it rings more than the quintic on the coupled arm.
        Then, in this order: ``best`` refined by up to :data:`GUARD_RESCUE_STEPS` Gauss-Newton
        steps on the blended cost (as ``refine_model`` ``linearized`` takes them, each kept
        only if no worse than QC under the linearised model at :data:`GUARD_RESCUE_STEP`); its
        ``unrefined`` first-round candidate if that one does not ring more than QC; else None
        (QC).  Returns (plan or None, note: "" when ``best`` stands)."""
        label = best.candidate
        linear_J = self.refinement.linear_J
        Jl_qc, Jl = linear_J(req, times, np.stack([coeffs_qc, best.coefficients]), GUARD_STEP)
        if not Jl > Jl_qc:  # (also when the model is not finite: nothing to judge by)
            return best, ""
        why = (f"the coupled guard: the linearised coupled model predicts that the {label} plan "
               f"rings more than the quintic on the arm (J {Jl / Jl_qc:.3f} x the quintic's)")
        if self.settings.refine:
            rescued = self.refinement.refine_steps(req, best, t0, J_qc, coeffs_qc, linear=True,
                                                   steps=GUARD_RESCUE_STEPS,
                                                   linear_step=GUARD_RESCUE_STEP)[1]
            taken = 0 if rescued is None else rescued.candidate.refined - label.refined
            if taken:
                return rescued, (f"{why}: refined on the blended cost with the linearised model "
                                 f"instead ({taken} step{'s' if taken > 1 else ''})")
        if (unrefined is not None and unrefined.candidate.source is not CandidateSource.QC
                and label.refined):
            Jl_u = linear_J(req, times, unrefined.coefficients[None], GUARD_STEP)[0]
            if Jl_u <= Jl_qc:
                return unrefined, (f"{why}: answered with the unrefined {unrefined.candidate} "
                                   f"plan ({Jl_u / Jl_qc:.3f} x)")
        return None, f"{why}: answered with the quintic (qc)"
