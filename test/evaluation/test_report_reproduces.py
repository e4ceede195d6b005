"""The committed reports say where they came from, and a development report reproduces.

- ``report/development/`` (a development set: seed 2020, both sections, the quality guard's
  requests) belongs to the shipped model and to a clean commit; one goal of each section,
  planned and measured again here, gives the recorded numbers bit for bit, and its BPNN figures
  are the ones docs/evaluation.md's quality guard table gives.  A planner or model change
  regenerates it with the command in its provenance, never the final set.
- ``report/`` and ``report/general/`` (the final set) are only read: they are evaluated once,
  at the end of a stage (docs/evaluation.md); here they must be final-set reports with their
  provenance, whatever model made them.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from flexarm_planner.evaluation.protocol import (FINAL_SEED, RETIRED_FINAL_SEEDS,
                                                 EvaluationConfig, evaluate_goals,
                                                 evaluation_goals, general_requests)
from flexarm_planner.provenance import file_sha256
from flexarm_planner.resources import SOURCE_ROOT, default_model_path

DEVELOPMENT = SOURCE_ROOT / "report" / "development"
SECTIONS = {"paper": DEVELOPMENT / "results.json",
            "general": DEVELOPMENT / "general" / "results.json"}
FINAL = {"paper": SOURCE_ROOT / "report" / "results.json",
         "general": SOURCE_ROOT / "report" / "general" / "results.json"}
#: the methods replanned here (PSO is left out: seconds per goal; its plans are seeded and
#: compared bit for bit by test/planning/test_golden_plans.py)
QUICK = ("qc", "bpnn", "zv", "zvd", "zv_mm", "zvd_mm")


def _load(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module", params=list(SECTIONS))
def development(request):
    return request.param, _load(SECTIONS[request.param])


def test_development_report_is_of_the_shipped_model_and_a_clean_commit(development):
    section, report = development
    cfg, prov = report["config"], report["provenance"]
    assert cfg["goal_set"] == "development" and cfg["seed"] != FINAL_SEED
    assert cfg["domain"] == section
    assert prov["model_sha256"] == file_sha256(default_model_path()), \
        (f"report/development ({section}) was made with another model: regenerate it with "
         f"`{prov['command']}`")
    assert re.fullmatch(r"[0-9a-f]{40}", prov["git_commit"]), \
        f"the report was made from {prov['git_commit']!r}, not a clean commit"
    assert prov["command"].startswith("flexarm evaluate --set development")


def test_one_goal_of_each_section_is_reproduced(development):
    section, report = development
    d = dict(report["config"], model=str(default_model_path()), robustness=False,
             methods=[m for m in report["config"]["methods"] if m in QUICK])
    config = EvaluationConfig.from_dict(d)
    index = 1
    if section == "paper":
        goals = evaluation_goals(config.arm, config.goals, config.seed)
        np.testing.assert_array_equal(goals, np.asarray(report["goals"]))
        (again,) = evaluate_goals(config, [index])
    else:
        starts, goals, durations = general_requests(config.arm, config.goals, config.seed)
        np.testing.assert_array_equal(starts, np.asarray(report["starts"]))
        np.testing.assert_array_equal(durations, np.asarray(report["durations"]))
        (again,) = evaluate_goals(config, [index])
    stored = report["samples"][index]
    assert again["goal"] == stored["goal"] and again["start"] == stored["start"]
    assert set(config.methods) >= {"qc", "bpnn"}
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


def test_the_quality_guard_table_is_this_report(development):
    # docs/evaluation.md's quality guard figures (what test_quality_guard.py enforces) are the
    # BPNN means of this report, to the table's 0.1 %
    section, report = development
    text = (SOURCE_ROOT / "docs" / "evaluation.md").read_text()
    row = re.search(rf"^\| quality guard: {section} .*?\| ([\d.]+) % \| ([\d.]+) % \|", text,
                    flags=re.M)
    assert row, f"docs/evaluation.md has no quality guard row for the {section} set"
    bpnn = report["summary"]["bpnn"]
    assert float(row.group(1)) == round(100 * bpnn["paper"]["mean_suppression"], 1)
    assert float(row.group(2)) == round(100 * bpnn["coupled"]["mean_suppression"], 1)
    assert report["config"]["goals"] == {"paper": 10, "general": 20}[section]


@pytest.mark.parametrize("section", list(FINAL))
def test_final_reports_are_final_set_reports_with_provenance(section):
    report = _load(FINAL[section])
    cfg, prov = report["config"], report["provenance"]
    assert cfg["goal_set"] == "final"
    assert cfg["seed"] == FINAL_SEED or cfg["seed"] in RETIRED_FINAL_SEEDS
    if cfg["seed"] != FINAL_SEED:  # a retired final set: the README must not call it held out
        readme = (SOURCE_ROOT / "README.md").read_text()
        assert f"seed\n{cfg['seed']} was the final set" in readme or \
            f"seed {cfg['seed']} was the final set" in readme
    assert prov["command"].startswith("flexarm evaluate") and len(prov["git_commit"]) >= 40
    assert re.fullmatch(r"[0-9a-f]{64}", prov["model_sha256"])
