"""The committed report (report/results.json) belongs to the shipped model and the final set,
and one of its goals, planned and measured again here, gives the recorded numbers."""
from __future__ import annotations

import json

import numpy as np
import pytest

from flexarm_planner.evaluation.protocol import (FINAL_SEED, EvaluationConfig, evaluate_goals,
                                                 evaluation_goals)
from flexarm_planner.provenance import file_sha256
from flexarm_planner.resources import SOURCE_ROOT, default_model_path

RESULTS = SOURCE_ROOT / "report" / "results.json"
#: the methods replanned here (PSO is left out: seconds per goal; its plans are seeded and
#: compared bit for bit by test/planning/test_golden_plans.py)
QUICK = ("qc", "bpnn", "zv", "zvd", "zv_mm", "zvd_mm")


@pytest.fixture(scope="module")
def report():
    return json.loads(RESULTS.read_text())


def test_report_is_of_the_shipped_model_on_the_final_set(report):
    cfg, prov = report["config"], report["provenance"]
    assert prov["model_sha256"] == file_sha256(default_model_path()), \
        "report/results.json was made with another model: regenerate it (README, Results)"
    assert cfg["goal_set"] == "final" and cfg["seed"] == FINAL_SEED
    assert prov["command"].startswith("flexarm evaluate") and len(prov["git_commit"]) >= 40
    assert report["held_out"]["model"]["requests"] == 943
    assert report["held_out"]["model"]["min_distance"] > report["held_out"]["tolerance"]


def test_one_goal_of_the_report_is_reproduced(report):
    d = dict(report["config"], model=str(default_model_path()), robustness=False,
             methods=[m for m in report["config"]["methods"] if m in QUICK])
    config = EvaluationConfig.from_dict(d)
    index = 1
    goals = evaluation_goals(config.arm, config.goals, config.seed)
    np.testing.assert_array_equal(goals, np.asarray(report["goals"]))
    (again,) = evaluate_goals(config, [index])
    stored = report["samples"][index]
    assert again["goal"] == stored["goal"]
    for m in config.methods:
        a, b = again["methods"][m], stored["methods"][m]
        assert a["feasible"] == b["feasible"], m
        if not a["feasible"]:
            continue
        assert a["method_used"] == b["method_used"] and a.get("candidate") == b.get("candidate"), m
        np.testing.assert_allclose(a["trajectory"]["knots"], b["trajectory"]["knots"],
                                   rtol=1e-9, atol=1e-12, err_msg=m)
        for mod in ("paper", "coupled"):
            for key in ("J", "V_end", "residual_amplitude", "peak_end_effector_deflection"):
                assert a[mod][key] == pytest.approx(b[mod][key], rel=1e-9), (m, mod, key)
