"""The evaluation protocol (goal sets, held-out check), the summary and targets on synthetic
results with known values, and `flexarm evaluate` end to end on 3 goals with a short PSO and a
tiny BPNN (issue 7)."""
from __future__ import annotations

import csv
import hashlib
import json
import math

import numpy as np
import pytest

from flexarm_planner import cli
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.bpnn import BpnnModel
from flexarm_planner.trainer.train import train_bpnn
from flexarm_planner.evaluation.protocol import (DEVELOPMENT_SEEDS, FINAL_SEED, HELD_OUT_TOLERANCE,
                                                 REPEAT_TIMING_BELOW,
                                                 TRAINING_SEEDS, EvaluationConfig, HeldOutError,
                                                 evaluation_goals, general_requests,
                                                 held_out_check, run_evaluation, summarise,
                                                 training_goals)
from flexarm_planner.planning.request import validate_request
from flexarm_planner.planning.pso import PsoSettings, pso_search
from flexarm_planner.evaluation.report import figure_names, targets_table
from flexarm_planner.provenance import file_sha256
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


def test_goal_sets_final_and_development():
    """The final set is seed FINAL_SEED only; decision and training seeds are refused as final;
    goals are default_rng(seed) uniform in the joint-limit box."""
    arm = default_arm()
    assert EvaluationConfig().goal_set == "final" and EvaluationConfig().seed == FINAL_SEED
    assert FINAL_SEED not in DEVELOPMENT_SEEDS and FINAL_SEED not in TRAINING_SEEDS
    for seed in (7, 11, 2020):
        assert seed in DEVELOPMENT_SEEDS
        with pytest.raises(HeldOutError, match=f"seed {seed} took part in decisions"):
            EvaluationConfig(seed=seed, goal_set="final")
        assert EvaluationConfig(seed=seed, goal_set="development").seed == seed
    with pytest.raises(HeldOutError, match="not the recorded final seed"):
        EvaluationConfig(seed=12345, goal_set="final")
    for seed in TRAINING_SEEDS:
        with pytest.raises(HeldOutError, match="trainer's seed"):
            EvaluationConfig(seed=seed, goal_set="development")
        with pytest.raises(HeldOutError, match="trainer's seed"):
            evaluation_goals(arm, 5, seed)
    with pytest.raises(ValueError, match="choose final or development"):
        EvaluationConfig(goal_set="test")
    g = evaluation_goals(arm, 20, FINAL_SEED)
    expected = np.random.default_rng(FINAL_SEED).uniform(arm.lower, arm.upper, size=(20, 3))
    np.testing.assert_array_equal(g, expected)
    assert not np.array_equal(g, evaluation_goals(arm, 20, 2020))
    assert np.all(g >= arm.lower) and np.all(g <= arm.upper)


def test_held_out_check_measures_and_refuses(tiny_model):
    """Distances to the trainer's sample plan (rad) and to the model's stored training
    requests (normalised), goals and their mirrors; a goal at a training request is refused."""
    arm = default_arm()
    train = training_goals(arm)
    assert train.shape == (7**3 + 300, 3)
    # a random training goal moved by 0.01 rad in joint 1 lies 0.01 rad from the plan
    near = train[-1] + np.array([0.01, 0.0, 0.0])
    info = held_out_check(arm, near[None])
    assert info["sample_plan"]["min_distance"] == pytest.approx(0.01, abs=1e-12)
    assert info["model"] is None
    for bad in (train[-1], -train[-1], train[0]):  # a random goal, its mirror, a grid point
        with pytest.raises(HeldOutError, match="sample plan"):
            held_out_check(arm, np.stack([near, bad]))
    model = BpnnModel.load(tiny_model, arm)
    stored = np.random.default_rng(123).uniform(arm.lower, arm.upper, size=(6, arm.n))  # fixture
    for bad in (stored[2], -stored[2]):
        with pytest.raises(HeldOutError, match="model's 6 stored training requests"):
            held_out_check(arm, bad[None], model)
    goals = evaluation_goals(arm, 20, FINAL_SEED)
    info = held_out_check(arm, goals, model)
    keys = np.stack([model.request_key(rest_state(np.zeros(3)), rest_state(x), 1.0)
                     for x in np.concatenate([goals, -goals])])
    d = np.linalg.norm(keys[:, None, :] - model.exemplar_keys[None].astype(float), axis=-1)
    assert info["model"]["min_distance"] == pytest.approx(d.min(), rel=1e-9)
    assert info["model"]["requests"] == 6 and d.min() > HELD_OUT_TOLERANCE
    plan_d = np.max(np.abs(np.concatenate([goals, -goals])[:, None] - train[None]), axis=-1)
    assert info["sample_plan"]["min_distance"] == pytest.approx(plan_d.min(), rel=1e-12)


