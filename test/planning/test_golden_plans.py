"""Plans match those recorded before the package restructuring (issue 12).

The recorded file comes from ``test/support/golden_plans.py`` run on the commit before the
move; the method, the kept candidate, the fallback flag and the warnings must match exactly,
every float of every knot, J and J_qc to float rounding (bit for bit on the recording CPU; on
another, numba's code for its instruction set rounds differently: ``plan_differences``).  One edit since, no number touched: the structured outcome
(issue 12) reports the request's method ("bpnn", not "bpnn+pso" or "qc" when a bpnn request
fell back) and a ``fallback`` key (true for the two fallbacks and the scaled-down correction).
Issue 18, no number touched either: the keys allowed_planning_time (null), deadline_reached
and negligible_vibration are added, and the zero motion (bpnn) is now answered with QC
at once as a negligible request: no false "worse than the quintic" warning, fallback false
(its trajectory, J and candidate unchanged).
Issue 13's coupled guard (2026-12-21) changed one plan: request 3 (bpnn to [-0.7, 1.3, 0.4] in
1 s), whose two paper-model steps the coupled model linearised about the motion predicts to
ring more than the quintic, takes one blended step on top ("network x0.5 +gn3", J 11.19 ->
14.26 under the paper model); with ``Planner(coupled_guard=False)`` all 9 match the record
before it.
The blended step by default (2026-12-21, evening: ``refine_model`` ``linearized``, 2 paper
steps + 1 blended step at 30 ms) changed requests 2, 3, 4 and 6, each now one step more
("+gn3"; paper J 1706.5 -> 1839.1, 14.26 -> 14.09, 7518.5 -> 7409.5, 767.3 -> 784.8: the
blended step trades paper J for the coupled model's); with ``Planner(refine_model="paper")``
all 9 matched the record before it.
Issue 30 (outcomes as data), no number touched: the keys outcome (PLANNED, NEGLIGIBLE_VIBRATION
for the zero motion, OUTSIDE_DOMAIN for the 3 s move) and the candidate's fields
candidate_source, candidate_head, candidate_exemplar, candidate_scale and refinement_steps are
added to every record (the other values bit for bit those replanned before the change).
"""
import json

import pytest

from support.golden_plans import (FALLBACK, GOLDEN, PSO, REQUESTS, ROOT, plan_all,
                                  plan_differences)
from flexarm_planner.physics.arm import load_arm
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings


@pytest.fixture(scope="module")
def replanned():
    arm = load_arm(ROOT / "config" / "arm.yaml")
    planner = Planner(arm, model=ROOT / "models" / "default.npz", pso=PsoSettings(**PSO),
                      fallback_pso=PsoSettings(**FALLBACK))
    return plan_all(planner)


@pytest.mark.parametrize("index", range(len(REQUESTS)))
def test_plan_matches_the_recorded_one(replanned, index):
    recorded = json.loads(GOLDEN.read_text())
    assert len(recorded) == len(REQUESTS)
    assert plan_differences(replanned[index], recorded[index]) == [], REQUESTS[index]


def test_a_changed_plan_is_told_apart_from_rounding():
    recorded = json.loads(GOLDEN.read_text())[8]          # the pso plan
    rounded = json.loads(json.dumps(recorded))
    rounded["objective"] *= 1 + 1e-9
    rounded["points"][1]["positions"][0] += 4e-9
    assert plan_differences(rounded, recorded) == []
    moved = json.loads(json.dumps(recorded))
    moved["points"][1]["positions"][0] += 1e-5             # far below any real step
    assert plan_differences(moved, recorded) == ["plan.points[1].positions[0]: "
                                                 f"{moved['points'][1]['positions'][0]!r} != "
                                                 f"{recorded['points'][1]['positions'][0]!r}"]
    relabelled = dict(recorded, candidate="qc")
    assert plan_differences(relabelled, recorded) == [f"plan.candidate: 'qc' != "
                                                      f"{recorded['candidate']!r}"]
