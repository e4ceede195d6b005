"""The worst requests of a family and why (issue 34, item 3): where BPNN's answer falls furthest
below PSO's on the same request, which part of the planner is to blame.

:func:`worst_requests` ranks a family's evaluated requests by the gap between PSO's and BPNN's
suppression (the mean of the paper-model and coupled gaps, from ``flexarm evaluate``'s
results.json samples); :func:`diagnose` replans one of them and names the first cause that
applies (:class:`Cause`):

1. ``RESCUE``: the network path's answer was poor and the rescue search answered
   (:mod:`flexarm_planner.planning.rescue`, outcome SEARCHED), still short of PSO: its budget
   is a short search's;
   ``SAFETY_NET``: else, the plan is not the refinement's own (the coupled check stepped
   back, the guard or QC answered: its outcome is not PLANNED);
2. ``MODEL``: BPNN is within :data:`MODEL_TOLERANCE` of PSO under the paper model (or above
   it) and the gap is the coupled model's alone: the refinement found the paper model's
   optimum, which rings on the coupled arm;
3. ``LIMITS``: PSO's via-points lie within :data:`~flexarm_planner.physics.box.BOX_MARGIN` of a
   joint limit, where the box map bends the network's corrections and the refinement's steps;
4. ``REFINEMENT``: :data:`MORE_STEPS` times the refinement's steps from the same start close at
   least half of the gap under the paper model (the refinement stopped early);
5. ``PROPOSAL``: none of these: the refinement converged, from the network's proposal, in
   another basin than PSO's.

Figures are the planner's (paper model, its ``dt``) for the diagnosis, and the evaluation's
(paper model at 1 ms, coupled simulator at 0.1 ms) for the ranking.  Pure: no ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum
from typing import Any, Sequence

import numpy as np

from flexarm_planner.physics.box import BOX_MARGIN
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.outcome import PlanOutcome
from flexarm_planner.planning.planner import Planner

__all__ = ["Cause", "WorstRequest", "MORE_STEPS", "MODEL_TOLERANCE", "worst_requests",
           "diagnose"]

#: How many times the planner's refinement steps the REFINEMENT test grants.
MORE_STEPS = 4
#: BPNN this close to PSO under the paper model (suppression, 0.02 = 2 points) puts the gap on
#: the coupled model (the MODEL cause).
MODEL_TOLERANCE = 0.02


class Cause(enum.Enum):
    """Why a request's BPNN answer falls below PSO's (the module docstring's order)."""
    RESCUE = "rescue search"
    SAFETY_NET = "safety net"
    MODEL = "paper model's optimum"
    LIMITS = "limits"
    REFINEMENT = "refinement"
    PROPOSAL = "proposal"


@dataclasses.dataclass(frozen=True)
class WorstRequest:
    """One ranked request: its index in the family's set, start and goal (n,) rad, duration s,
    BPNN's and PSO's suppression (paper, coupled), BPNN's candidate, and PSO's via-points
    (N, n, 3)."""

    index: int
    start: np.ndarray
    goal: np.ndarray
    duration: float
    bpnn: tuple[float, float]
    pso: tuple[float, float]
    candidate: str
    pso_via_points: np.ndarray

    @property
    def gap(self) -> float:
        """PSO's suppression minus BPNN's, the mean of the two models' gaps."""
        return 0.5 * ((self.pso[0] - self.bpnn[0]) + (self.pso[1] - self.bpnn[1]))


def _suppression(method: dict[str, Any]) -> tuple[float, float]:
    s = method["suppression"]
    return float(s["paper"]), float(s["coupled"])


def worst_requests(samples: Sequence[dict[str, Any]], count: int | None = 10,
                   reference: Sequence[dict[str, Any]] | None = None) -> list[WorstRequest]:
    """The ``count`` requests (None: all) of ``samples`` (results.json's, with method
    ``bpnn``) with the largest gap to PSO, largest first; PSO's figures from ``reference`` (the
    samples of a run on the same requests, None: ``samples`` themselves).  Raises ValueError when a sample has
    no feasible bpnn or pso answer, or the reference's requests differ."""
    reference = samples if reference is None else reference
    if len(reference) != len(samples):
        raise ValueError(f"the reference has {len(reference)} requests, the run {len(samples)}")
    rows = []
    for s, r in zip(samples, reference):
        if not (np.allclose(s["start"], r["start"]) and np.allclose(s["goal"], r["goal"])
                and abs(s["duration"] - r["duration"]) < 1e-12):
            raise ValueError(f"request {s['index']} differs from the reference's")
        b, p = s["methods"].get("bpnn"), r["methods"].get("pso")
        if not (b and p and b.get("feasible") and p.get("feasible")):
            raise ValueError(f"request {s['index']} has no feasible bpnn and pso answers")
        knots = np.asarray(p["trajectory"]["knots"], dtype=float)
        rows.append(WorstRequest(int(s["index"]), np.asarray(s["start"], float),
                                 np.asarray(s["goal"], float), float(s["duration"]),
                                 _suppression(b), _suppression(p), str(b["candidate"]),
                                 knots[1:-1]))
    rows.sort(key=lambda w: -w.gap)
    return rows if count is None else rows[:count]


def diagnose(planner: Planner, worst: WorstRequest) -> tuple[Cause, str]:
    """The cause of ``worst``'s gap (the module docstring's rules) and a one-line detail, from
    replanning it with ``planner`` (a bpnn planner with its model)."""
    arm = planner.arm
    start, goal = rest_state(worst.start), rest_state(worst.goal)
    req = planner.request(start, goal, worst.duration, "bpnn")
    res = planner.plan_request(req)
    supp = 1.0 - res.objective / res.objective_qc
    J_pso = float(planner.scoring.score(req, worst.pso_via_points[None])[0][1])
    supp_pso = 1.0 - J_pso / res.objective_qc
    figures = f"planner's J: bpnn {100 * supp:.1f} %, pso {100 * supp_pso:.1f} % (paper)"
    if res.outcome is PlanOutcome.SEARCHED:
        return Cause.RESCUE, f"{res.note}; " + figures
    if res.outcome is not PlanOutcome.PLANNED:
        return Cause.SAFETY_NET, f"{res.outcome.name.lower()}: {res.note or res.warnings}; " + figures
    if worst.bpnn[0] >= worst.pso[0] - MODEL_TOLERANCE and worst.bpnn[1] < worst.pso[1]:
        return Cause.MODEL, (f"paper model {100 * worst.bpnn[0]:.1f} % against PSO's "
                             f"{100 * worst.pso[0]:.1f} %, coupled {100 * worst.bpnn[1]:.1f} % "
                             f"against {100 * worst.pso[1]:.1f} %; " + figures)
    pos = worst.pso_via_points[..., 0]
    room = np.minimum(pos - arm.lower, arm.upper - pos)
    if float(room.min()) < BOX_MARGIN:
        v, j = np.unravel_index(int(np.argmin(room)), room.shape)
        return Cause.LIMITS, (f"PSO's via-point {v + 1} of joint {j + 1} is {room.min():.3f} rad "
                              f"from its limit; " + figures)
    more = Planner(arm, planner.model, settings=planner.settings.replace(
        refine=MORE_STEPS * planner.settings.refine,
        blended_steps=MORE_STEPS * planner.settings.blended_steps))
    res_more = more.plan(start, goal, worst.duration, "bpnn")
    supp_more = 1.0 - res_more.objective / res_more.objective_qc
    if supp_more - supp >= 0.5 * (supp_pso - supp) > 0.0:
        return Cause.REFINEMENT, (f"{MORE_STEPS} x the steps reach {100 * supp_more:.1f} %; "
                                  + figures)
    return Cause.PROPOSAL, (f"from {res.candidate}; {MORE_STEPS} x the steps reach "
                            f"{100 * supp_more:.1f} %; " + figures)