# ---------------------------------------------------------------------------- synthetic summary

def _sample(index, methods):
    """A per-goal record as the worker writes it; methods: {name: (J paper, J coupled)} or
    {name: None} (infeasible)."""
    out = {"index": index, "goal": [0.1, 0.2, 0.3], "methods": {}}
    for m, J in methods.items():
        if J is None:
            out["methods"][m] = {"feasible": False, "error": f"{m} too long", "method_used": None,
                                 "planning_time": float("nan"), "warnings": []}
            continue
        out["methods"][m] = {
            "feasible": True, "method_used": m, "candidate": "network", "planning_time": 0.01,
            "warnings": [], "robustness": {},
            **{mod: {"J": j, "V_end": 0.0, "peak_end_effector_deflection": 0.1,
                     "final_end_effector_deflection": 0.0, "residual_amplitude": r,
                     "peak_deflection": [0.0], "residual_deflection": [0.0]}
               for mod, j, r in (("paper", J[0], 0.2), ("coupled", J[1], 0.3))}}
    return out


def test_summarise_known_values_nan_and_infeasible():
    samples = [_sample(0, {"qc": (100.0, 200.0), "pso": (10.0, 40.0), "zvd": None}),
               _sample(1, {"qc": (50.0, 100.0), "pso": (25.0, 90.0), "zvd": (75.0, 150.0)}),
               _sample(2, {"qc": (80.0, 80.0), "pso": (math.nan, 20.0), "zvd": None})]
    summary, rob = summarise(samples, ["qc", "pso", "zvd"], [])
    assert rob == {}
    pso = summary["pso"]
    # paper: 1 - 10/100 = 0.9, 1 - 25/50 = 0.5, NaN left out (count 2)
    assert pso["paper"]["mean_suppression"] == pytest.approx(0.7)
    assert pso["paper"]["median_suppression"] == pytest.approx(0.7)
    assert (pso["paper"]["min_suppression"], pso["paper"]["max_suppression"]) == \
        pytest.approx((0.5, 0.9))
    # coupled: 0.8, 0.1, 0.75
    assert pso["coupled"]["mean_suppression"] == pytest.approx((0.8 + 0.1 + 0.75) / 3)
    assert pso["coupled"]["median_suppression"] == pytest.approx(0.75)
    assert pso["paper"]["mean_J"] == pytest.approx(17.5)
    assert samples[0]["methods"]["pso"]["suppression"] == pytest.approx(
        {"paper": 0.9, "coupled": 0.8})
    assert math.isnan(samples[2]["methods"]["pso"]["suppression"]["paper"])
    zvd = summary["zvd"]
    assert (zvd["feasible"], zvd["infeasible"], zvd["errors"]) == (1, 2, ["zvd too long"])
    assert zvd["paper"]["mean_suppression"] == pytest.approx(-0.5)
    assert zvd["coupled"]["mean_suppression"] == pytest.approx(-0.5)
    assert summary["qc"]["paper"]["mean_suppression"] == 0.0
    assert summary["pso"]["planning_time"]["count"] == 3
    # a method infeasible everywhere has no figure: NaN, never a number
    none = summarise([_sample(0, {"qc": (1.0, 1.0), "zvd": None})], ["qc", "zvd"], [])[0]
    assert math.isnan(none["zvd"]["paper"]["mean_suppression"])
    assert none["zvd"]["feasible"] == 0


