"""The planner's quality, guarded by CI (issue 32, item 3): the shipped planner with the shipped
model plans two development sets, every plan is judged by the coupled simulator (RK4 at 0.1 ms,
the simulator node's stepper, itself checked against DOP853 below) and by the paper's model,
and the test fails when BPNN's mean suppression of J against the quintic falls below 90 % of
the figure documented for that set in docs/evaluation.md ("Quality guard"), or when any plan
rings more than its quintic under either model.

The sets: 10 goals of the paper domain (from rest at 0 in 1 s, development seed 2020) and 20
rest-to-rest requests of the general domain (development seed 2020, its stream 2): the requests
of ``flexarm evaluate --set development --seed 2020 --goals 10 --general 20``, whose figures the
table records.

To see the guard bite, run it against another planner setting, e.g. the network's first round
without refinement::

    FLEXARM_QUALITY_PLANNER='{"refine": 0, "blended_steps": 0}' pytest test/evaluation/test_quality_guard.py

(keyword arguments of :class:`flexarm_planner.planning.planner.Planner`).
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.evaluation.protocol import (DEVELOPMENT_SEED, evaluation_goals,
                                                 general_requests)
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.reference import simulate_reference
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.planning.planner import Planner

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
ARM = default_arm()
SIM_DT, MODEL_DT, T_AFTER = 1e-4, 1e-3, 1.0   # the evaluation's judges (flexarm evaluate)
SHARE = 0.90                                   # of the documented mean suppression
SETS = {"paper": 10, "general": 20}


def documented() -> dict[str, dict[str, float]]:
    """{set: {"paper": mean suppression, "coupled": ...}} from docs/evaluation.md's table."""
    text = (REPO / "docs" / "evaluation.md").read_text()
    rows = re.findall(r"^\| quality guard: (paper|general) .*?\| ([\d.]+) % \| ([\d.]+) % \|",
                      text, flags=re.M)
    assert {r[0] for r in rows} == set(SETS), "docs/evaluation.md lacks the quality guard table"
    return {r[0]: {"paper": float(r[1]) / 100, "coupled": float(r[2]) / 100} for r in rows}


def _requests(domain: str):
    if domain == "paper":
        goals = evaluation_goals(ARM, SETS["paper"], DEVELOPMENT_SEED)
        return np.zeros_like(goals), goals, np.ones(len(goals))
    return general_requests(ARM, SETS["general"], DEVELOPMENT_SEED)


def _judge(traj) -> dict[str, float]:
    return {"paper": paper_response(ARM, traj, dt=MODEL_DT, t_after=T_AFTER).J,
            "coupled": simulate(ARM, traj, dt=SIM_DT, t_after=T_AFTER,
                                record_every=10).J}


@pytest.fixture(scope="module")
def planned():
    settings = json.loads(os.environ.get("FLEXARM_QUALITY_PLANNER", "{}"))
    planner = Planner(ARM, model=REPO / "models" / "default.npz", **settings)
    out = {}
    for domain in SETS:
        rows = []
        for s, g, d in zip(*_requests(domain)):
            res = planner.plan(s, g, float(d), "bpnn")
            qc = planner.plan(s, g, float(d), "qc")
            rows.append((res, _judge(res.trajectory), _judge(qc.trajectory)))
        out[domain] = rows
    return out


@pytest.mark.parametrize("domain", list(SETS))
@pytest.mark.parametrize("model", ["paper", "coupled"])
def test_mean_suppression_at_least_90_percent_of_the_documented(planned, domain, model):
    rows = planned[domain]
    mean = float(np.mean([1.0 - plan[model] / qc[model] for _, plan, qc in rows]))
    floor = SHARE * documented()[domain][model]
    assert mean >= floor, (f"{domain} set, {model} model: BPNN's mean suppression "
                           f"{100 * mean:.1f} % is below {100 * floor:.1f} % (90 % of the "
                           f"documented {100 * documented()[domain][model]:.1f} %)")


@pytest.mark.parametrize("domain", list(SETS))
def test_no_plan_rings_more_than_its_quintic(planned, domain):
    worse = [(i, m, plan[m] / qc[m]) for i, (_, plan, qc) in enumerate(planned[domain])
             for m in ("paper", "coupled") if plan[m] > qc[m] * (1.0 + 1e-9)]
    assert not worse, f"plans worse than QC (request, model, J/J_qc): {worse}"


def test_the_coupled_judge_agrees_with_dop853(planned):
    # the judge's own accuracy: RK4 at 0.1 ms against adaptive DOP853 at tight tolerances,
    # both sampled at 1 ms, on the general set's first plan (a fast 3.5 rad move: the largest
    # integration error of the two sets' first plans); within 0.5 %, far below the guard's
    # 10 % margin
    res = planned["general"][0][0]
    rk4 = planned["general"][0][1]["coupled"]
    reference = simulate_reference(ARM, res.trajectory, dt=MODEL_DT, t_after=T_AFTER,
                                   rtol=1e-10, atol=1e-11).J
    assert rk4 == pytest.approx(reference, rel=5e-3)
