"""What a plan answers (:class:`PlanResult`): the trajectory, its predicted vibration, how the
request was answered (:class:`~flexarm_planner.planning.outcome.PlanOutcome`, the kept
:class:`~flexarm_planner.planning.candidates.Candidate`, warnings and note).  Made by
:class:`~flexarm_planner.planning.planner.Planner`; the service response is its fields
(:mod:`flexarm_planner.ros.conversions`).

No ROS imports.
"""
from __future__ import annotations

import dataclasses

from flexarm_planner.physics.cost import suppression
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.planning.candidates import QC_CANDIDATE, Candidate
from flexarm_planner.planning.outcome import PlanOutcome

__all__ = ["PlanResult"]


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
        outcome: how the request was answered, as data (:class:`~.outcome.PlanOutcome`; the
            note and the warnings say it in words).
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
    outcome: PlanOutcome = PlanOutcome.PLANNED

    @property
    def suppression(self) -> float:
        """1 - J / J_qc (:func:`flexarm_planner.physics.cost.suppression`; NaN without motion)."""
        return suppression(self.objective, self.objective_qc)

    def to_dict(self) -> dict:
        """The trajectory JSON plus objective, objective_qc, method, planning_time, warnings,
        candidate (its string), fallback, allowed_planning_time (null: no limit),
        deadline_reached, negligible_vibration, outcome (its name) and the candidate's fields
        (candidate_source, candidate_head, candidate_exemplar, candidate_scale,
        refinement_steps: :meth:`Candidate.fields`): the service's fields (the note is in the
        service's message)."""
        d = self.trajectory.to_dict()
        d.update(objective=self.objective, objective_qc=self.objective_qc, method=self.method,
                 planning_time=self.planning_time, warnings=list(self.warnings),
                 candidate=str(self.candidate), fallback=bool(self.fallback),
                 allowed_planning_time=self.allowed_planning_time,
                 deadline_reached=bool(self.deadline_reached),
                 negligible_vibration=bool(self.negligible_vibration),
                 outcome=PlanOutcome(self.outcome).name, **self.candidate.fields())
        return d