def _result(pso, bpnn, zvd=(0.1, 0.1), t_bpnn=5e-4, methods=("qc", "pso", "bpnn", "zvd")):
    """A result with the given (paper, coupled) mean suppressions."""
    def entry(p, c, t=1.0, resid=0.1):
        return {"paper": {"mean_suppression": p}, "feasible": 20, "infeasible": 0,
                "coupled": {"mean_suppression": c, "mean_residual_amplitude": resid},
                "planning_time": {"mean": t},
                "planning_time_repeated": {"median": float("nan")}}
    summ = {"qc": entry(0.0, 0.0, resid=1.0), "pso": entry(*pso, resid=0.05),
            "bpnn": entry(*bpnn, t=t_bpnn, resid=0.2), "zvd": entry(*zvd, resid=0.5)}
    return {"summary": {m: summ[m] for m in methods}}, list(methods)


def _status(lines, requirement):
    rows = [l for l in lines if l.startswith(f"| {requirement}")]
    assert len(rows) == 1, (requirement, lines)
    return rows[0].rsplit("|", 2)[-2].strip()


def test_targets_met_and_not_met():
    lines = targets_table(*_result(pso=(0.90, 0.85), bpnn=(0.76, 0.71)))
    assert _status(lines, "PSO mean suppression, paper model >= 85 %") == "met"
    assert _status(lines, "PSO mean suppression, coupled >= 80 %") == "met"
    assert _status(lines, "BPNN mean suppression, paper model >= 75 %") == "met"
    assert _status(lines, "BPNN mean planning time < 1 ms") == "met"
    assert _status(lines, "BPNN beats ZVD (per joint) (paper") == "met"
    assert "All targets evaluated in this run are met." in lines
    lines = targets_table(*_result(pso=(0.84, 0.85), bpnn=(0.50, 0.69), t_bpnn=2e-3,
                                   zvd=(0.6, 0.1)))
    assert _status(lines, "PSO mean suppression, paper model >= 85 %") == "**NOT MET**"
    assert _status(lines, "BPNN mean suppression, coupled >= 70 %") == "**NOT MET**"
    assert _status(lines, "BPNN beats the paper's 58.4 % (paper model)") == "**NOT MET**"
    assert _status(lines, "BPNN mean planning time < 1 ms") == "**NOT MET**"
    assert _status(lines, "BPNN beats ZVD (per joint) (paper") == "**NOT MET**"
    assert "- PSO misses the paper-model target: 84.0 % < 85 %." in lines
    assert "- BPNN planning takes 2 ms on average as the first call after a simulation, " \
           "not under 1 ms." in lines
    # NaN figures are never met
    lines = targets_table(*_result(pso=(math.nan, math.nan), bpnn=(0.8, 0.8)))
    assert _status(lines, "PSO mean suppression, paper model >= 85 %") == "**NOT MET**"
    assert _status(lines, "PSO beats the paper's 77.0 % (paper model)") == "**NOT MET**"
    # a method not evaluated is n/a, and said so
    lines = targets_table(*_result(pso=(0.9, 0.9), bpnn=(0.8, 0.8), methods=("qc", "pso")))
    assert _status(lines, "BPNN mean suppression (paper model / coupled)") == "n/a"
    assert "- BPNN was not evaluated in this run." in lines


