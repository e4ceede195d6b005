"""Plans are bit-identical to those recorded before the package restructuring (issue 12).

The recorded file comes from ``test/support/golden_plans.py`` run on the commit before the
move; every float of every knot, J and J_qc, the method, the kept candidate, the fallback flag
and the warnings must match.  One edit since, no number touched: the structured outcome
(issue 12) reports the request's method ("bpnn", not "bpnn+pso" or "qc" when a bpnn request
fell back) and a ``fallback`` key (true for the two fallbacks and the scaled-down correction).
"""
import json

import pytest

from support.golden_plans import FALLBACK, GOLDEN, PSO, REQUESTS, ROOT, plan_all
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
def test_plan_is_bit_identical_to_the_recorded_one(replanned, index):
    recorded = json.loads(GOLDEN.read_text())
    assert len(recorded) == len(REQUESTS)
    assert replanned[index] == recorded[index], REQUESTS[index]
