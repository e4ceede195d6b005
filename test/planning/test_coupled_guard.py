"""The coupled guard (issue 13: "never worse than QC on any request"): the paper model's
refinement steps can make a plan that the paper model calls calm ring more than its quintic on
the coupled arm.  The guard checks each bpnn plan under the coupled model linearised about it
and replaces the ones it catches.  Judged here by an independent computation
(support.coupled_judge.coupled_J: the coupled model, which the simulator integrates, written out
and integrated by scipy's DOP853), not the linearisation the guard uses.

The requests are general development requests of seed 2020 (`general_requests(arm, 200,
2020)`, indices in the names), written out."""
from __future__ import annotations

import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import rest_state
# the guard lives in planning.safeguards, the steps it takes and the linearised model's J in
# planning.refinement (since planner.py's split): patched there
from flexarm_planner.planning import safeguards
from flexarm_planner.planning.planner import CandidateSource, PlanOutcome, Planner
from flexarm_planner.planning.refinement import Refinement
from flexarm_planner.planning.settings import LINEAR_STEP
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.resources import default_model_path
from support.coupled_judge import calmed, coupled_J, coupled_J_qc

ARM = default_arm()
#: a 1.7 s move that rings 3.1 x more than its quintic on the coupled model without the guard
RINGING = ([-1.0503, 1.9595, -0.2941], [0.1442, 0.5576, -2.017], 1.707)      # request 44
#: a fast one (0.81 s, 1.8 x) the guard's blended steps rescue
RESCUED = ([-1.0868, 1.536, -1.7227], [0.8821, -0.0959, -0.1334], 0.812)     # request 118
#: 0.51 s, 1.09 x: the linearisation's steps find no calm plan near it, the quintic answers
TO_QC = ([-1.6494, 1.9125, -1.2863], [-0.1362, -0.6839, 0.2115], 0.508)      # request 142
#: 1.4 s, 3.0 x QC's coupled J without the guard; its first-round candidate is calm
UNREFINED = ([-1.5421, -1.1658, -0.8036], [1.1234, 0.4717, -0.4636], 1.424)   # request 81
#: (the requests were chosen for the 8-head model and 5 paper steps, each length tried in
#: turn, 2026-12-22's second session; those of 3 steps and of the one-head model no longer
#: show each case)
#: the guard's check passes: the plan stands as it is
CALM = ([0.6491, -1.5979, 1.0884], [2.3184, 1.8788, -1.3771], 1.185)         # request 0


@pytest.fixture(scope="module")
def planners():
    model = default_model_path()
    # the rescue search off in both: these tests are of the guard alone (test_rescue.py)
    return (Planner(ARM, model=model, refine_model="paper", rescue=False),
            Planner(ARM, model=model, refine_model="paper", coupled_guard=False, rescue=False))


@pytest.mark.parametrize("request_", [RINGING, RESCUED], ids=["ringing", "rescued"])
def test_a_plan_that_rings_more_than_qc_on_the_coupled_arm_is_replaced_by_a_calmer_one(
        planners, request_):
    before, res = calmed(*planners, request_)              # what the guard is for
    assert res.outcome is PlanOutcome.GUARD_REFINED and before.outcome is PlanOutcome.PLANNED
    taken = res.candidate.refined - before.candidate.refined
    assert res.note.endswith(f"refined on the blended cost with the linearised model instead "
                             f"({taken} step{'s' if taken > 1 else ''})")
    # the blended steps came on top, at most GUARD_RESCUE_STEPS of them
    assert (before.candidate.refined < res.candidate.refined
            <= before.candidate.refined + safeguards.GUARD_RESCUE_STEPS)
    assert not res.warnings and not res.fallback  # (calmed: not the quintic either)