@pytest.mark.slow
def test_evaluate_end_to_end(tmp_path, tiny_model, capsys):
    out = tmp_path / "report"
    # a development set: a test never looks at the final set (test_a_final_look_is_logged
    # below plans its first goal with qc alone, to check the log)
    rc = cli.main(["evaluate", "--set", "development", "--seed", "7", "--goals", "3",
                   "--pso-particles", "10", "--pso-iterations", "5",
                   "--pso-polish", "5", "--factors", "0.2", "--model", str(tiny_model),
                   "--methods", "qc,pso,bpnn,zv,zvd,zv_mm,bpnn_band", "--workers", "2",
                   "--out", str(out),
                   "--no-progress", "--general", "2", "--look-log", str(tmp_path / "none.md")])
    # (two workers: the spawned-process path of run_evaluation is exercised here)
    assert rc == 0, capsys.readouterr().err
    methods = ["qc", "pso", "bpnn", "zv", "zvd", "zv_mm", "bpnn_band"]
    names = figure_names(methods) + ["fig23_bpnn_loss.png"]
    for name in names + ["README.md", "results.json"]:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "results.json").read_text())
    assert len(res["samples"]) == 3
    assert set(res["summary"]) == set(methods)
    for m in methods:
        feasible = [s["methods"][m] for s in res["samples"] if s["methods"][m]["feasible"]]
        assert res["summary"][m]["feasible"] == len(feasible) >= 1, m
        for mod in ("paper", "coupled"):
            e = res["summary"][m][mod]
            # the summary is the mean of the per-goal 1 - J / J_qc, recomputed here
            sup = [1 - s["methods"][m][mod]["J"] / s["methods"]["qc"][mod]["J"]
                   for s in res["samples"] if s["methods"][m]["feasible"]]
            assert e["mean_suppression"] == pytest.approx(np.mean(sup), rel=1e-12), (m, mod)
            assert e["median_suppression"] == pytest.approx(np.median(sup), rel=1e-12)
            assert e["mean_suppression"] <= 1.0
            for key in ("mean_peak_end_effector_deflection", "mean_residual_amplitude"):
                assert math.isfinite(e[key]) and e[key] > 0, (m, mod, key)
        assert 0 < res["summary"][m]["planning_time"]["mean"] < 60
    assert res["summary"]["qc"]["paper"]["mean_suppression"] == 0.0
    # held out, measured; provenance of the result
    assert res["config"]["goal_set"] == "development" and res["config"]["seed"] == 7
    assert not (tmp_path / "none.md").exists()  # a development set is not a look
    assert res["held_out"]["model"]["requests"] == 6
    assert res["held_out"]["model"]["min_distance"] > HELD_OUT_TOLERANCE
    assert res["provenance"]["model_sha256"] == file_sha256(tiny_model)
    assert len(res["provenance"]["git_commit"]) >= 40
    assert res["provenance"]["command"].startswith("flexarm evaluate")
    # fast plans are also timed repeated (the planner's own speed), slow PSO ones are not
    # (which plans are fast depends on the machine's load: the count is read from the samples)
    for m in ("qc", "bpnn"):
        rep = res["summary"][m]["planning_time_repeated"]
        fast = [s["methods"][m] for s in res["samples"]
                if s["methods"][m]["planning_time"] < REPEAT_TIMING_BELOW]
        assert all("planning_time_repeated" in f for f in fast), m
        assert rep["count"] == len(fast) >= 1, (m, rep)
        assert 0.0 < rep["median"] < 10 * REPEAT_TIMING_BELOW, (m, rep)
    assert all("planning_time_repeated" not in s["methods"]["pso"] or
               s["methods"]["pso"]["planning_time"] < REPEAT_TIMING_BELOW for s in res["samples"])
    # PSO starts from X0 (never worse than QC) under the model it optimises
    for s in res["samples"]:
        assert s["methods"]["pso"]["suppression"]["paper"] >= -1e-9
        assert s["methods"]["pso"]["paper"]["J"] <= s["methods"]["qc"]["paper"]["J"] * (1 + 1e-9)
    assert set(res["robustness"]) == {"stiffness+20%", "payload+20%"}
    for name, row in res["robustness"].items():
        sup = [1 - s["methods"]["pso"]["robustness"][name]["coupled_J"]
               / s["methods"]["qc"]["robustness"][name]["coupled_J"] for s in res["samples"]]
        assert row["pso"]["coupled_mean_suppression"] == pytest.approx(np.mean(sup), rel=1e-12)
    readme = (out / "README.md").read_text()
    # the report prints what was measured
    pso_paper = 100 * res["summary"]["pso"]["paper"]["mean_suppression"]
    assert f"| PSO mean suppression, paper model >= 85 % | {pso_paper:.1f} % |" in readme
    assert "seed 7" in readme and "**development**" in readme
    assert res["provenance"]["model_sha256"] in readme and "Robustness" in readme
    for name in names:
        assert f"({name})" in readme
    # the general section: its own requests, figures against duration and move size
    gen = json.loads((out / "general" / "results.json").read_text())
    assert gen["config"]["domain"] == "general" and len(gen["samples"]) == 2
    starts, goals, durations = general_requests(default_arm(), 2, 7)
    np.testing.assert_allclose(gen["starts"], starts)
    np.testing.assert_allclose(gen["durations"], durations)
    for s in gen["samples"]:
        assert s["duration"] == pytest.approx(durations[s["index"]])
        assert s["move"] == pytest.approx(np.max(np.abs(goals[s["index"]] - starts[s["index"]])))
    for name in ("suppression_vs_duration.png", "suppression_vs_move.png", "README.md"):
        assert (out / "general" / name).stat().st_size > 0
    assert "bpnn_share_of_pso" in gen["general"]
    assert "general requests (2," in capsys.readouterr().out
    # the general section's robustness study: the same cases, counted from the samples
    assert set(gen["robustness"]) == {"stiffness+20%", "payload+20%"}
    for name, row in gen["robustness"].items():
        for m in ("bpnn", "bpnn_band"):
            sup = [s["methods"][m]["robustness_suppression"][name]["coupled"]
                   for s in gen["samples"]]
            assert row[m]["coupled_min_suppression"] == pytest.approx(min(sup), rel=1e-12)
            assert row[m]["coupled_worse_than_qc"] == sum(x < 0 for x in sup)
    # the band plans (stiffness +-20 %) are no worse than QC on the paper model at +20 %
    for s in gen["samples"]:
        rob = s["methods"]["bpnn_band"]["robustness"]["stiffness+20%"]
        assert rob["paper_J"] <= s["methods"]["qc"]["robustness"]["stiffness+20%"]["paper_J"] \
            * (1 + 5e-3)
    general_readme = (out / "general" / "README.md").read_text()
    assert "## Robustness" in general_readme and "BPNN (band)" in general_readme
    assert (out / "general" / "robustness.png").stat().st_size > 0


