"""`flexarm evaluate` end to end on 3 goals with a short PSO and a tiny BPNN (issue 7)."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from flexarm_planner import cli
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.bpnn import train_bpnn
from flexarm_planner.evaluation.protocol import (EVAL_SEED, EvaluationConfig, evaluation_goals,
                                        run_evaluation)
from flexarm_planner.planning.pso import PsoSettings, pso_search
from flexarm_planner.evaluation.report import figure_names
from flexarm_planner.physics.trajectory import rest_state

SHORT = PsoSettings(particles=10, iterations=5, polish_iterations=5)


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A tiny BPNN trained on 6 short PSO searches, its loss CSV beside it."""
    arm = default_arm()
    rng = np.random.default_rng(123)
    goals = rng.uniform(arm.lower, arm.upper, size=(6, arm.n))
    starts = np.stack([rest_state(np.zeros(arm.n))] * len(goals))
    ends = np.stack([rest_state(g) for g in goals])
    via = np.stack([pso_search(arm, s, g, 1.0, SHORT, seed=i).via_points
                    for i, (s, g) in enumerate(zip(starts, ends))])
    box = np.stack([arm.lower, np.zeros(arm.n), np.zeros(arm.n)], -1), \
        np.stack([arm.upper, np.zeros(arm.n), np.zeros(arm.n)], -1)
    domain = {"start_lower": np.zeros((arm.n, 3)), "start_upper": np.zeros((arm.n, 3)),
              "goal_lower": box[0], "goal_upper": box[1],
              "duration_lower": 1.0, "duration_upper": 1.0}
    model, hist = train_bpnn(arm, starts, ends, np.ones(len(goals)), via, hidden=8, epochs=20,
                             domain=domain, validation_fraction=0.34)
    d = tmp_path_factory.mktemp("model")
    path = d / "tiny.npz"
    model.save(path)
    with open(d / "tiny_loss.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["epoch", "train_loss", "val_loss"])
        for i, (a, b) in enumerate(zip(hist["train"], hist["val"])):
            w.writerow([i + 1, a, b])
    return path


def test_goals_are_held_out_and_seeded():
    arm = default_arm()
    g = evaluation_goals(arm, 20)
    assert g.shape == (20, 3)
    np.testing.assert_array_equal(g, evaluation_goals(arm, 20, EVAL_SEED))
    assert np.all(g >= arm.lower) and np.all(g <= arm.upper)
    with pytest.raises(ValueError, match="trainer"):
        evaluation_goals(arm, 5, seed=0)


@pytest.mark.slow
def test_evaluate_end_to_end(tmp_path, tiny_model, capsys):
    out = tmp_path / "report"
    rc = cli.main(["evaluate", "--goals", "3", "--pso-particles", "10", "--pso-iterations", "5",
                   "--pso-polish", "5", "--factors", "0.2", "--model", str(tiny_model),
                   "--methods", "qc,pso,bpnn,zv,zvd,zv_mm", "--workers", "2", "--out", str(out),
                   "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    methods = ["qc", "pso", "bpnn", "zv", "zvd", "zv_mm"]
    names = figure_names(methods) + ["fig23_bpnn_loss.png"]
    for name in names + ["README.md", "results.json"]:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "results.json").read_text())
    assert len(res["samples"]) == 3
    assert set(res["summary"]) == set(methods)
    for m in methods:
        for mod in ("paper", "coupled"):
            e = res["summary"][m][mod]
            for key in ("mean_suppression", "median_suppression",
                        "mean_peak_end_effector_deflection", "mean_residual_amplitude"):
                assert isinstance(e[key], float), (m, mod, key)
        assert isinstance(res["summary"][m]["planning_time"]["mean"], float)
    assert res["summary"]["qc"]["paper"]["mean_suppression"] == 0.0
    # fast plans are also timed repeated (the planner's own speed), slow PSO ones are not
    for m in ("qc", "bpnn"):
        rep = res["summary"][m]["planning_time_repeated"]
        assert rep["count"] == 3 and 0.0 < rep["median"] < 0.05, (m, rep)
    assert all("planning_time_repeated" not in s["methods"]["pso"] or
               s["methods"]["pso"]["planning_time"] < 0.05 for s in res["samples"])
    # PSO starts from X0 (never worse than QC) under the model it optimises
    for s in res["samples"]:
        assert s["methods"]["pso"]["suppression"]["paper"] >= -1e-9
        assert s["methods"]["pso"]["paper"]["J"] <= s["methods"]["qc"]["paper"]["J"] * (1 + 1e-9)
    assert set(res["robustness"]) == {"stiffness+20%", "payload+20%"}
    for row in res["robustness"].values():
        assert isinstance(row["pso"]["coupled_mean_suppression"], float)
    readme = (out / "README.md").read_text()
    assert "77.0 %" in readme and "58.4 %" in readme and "Robustness" in readme
    for name in names:
        assert f"({name})" in readme


@pytest.mark.slow
def test_evaluation_in_process_without_bpnn_or_robustness(tmp_path):
    from flexarm_planner.evaluation.report import write_report

    cfg = EvaluationConfig(goals=2, methods=("pso", "bpnn", "zvd"), model=None, pso=SHORT,
                           robustness=False, workers=1)
    res = run_evaluation(cfg, progress=False)
    assert res["config"]["methods"] == ["qc", "pso", "zvd"]
    assert any("bpnn skipped" in n for n in res["notes"])
    info = write_report(res, tmp_path)
    assert any("robustness" in s for s in info["skipped"])
    assert any("Fig. 23" in s for s in info["skipped"])
    assert (tmp_path / "README.md").is_file()


def test_goals_disjoint_from_trainer_plan():
    from flexarm_planner.evaluation.protocol import training_goals

    arm = default_arm()
    train = training_goals(arm)
    assert train.shape == (7**3 + 300, 3)
    g = evaluation_goals(arm, 50)
    d = np.max(np.abs(g[:, None] - train[None]), axis=-1)
    assert d.min() > 1e-3
