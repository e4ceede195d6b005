"""The rescue search (issue 34, item 3): when the network path's answer is poor, a short PSO
search seeded by it answers where it is better, judged by an independent computation (the
coupled simulator at 0.1 ms, the paper model by DOP853)."""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.evaluation.families import RequestFamily, family_requests
from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.planning.candidates import CandidateSource
from flexarm_planner.planning.outcome import PlanOutcome
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.rescue import (RESCUE_DISAGREEMENT, RESCUE_RATIO, RescueReason,
                                             rescue_reason, rescue_wins)
from flexarm_planner.resources import default_model_path
from support.independent import paper_J

ARM = default_arm()
BUDGET = 7  # refine 5 + blended 2


# ---------------------------------------------------------------------------- when to rescue

def test_a_quintic_answer_is_rescued():
    assert rescue_reason(True, 1.0, None, 0, BUDGET) is RescueReason.QC_ANSWERED


@pytest.mark.parametrize("paper, coupled", [(RESCUE_RATIO, 0.1), (0.1, RESCUE_RATIO),
                                            (0.9, None)])
def test_a_poor_plan_whose_refinement_stalled_is_rescued(paper, coupled):
    assert rescue_reason(False, paper, coupled, 2, BUDGET) is RescueReason.STALLED


def test_a_poor_plan_that_took_every_step_is_left_as_it_is():
    """A refinement that used its whole budget converged where it is: the rescue search rarely
    improves on that (docs/planning.md), unless the models disagree."""
    assert rescue_reason(False, 0.6, 0.7, BUDGET, BUDGET) is None


def test_a_plan_the_coupled_model_puts_far_above_the_paper_model_is_rescued():
    paper = 0.1
    coupled = max(RESCUE_RATIO, RESCUE_DISAGREEMENT * paper) + 0.01
    assert rescue_reason(False, paper, coupled, BUDGET, BUDGET) is RescueReason.MODELS_DISAGREE
    # the same coupled ratio with a paper ratio it does not exceed twice: no disagreement
    assert rescue_reason(False, coupled / 1.5, coupled, BUDGET, BUDGET) is None


def test_a_good_plan_is_never_rescued():
    assert rescue_reason(False, RESCUE_RATIO * 0.99, RESCUE_RATIO * 0.99, 1, BUDGET) is None


def test_the_rescued_plan_wins_on_the_blended_cost_and_only_if_it_does_not_ring_more():
    w = 0.6
    assert rescue_wins(w, (0.8, 0.9), (0.3, 0.4))
    assert rescue_wins(w, (0.6, 0.9), (0.65, 0.3))      # a little worse on paper, far calmer
    assert not rescue_wins(w, (0.3, 0.4), (0.35, 0.45))  # worse on both
    assert not rescue_wins(w, (1.0, 1.0), (0.1, 1.01))   # rings more than the quintic


# ---------------------------------------------------------------------------- in the planner

@pytest.fixture(scope="module")
def at_limit():
    """The at_limit development family's requests 21 and 55: a refinement from the quintic that
    stalled after one step, and a plan the coupled check replaced by the quintic."""
    S, G, T = family_requests(ARM, RequestFamily.AT_LIMIT, 56, DEVELOPMENT_SEED)
    return [(S[i], G[i], T[i]) for i in (21, 55)]


@pytest.fixture(scope="module")
def planners():
    return (Planner(ARM, default_model_path()),
            Planner(ARM, default_model_path(), rescue=False))


@pytest.mark.slow
@pytest.mark.parametrize("which, reason", [(0, RescueReason.STALLED),
                                           (1, RescueReason.QC_ANSWERED)])
def test_rescued_plans_vibrate_far_less_on_the_coupled_arm(planners, at_limit, which, reason):
    rescued, plain = planners
    start, goal, T = at_limit[which]
    res, before = rescued.plan(start, goal, T), plain.plan(start, goal, T)
    assert before.outcome is not PlanOutcome.SEARCHED
    assert res.outcome is PlanOutcome.SEARCHED and not res.fallback and not res.warnings
    assert res.candidate.source is CandidateSource.PSO and res.method == "bpnn"
    assert res.note.startswith(reason.value)
    qc = qc_trajectory(res.trajectory.knots[0], res.trajectory.knots[-1], T)
    judge = [simulate(ARM, tr, dt=1e-4).J for tr in (qc, before.trajectory, res.trajectory)]
    assert judge[2] < 0.5 * judge[1] and judge[2] < 0.5 * judge[0]
    assert paper_J(ARM, res.trajectory) < paper_J(ARM, before.trajectory)
    q, _, _ = res.trajectory.at_time(np.linspace(0.0, T, 4001))  # inside the joint limits
    assert np.all(q >= ARM.lower - 1e-9) and np.all(q <= ARM.upper + 1e-9)


@pytest.mark.slow
def test_a_rescued_scaled_correction_carries_its_warning_in_the_note_not_as_a_warning(planners):
    """The at_limit request 22: the network's correction was scaled down (a fallback with its
    warning); the rescue search's plan answers, no fallback, and the note keeps what the
    network path said."""
    rescued, plain = planners
    S, G, T = family_requests(ARM, RequestFamily.AT_LIMIT, 23, DEVELOPMENT_SEED)
    before = plain.plan(S[22], G[22], T[22])
    res = rescued.plan(S[22], G[22], T[22])
    assert before.outcome is PlanOutcome.SCALED_CORRECTION and before.warnings
    assert res.outcome is PlanOutcome.SEARCHED and not res.fallback and res.warnings == []
    assert before.warnings[0] in res.note


@pytest.mark.slow
def test_without_the_rescue_the_network_path_answers_as_it_did(planners, at_limit):
    _, plain = planners
    start, goal, T = at_limit[1]
    res = plain.plan(start, goal, T)
    assert res.outcome is PlanOutcome.QC_RINGS_MORE
    assert res.candidate.source is CandidateSource.QC


@pytest.mark.slow
def test_the_allowed_planning_time_bounds_the_rescue(planners, at_limit):
    """The rescue search is anytime: a request's allowed planning time cuts it (a full rescue
    of this request takes longer), and the answer is still no worse than the quintic."""
    rescued, _ = planners
    start, goal, T = at_limit[1]
    res = rescued.plan(start, goal, T, allowed_planning_time=0.3)
    assert res.planning_time < 0.3 + 0.05
    qc = qc_trajectory(res.trajectory.knots[0], res.trajectory.knots[-1], T)
    assert paper_J(ARM, res.trajectory) <= paper_J(ARM, qc) * (1 + 5e-3)


@pytest.mark.slow
def test_no_rescue_without_the_coupled_check_to_judge_it():
    """With the paper refinement (the coupled guard, no coupled check) the rescue search does
    not run, nothing would judge its plan on the coupled model: the at_limit request 29, whose
    answer there is the quintic (QC_NOT_BEATEN: a reason to rescue, and a rescue search would
    win on it), stays so."""
    S, G, T = family_requests(ARM, RequestFamily.AT_LIMIT, 30, DEVELOPMENT_SEED)
    res = Planner(ARM, default_model_path(), refine_model="paper").plan(S[29], G[29], T[29])
    assert res.outcome is PlanOutcome.QC_NOT_BEATEN