def test_general_requests_are_valid_seeded_and_held_out():
    arm = default_arm()
    starts, goals, durations = general_requests(arm, 30, 2020)
    again = general_requests(arm, 30, 2020)
    np.testing.assert_array_equal(goals, again[1])
    assert np.all((durations >= 0.5) & (durations <= 2.5))
    for pos in (starts, goals):
        assert np.all((pos >= arm.lower) & (pos <= arm.upper))
    for s, g, d in zip(starts, goals, durations):  # all accepted by the planner's validator
        validate_request(arm, s, g, d, "qc")
    assert not np.allclose(starts, 0.0)
    held = held_out_check(arm, goals, starts=starts, durations=durations)
    assert held["sample_plan"]["min_distance"] > HELD_OUT_TOLERANCE
    with pytest.raises(HeldOutError, match="trainer's seed"):
        general_requests(arm, 3, 0)
    with pytest.raises(ValueError, match="domain 'sphere'"):
        EvaluationConfig(domain="sphere")


@pytest.mark.slow
def test_evaluation_in_process_without_bpnn_or_robustness(tmp_path):
    from flexarm_planner.evaluation.report import write_report

    cfg = EvaluationConfig(goals=2, seed=2020, goal_set="development",
                           methods=("pso", "bpnn", "zvd"), model=None, pso=SHORT,
                           robustness=False, workers=1)
    res = run_evaluation(cfg, progress=False)
    assert res["config"]["methods"] == ["qc", "pso", "zvd"]
    assert any("bpnn skipped" in n for n in res["notes"])
    info = write_report(res, tmp_path)
    assert any("robustness" in s for s in info["skipped"])
    assert any("Fig. 23" in s for s in info["skipped"])
    readme = (tmp_path / "README.md").read_text()
    assert "**development**" in readme and "seed 2020" in readme
    assert res["held_out"]["model"] is None and res["provenance"]["model_sha256"] is None


def test_cli_refuses_a_development_seed_as_final(tmp_path, capsys):
    rc = cli.main(["evaluate", "--set", "final", "--seed", "7", "--goals", "1", "--methods",
                   "qc", "--no-robustness", "--out", str(tmp_path), "--no-progress"])
    assert rc == 2
    assert "seed 7 took part in decisions" in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()


def test_a_final_look_is_logged(tmp_path, capsys):
    # the final set's first goal, planned by the quintic alone (no planner or model figure):
    # the run appends its row to the log of looks it is given
    log = tmp_path / "evaluation.md"
    log.write_text("# x\n\n## Log of looks at the final set\n\n| date | commit | command | a | b "
                   "| decided |\n| --- | --- | --- | --- | --- | --- |\n| old | row | - | - | - | "
                   "- |\n\n## Next\n")
    rc = cli.main(["evaluate", "--goals", "1", "--methods", "qc", "--no-robustness",
                   "--workers", "1", "--general", "0", "--no-progress", "--out",
                   str(tmp_path / "report"), "--look-log", str(log)])
    assert rc == 0, capsys.readouterr().err
    lines = log.read_text().splitlines()
    row = lines[lines.index("| old | row | - | - | - | - |") + 1]
    assert f"(seed {FINAL_SEED}, 1 goals)" in row and "to record: what was decided" in row
    assert lines[-1] == "## Next"
    assert "look at the final set recorded in" in capsys.readouterr().out