def test_with_no_calm_plan_near_it_the_quintic_answers_with_a_note(planners):
    """On this large fast move the network's plan (no paper step lowered its J) rings more
    than the quintic on the coupled arm, the blended step finds nothing calmer and there is no
    unrefined plan to go back to: the quintic answers.  (The guard is only as right as the
    linearisation: with the one-head model 2 of 200 development requests were false alarms,
    docs/planning.md.)"""
    guarded, unguarded = planners
    assert coupled_J(unguarded.plan(*TO_QC, "bpnn").trajectory) > coupled_J_qc(TO_QC)
    res = guarded.plan(*TO_QC, "bpnn")
    start, goal, T = TO_QC
    assert res.trajectory == qc_trajectory(rest_state(start), rest_state(goal), T)
    assert res.candidate.source is CandidateSource.QC and res.objective == res.objective_qc
    assert res.outcome is PlanOutcome.QC_RINGS_MORE
    assert res.note.startswith("the coupled guard: ")
    assert not res.warnings and not res.fallback


def test_without_the_blended_steps_the_unrefined_candidate_answers_when_it_is_calm(
        planners, monkeypatch):
    """If the rescue finds no step, the first-round candidate the paper steps started from
    answers, when the linearisation calls it calmer than QC (the paper steps made it ring)."""
    guarded, unguarded = planners
    original = Refinement.refine_steps

    def paper_steps_only(self, req, best, t0, J_qc, coeffs_qc, *, linear, steps=None,
                         linear_step=None, path=None):
        if linear:  # the rescue finds no step: the point it starts from, never calm
            return best, None
        return original(self, req, best, t0, J_qc, coeffs_qc, linear=linear, steps=steps,
                        linear_step=linear_step, path=path)

    monkeypatch.setattr(Refinement, "refine_steps", paper_steps_only)
    before = unguarded.plan(*UNREFINED, "bpnn")
    assert coupled_J(before.trajectory) > coupled_J_qc(UNREFINED)
    res = guarded.plan(*UNREFINED, "bpnn")
    assert res.candidate.refined == 0 and before.candidate.refined > 0
    assert res.candidate.source is before.candidate.source is CandidateSource.NETWORK
    assert res.outcome is PlanOutcome.GUARD_UNREFINED
    assert f"answered with the unrefined {res.candidate} plan" in res.note
    assert coupled_J(res.trajectory) < coupled_J_qc(UNREFINED)
    assert not res.warnings and not res.fallback


def test_a_calm_plan_passes_the_guard_unchanged(planners):
    guarded, unguarded = planners
    res, before = guarded.plan(*CALM, "bpnn"), unguarded.plan(*CALM, "bpnn")
    assert res.note == "" and res.trajectory == before.trajectory
    assert res.outcome is before.outcome is PlanOutcome.PLANNED
    assert res.candidate == before.candidate and res.objective == before.objective


def test_the_linearised_refinement_needs_no_guard(monkeypatch):
    """refine_model linearized: its own steps check the linearised model; the guard is not run
    (and the plan is the one the blended steps make)."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the guard ran")

    monkeypatch.setattr(safeguards.Safeguards, "coupled_guard", forbidden)
    linear = Planner(ARM, model=default_model_path(), refine_model="linearized")
    assert not linear.coupled_guard  # (the node's ready line says "coupled guard off")
    res = linear.plan(*RINGING, "bpnn")
    assert res.note == "" and coupled_J(res.trajectory) < coupled_J_qc(RINGING)


def test_the_guard_costs_one_coarse_linearised_run_of_plan_and_quintic(planners, monkeypatch):
    """A calm plan costs the guard one kernel call of two trajectories at GUARD_STEP."""
    guarded, _ = planners
    calls = []
    original = Refinement.linear_J

    def counting(self, req, times, coeffs, step):
        calls.append((len(coeffs), step))
        return original(self, req, times, coeffs, step)

    monkeypatch.setattr(Refinement, "linear_J", counting)
    guarded.plan(*CALM, "bpnn")
    assert calls == [(2, safeguards.GUARD_STEP)]
    assert safeguards.GUARD_STEP > max(LINEAR_STEP, safeguards.GUARD_RESCUE_STEP)
