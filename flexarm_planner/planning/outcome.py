"""How a plan was answered, as data (:class:`PlanOutcome`): ``PlanResult.outcome`` and the
PlanTrajectory service's ``outcome`` (its ``OUTCOME_*`` constants have these names and values;
test/ros/test_ros_conversions.py checks that they agree).

Every answer has exactly one outcome.  Where several apply (a ``bpnn`` request outside the
model's domain whose search the deadline cut, and whose correction was then scaled down), the
one of the highest value is reported: the values are ordered so that each names the last step
that decided the answer.  ``deadline_reached``, ``negligible_vibration`` and ``fallback`` stay
flags of their own on the result (and the response); ``fallback`` is a function of the outcome
(:attr:`PlanOutcome.fallback`).

No ROS imports.
"""
from __future__ import annotations

import enum

from flexarm_planner.planning.candidates import Proposal, Scored

__all__ = ["PlanOutcome", "plan_outcome"]


class PlanOutcome(enum.IntEnum):
    """How a plan was answered; where it is set: :mod:`flexarm_planner.planning.planner`
    (``Planner._qc_result``, ``_negligible_result``, ``_select``, ``_rescued``)."""

    #: the method's own answer: ``qc``'s quintic, ``pso``'s search run to its end, ``bpnn``'s
    #: first-round candidate (the network, one of its heads or an exemplar), refined and passed
    #: by the coupled check or guard
    PLANNED = 0
    #: the quintic's vibration was negligible (``negligible_vibration``): the quintic answered
    #: at once, no search; not a fallback
    NEGLIGIBLE_VIBRATION = 1
    #: the allowed planning time stopped the search (``pso``'s; ``deadline_reached``, a
    #: warning): its best so far answered
    DEADLINE_CUT = 2
    #: ``bpnn`` outside the model's training domain: the short PSO search seeded by the network
    #: answered (``fallback``, a warning; the deadline may have cut it: ``deadline_reached``)
    OUTSIDE_DOMAIN = 3
    #: no first-round candidate was feasible and no worse than the quintic: the correction
    #: scaled towards X0 answered (the selection's later rounds; ``fallback``, a warning)
    SCALED_CORRECTION = 4
    #: no candidate was feasible and no worse than the quintic, also scaled down: the quintic
    #: answered (``fallback``, a warning)
    QC_NOT_BEATEN = 5
    #: the selection's later round answered a scaled-down correction (never refined) that the
    #: coupled check finds to ring more than the quintic on the coupled model: the quintic
    #: answered (``fallback``, a warning; ``note`` says why)
    QC_SCALED_RINGS_MORE = 6
    #: the refined plan rings more than the quintic on the coupled arm, and so does every
    #: calmer candidate tried (the coupled check: the refinement's earlier steps; the coupled
    #: guard: its rescue and the unrefined candidate): the quintic answered, not a fallback
    #: (``note`` says why)
    QC_RINGS_MORE = 7
    #: the coupled check: the refined plan rings more than the quintic on the coupled model, an
    #: earlier refinement step that does not answered (``note``)
    CHECK_EARLIER_STEP = 8
    #: the coupled guard (``refine_model`` ``paper``) caught the plan: refined on the blended
    #: cost with the linearised coupled model instead (``note``)
    GUARD_REFINED = 9
    #: the coupled guard caught the refined plan: its unrefined first-round candidate answered
    #: (``note``)
    GUARD_UNREFINED = 10
    #: the network path's answer was poor (the quintic, a stalled refinement, or a plan the
    #: coupled check measured far above the paper model's figure): the rescue search seeded by
    #: it answered, a better plan on the blended cost (``note``; :mod:`.rescue`); not a
    #: fallback
    SEARCHED = 11

    @property
    def fallback(self) -> bool:
        """Whether a fallback answered (``PlanResult.fallback`` is this): outside the model's
        domain, a scaled-down correction, or the quintic in place of those."""
        return self in _FALLBACKS


_FALLBACKS = frozenset({PlanOutcome.OUTSIDE_DOMAIN, PlanOutcome.SCALED_CORRECTION,
                        PlanOutcome.QC_NOT_BEATEN, PlanOutcome.QC_SCALED_RINGS_MORE})


def plan_outcome(proposal: Proposal, r: int, note: str, best: Scored,
                 unrefined: Scored | None, guarded: bool) -> PlanOutcome:
    """The outcome of a plan the selection answered with ``best`` in round ``r``: a later
    round's scaled correction; else, where a safeguard replaced the plan (``note``: its
    verdict, "" when the plan stood), the coupled guard's (``guarded``: the guard ran, not
    the coupled check; its unrefined candidate when ``best`` is ``unrefined`` itself, else
    its blended rescue) or the coupled check's earlier step; else the proposal's own: the
    seeded PSO of a request outside the model's domain (``proposal.fallback``), a search the
    deadline cut, or the method's plan."""
    if r > 0:
        return PlanOutcome.SCALED_CORRECTION
    if note:
        if not guarded:
            return PlanOutcome.CHECK_EARLIER_STEP
        return (PlanOutcome.GUARD_UNREFINED if best is unrefined
                else PlanOutcome.GUARD_REFINED)
    if proposal.fallback:
        return PlanOutcome.OUTSIDE_DOMAIN
    if proposal.deadline_reached:
        return PlanOutcome.DEADLINE_CUT
    return PlanOutcome.PLANNED