def test_a_log_without_its_table_is_refused(tmp_path):
    from flexarm_planner.evaluation.looks import append_look
    log = tmp_path / "evaluation.md"
    log.write_text("# x\n\nno log here\n")
    with pytest.raises(ValueError, match="has no '## Log of looks at the final set' section"):
        append_look(log, "| row |")
    log.write_text("## Log of looks at the final set\n\nno table\n")
    with pytest.raises(ValueError, match="section has no table"):
        append_look(log, "| row |")


def test_evaluate_families_only_the_named_ones(tmp_path, capsys):
    """``--family`` (repeatable) limits ``--families N`` to the named families: their reports
    are written and they alone are in the printed table; an unknown name is refused."""
    out = tmp_path / "report"
    rc = cli.main(["evaluate", "--set", "development", "--seed", "7", "--goals", "1",
                   "--general", "0", "--families", "2", "--family", "at_limit", "--family",
                   "short_move", "--methods", "qc", "--no-robustness", "--workers", "1",
                   "--no-progress", "--out", str(out), "--look-log", str(tmp_path / "none.md")])
    printed = capsys.readouterr().out
    assert rc == 0
    assert sorted(p.name for p in (out / "families").iterdir()) == ["at_limit", "short_move"]
    for name in ("at_limit", "short_move"):
        res = json.loads((out / "families" / name / "results.json").read_text())
        assert res["config"]["family"] == name and len(res["samples"]) == 2
    lines = printed.splitlines()
    head = next(i for i, x in enumerate(lines) if x.startswith("family"))
    assert [x.split()[0] for x in lines[head + 1:] if x.strip()] == ["at_limit", "short_move"]
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--families", "2", "--family", "at_the_limit"])
    assert "invalid choice: 'at_the_limit'" in capsys.readouterr().err


def test_evaluate_records_the_payload_model_beside_the_shipped_model(tmp_path, capsys):
    """``--payload-model``: by default the shipped payload model beside the shipped model,
    recorded in results.json's config (and read back by EvaluationConfig.from_dict); one that
    declares no payload is refused before anything runs; ``none``: no payload model."""
    from flexarm_planner.resources import default_model_path, default_payload_model_path

    out = tmp_path / "report"
    base = ["evaluate", "--set", "development", "--seed", "7", "--goals", "1", "--general", "0",
            "--methods", "qc,bpnn", "--no-robustness", "--workers", "1", "--no-progress",
            "--look-log", str(tmp_path / "none.md")]
    rc = cli.main(base + ["--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["model"] == str(default_model_path())
    assert res["config"]["payload_model"] == str(default_payload_model_path())
    assert EvaluationConfig.from_dict(res["config"]).payload_model == \
        str(default_payload_model_path())
    assert res["provenance"]["payload_model_sha256"] == \
        hashlib.sha256(default_payload_model_path().read_bytes()).hexdigest()
    assert res["provenance"]["payload_model_sha256"] != res["provenance"]["model_sha256"]
    assert res["provenance"]["payload_model_sha256"] in (out / "README.md").read_text()
    capsys.readouterr()
    rc = cli.main(base + ["--out", str(tmp_path / "refused"), "--payload-model",
                          str(default_model_path())])
    assert rc == 2
    assert "cannot be the payload model: it declares the payload range [0, 0] kg" in \
        capsys.readouterr().err
    assert not (tmp_path / "refused" / "results.json").exists()
    rc = cli.main(base + ["--out", str(tmp_path / "off"), "--payload-model", "none"])
    assert rc == 0, capsys.readouterr().err
    off = json.loads((tmp_path / "off" / "results.json").read_text())
    assert off["config"]["payload_model"] is None
    assert off["provenance"]["payload_model_sha256"] is None
    # the evaluation's requests carry no payload: the same plans either way
    plans = [r["samples"][0]["methods"]["bpnn"]["paper"] for r in (res, off)]
    assert plans[0] == plans[1]
