"""The rescue search: a short PSO polish seeded by a ``bpnn`` plan that the network path left
poor (issue 34, item 3).

The network's proposal and the refinement's few Gauss-Newton steps answer most requests near
PSO's optimum.  Where they do not, the development requests of the request families showed
three signatures (docs/worst_requests.md, docs/planning.md "The rescue search", where the
measured figures are):

* the quintic answered, because no candidate beat it or the coupled check found every refined
  point ringing more than it (**QC answered**);
* the refinement stopped before its budget of steps with the plan still above
  :data:`RESCUE_RATIO` x the quintic's J, under the paper model or the coupled check's
  (**the refinement stalled**: a start at X0 near the joint limits, a basin the steps cannot
  leave);
* the coupled check measured the plan above :data:`RESCUE_RATIO` x the quintic and more than
  :data:`RESCUE_DISAGREEMENT` x what the paper model says (**the models disagree**: short, fast
  moves whose coupling the linearised model of the blended steps misjudges).

For those (:func:`rescue_reason`), the planner runs a short PSO search (:data:`RESCUE_PSO`:
a small swarm, then the L-BFGS-B polish on the blended cost with the coupled model itself)
seeded with the plan (or with the network's proposal where the quintic answered), within the
request's allowed planning time (:class:`RescueSearch`).  Its result goes through the same
selection (no worse than QC under the paper model, inside the joint and motor limits) and the
coupled check, and answers only where its blended cost (w x paper ratio + (1 - w) x coupled
ratio, w the PSO's ``paper_weight``) is below the plan's (:func:`rescue_wins`).

The decision is pure functions and constants; the search is the planner's own rooms
(scoring, safeguards).  No ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum

import numpy as np

from flexarm_planner.planning.candidates import Scored
from flexarm_planner.planning.pso import PsoResult, PsoSettings, pso_search
from flexarm_planner.planning.request import PlanRequest
from flexarm_planner.planning.safeguards import Safeguards
from flexarm_planner.planning.scoring import Scoring

__all__ = ["RescueReason", "RescueSearch", "Rescued", "RESCUE_PSO", "RESCUE_RATIO",
           "RESCUE_DISAGREEMENT", "rescue_reason", "rescue_wins"]

#: The rescue search: a small swarm around the seed, then the polish's 20 L-BFGS-B iterations
#: on the blended cost with the coupled model (PSO's polish), a fixed budget, so that the same
#: request gets the same answer however busy the machine (the request's allowed planning time
#: still cuts it).  A near-pure polish (fewer particles and iterations) measured lower on the
#: at_limit family, a larger swarm no better (docs/planning.md, "The rescue search").
RESCUE_PSO = PsoSettings(particles=12, iterations=5, polish_iterations=20)
#: A plan at or above this multiple of its quintic's J (paper model or coupled check) whose
#: refinement stalled is rescued.  Chosen on the development requests of the at_limit family,
#: the one whose plans stall most, among 0.5, 0.4, 0.35 and 0.3: each lower value rescues more
#: requests (docs/planning.md, "The rescue search").
RESCUE_RATIO = 0.35
#: A plan the coupled check puts above RESCUE_RATIO x the quintic and more than this multiple of
#: the paper model's ratio is rescued, however many steps it took.
RESCUE_DISAGREEMENT = 2.0


class RescueReason(enum.Enum):
    """Why a plan is rescued (:func:`rescue_reason`); its value is said in the note."""

    QC_ANSWERED = "the quintic answered"
    STALLED = "the refinement stalled"
    MODELS_DISAGREE = "the coupled model disagrees with the paper model"


def rescue_reason(qc_answered: bool, paper_ratio: float, coupled_ratio: float | None,
                  steps_taken: int, step_budget: int) -> RescueReason | None:
    """Why the network path's answer is rescued, None if it is not.

    Args:
        qc_answered: the quintic answered (no candidate beat it, or the coupled check replaced
            every refined point); not for a negligible-vibration answer, which the caller
            does not rescue.
        paper_ratio: the answer's J / J_qc under the paper model (the planner's scoring).
        coupled_ratio: its J / J_qc on the coupled model as the coupled check measured it
            (None: the check did not run).
        steps_taken, step_budget: the refinement's kept Gauss-Newton steps and its budget
            (``refine`` + the blended steps).
    """
    if qc_answered:
        return RescueReason.QC_ANSWERED
    worst = paper_ratio if coupled_ratio is None else max(paper_ratio, coupled_ratio)
    if worst >= RESCUE_RATIO and steps_taken < step_budget:
        return RescueReason.STALLED
    if (coupled_ratio is not None and coupled_ratio >= RESCUE_RATIO
            and coupled_ratio > RESCUE_DISAGREEMENT * paper_ratio):
        return RescueReason.MODELS_DISAGREE
    return None


def rescue_wins(paper_weight: float, plan: tuple[float, float],
                rescued: tuple[float, float]) -> bool:
    """Whether the rescued plan answers instead of the plan: (paper ratio, coupled ratio) each,
    J / J_qc under the paper model and the coupled check; the rescued plan must not ring more
    than the quintic on the coupled model and must have the lower blended cost
    w x paper + (1 - w) x coupled."""
    w = paper_weight
    if not rescued[1] <= 1.0:
        return False
    return w * rescued[0] + (1.0 - w) * rescued[1] < w * plan[0] + (1.0 - w) * plan[1]


@dataclasses.dataclass(frozen=True)
class Rescued:
    """A rescue search's plan that wins: its knots (N+2, n, 3) and coefficients (N+1, n, 6),
    its paper-model J, the note that says why it answered, and the search (its
    ``deadline_reached``: the request's allowed planning time cut it)."""

    knots: np.ndarray
    coefficients: np.ndarray
    objective: float
    note: str
    search: PsoResult


@dataclasses.dataclass(frozen=True)
class RescueSearch:
    """The rescue search of one planner: its scoring (its arm, the selection's checks) and its
    safeguards (the coupled check's ratios; the settings' blended-cost weight).  For a planner
    whose coupled check runs (the caller's condition)."""

    scoring: Scoring
    safeguards: Safeguards

    def run(self, req: PlanRequest, reason: RescueReason, seed: np.ndarray,
            plan: tuple[Scored | None, float | None], *, times: np.ndarray,
            coeffs_qc: np.ndarray, J_qc: float, deadline: float | None,
            label: str) -> Rescued | None:
        """Search from ``seed`` (N, n, 3) for the request whose network-path answer ``plan``
        is (its Scored, None where the quintic answered; its coupled J / J_qc from the coupled
        check, None where it did not run), ``label`` its candidate's name; the rescued plan
        if it passes the selection's checks and :func:`rescue_wins`, else None."""
        settings = self.safeguards.settings
        best, coupled_ratio = plan
        found = pso_search(self.scoring.arm, req.start, req.goal, req.duration, RESCUE_PSO,
                           seed=req.seed, initial=seed, deadline=deadline)
        Js, feasible, knots, coeffs = self.scoring.score(req, found.via_points[None],
                                                         with_qc=False)
        if not (feasible[0] and Js[0] <= J_qc and self.scoring.first_within_limits(
                np.ones(1, bool), Js, times, coeffs) is not None):
            return None
        paper = 1.0 if best is None else best.objective / J_qc
        rescued_paper = float(Js[0]) / J_qc
        # the coupled check's ratios (the plan's own, where its check did not measure it)
        extra = [] if best is None or coupled_ratio is not None else [best.coefficients]
        ratios, _ = self.safeguards.coupled_ratios(times, coeffs_qc,
                                                   np.stack([coeffs[0]] + extra))
        rescued = (rescued_paper, float(ratios[0]))
        before = (paper, 1.0 if best is None else
                  (coupled_ratio if coupled_ratio is not None else float(ratios[1])))
        if not rescue_wins(settings.pso.paper_weight, before, rescued):
            return None
        what = ("" if best is None else f" ({label} plan at {paper:.3f} x the quintic's J, "
                f"{before[1]:.3f} x on the coupled model)")
        seeded = "the network's proposal" if best is None else "it"
        note = (f"{reason.value}{what}: the rescue search seeded by {seeded} "
                f"({RESCUE_PSO.particles} particles x {RESCUE_PSO.iterations} iterations, "
                f"{RESCUE_PSO.polish_iterations} polish iterations) answered, at "
                f"{rescued[0]:.3f} x the quintic's J, {rescued[1]:.3f} x on the coupled model")
        return Rescued(knots[0], coeffs[0], float(Js[0]), note, found)
