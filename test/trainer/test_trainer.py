"""Offline trainer: resumable PSO database (kill -9 safe), corruption detection, settings
mismatch, Dask LocalCluster == local run, export, and fit -> a model that loads and plans."""
from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import distributed
import numpy as np
import pytest

from flexarm_planner import cli
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.trainer.database import (SLEEP_ENV, DatabaseCorruptError, DatabaseError,
                                              DatabaseMismatchError, SamplePlan, build_database,
                                              export_npz, load_database, open_database,
                                              sample_seed)

REPO = Path(__file__).resolve().parents[2]
TINY_PSO = PsoSettings(particles=8, iterations=3, polish_iterations=0)
TINY_PLAN = SamplePlan(grid_points=1, random_goals=5, seed=3)  # 1 + 5 = 6 samples
TINY_ARGS = ["--grid", "1", "--random", "5", "--seed", "3", "--particles", "8",
             "--iterations", "3", "--polish-iterations", "0"]
# What must be identical between two runs (timing and worker columns may differ).
VALUE_KEYS = ("index", "starts", "goals", "durations", "x0", "via_points", "j_qc", "j_pso",
              "j_swarm", "pso_seed")


def _count(db: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _same_values(a: dict, b: dict) -> None:
    for key in VALUE_KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture(scope="module")
def reference_db(tmp_path_factory) -> Path:
    """The tiny database built uninterrupted, in this process."""
    db = tmp_path_factory.mktemp("ref") / "ref.sqlite"
    s = build_database(db, default_arm(), TINY_PLAN, TINY_PSO, workers=1, progress=False)
    assert (s.stored, s.new, s.failed, s.planned) == (6, 6, 0, 6)
    return db


def test_the_progress_bar_skips_samples_whose_quintic_breaks_the_motor_limits(tmp_path, capsys):
    """Sample 1 of this plan (anywhere to anywhere in 0.5 s) has no feasible plan (J = inf):
    the bar's running mean is that of the other two, as the summary's, not -inf."""
    arm = default_arm()
    plan = SamplePlan(grid_points=0, random_goals=3, duration_min=0.5, duration_max=0.5,
                      start_lower=tuple(arm.lower), start_upper=tuple(arm.upper), seed=3)
    s = build_database(tmp_path / "db.sqlite", arm, plan, TINY_PSO, workers=1, progress=True)
    rows = load_database(tmp_path / "db.sqlite")
    assert math.isinf(rows["j_pso"][1]) and np.isfinite(rows["j_pso"][[0, 2]]).all()
    err = capsys.readouterr().err
    assert "inf" not in err
    assert f"mean suppression {100 * s.mean_suppression:.1f} %" in err


def test_plan_is_deterministic_and_paper_sized():
    arm = default_arm()
    plan = SamplePlan()
    assert plan.resolved(arm).size(arm.n) == 7 ** 3 + 300
    a, b = TINY_PLAN.samples(arm), TINY_PLAN.samples(arm)
    assert [s.index for s in a] == list(range(6))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.goal, y.goal)
        assert x.pso_seed == y.pso_seed == sample_seed(3, x.index)
    np.testing.assert_allclose(a[0].goal[:, 0], arm.lower)  # grid of 1 = the lower corner
    goals = np.array([s.goal[:, 0] for s in a])
    assert np.all(goals >= arm.lower) and np.all(goals <= arm.upper)
    assert all(np.all(s.start == 0) and s.duration == 1.0 for s in a)
    assert len({s.pso_seed for s in a}) == 6
    with pytest.raises(ValueError, match="joint limits"):
        SamplePlan(goal_upper=(3.0, 1.0, 1.0)).resolved(arm)


@pytest.mark.slow
def test_rerun_skips_finished_samples(reference_db, tmp_path):
    db = tmp_path / "db.sqlite"
    build_database(db, default_arm(), TINY_PLAN, TINY_PSO, workers=1, progress=False, limit=2)
    assert _count(db) == 2
    s = build_database(db, default_arm(), TINY_PLAN, TINY_PSO, workers=1, progress=False)
    assert (s.new, s.skipped, s.stored) == (4, 2, 6)
    s = build_database(db, default_arm(), TINY_PLAN, TINY_PSO, workers=1, progress=False)
    assert (s.new, s.stored) == (0, 6)
    _same_values(load_database(db), load_database(reference_db))


@pytest.mark.slow
def test_kill_9_midrun_then_resume(reference_db, tmp_path):
    db = tmp_path / "killed.sqlite"
    cmd = [sys.executable, "-m", "flexarm_planner.trainer", "--no-progress", "database",
           "--db", str(db), "--workers", "2", *TINY_ARGS]
    env = dict(os.environ, **{SLEEP_ENV: "0.4"})
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while _count(db) < 1:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no sample stored within 60 s"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    partial = _count(db)
    assert 1 <= partial < 6
    # the orphaned pool workers exit with their parent
    pids = [int(w.rsplit(":", 1)[1]) for w in load_database(db)["worker"]]
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids), "worker processes survived their parent"
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{6 - partial} new, {partial} already there" in r.stdout
    data = load_database(db)
    assert sorted(data["index"].tolist()) == list(range(6))  # each exactly once
    _same_values(data, load_database(reference_db))
    statuses = [run["status"] for run in data["runs"]]
    assert statuses == ["running", "finished"]  # the killed run never got to finish its row


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (not yet reaped) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


@pytest.mark.slow
def test_truncated_or_garbage_file_is_detected(reference_db, tmp_path):
    data = reference_db.read_bytes()
    assert len(data) > 8192
    truncated = tmp_path / "truncated.sqlite"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatabaseCorruptError, match="corrupt"):
        load_database(truncated)
    with pytest.raises(DatabaseCorruptError, match="corrupt"):
        build_database(truncated, default_arm(), TINY_PLAN, TINY_PSO, workers=1, progress=False)
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"this is not a database at all " * 200)
    with pytest.raises(DatabaseCorruptError, match="not an SQLite file"):
        open_database(garbage)
    with pytest.raises(DatabaseError, match="not found"):
        load_database(tmp_path / "missing.sqlite")
    # the CLI says so in one line, exit code 1, no traceback
    r = subprocess.run([sys.executable, "-m", "flexarm_planner.trainer", "export", "--db",
                        str(truncated), "--out", str(tmp_path / "x.npz")],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "corrupt" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_settings_mismatch_is_refused(reference_db, tmp_path):
    db = tmp_path / "copy.sqlite"
    db.write_bytes(reference_db.read_bytes())
    other = PsoSettings(particles=8, iterations=4, polish_iterations=0)
    with pytest.raises(DatabaseMismatchError, match=r"pso\.iterations: database has 3"):
        build_database(db, default_arm(), TINY_PLAN, other, workers=1, progress=False)
    with pytest.raises(DatabaseMismatchError, match=r"plan\.seed"):
        build_database(db, default_arm(), SamplePlan(grid_points=1, random_goals=5, seed=4),
                       TINY_PSO, workers=1, progress=False)
    import dataclasses
    heavier = dataclasses.replace(default_arm(), masses=(100.0, 50.0, 300.0))
    with pytest.raises(DatabaseMismatchError, match="arm"):
        build_database(db, heavier, TINY_PLAN, TINY_PSO, workers=1, progress=False)
    assert _count(db) == 6


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_samples(reference_db, tmp_path):
    db = tmp_path / "dask.sqlite"
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        s = build_database(db, default_arm(), TINY_PLAN, TINY_PSO,
                           scheduler=cluster.scheduler_address, progress=False)
    assert (s.new, s.stored, s.failed) == (6, 6, 0)
    assert "dask" in s.backend
    data = load_database(db)
    _same_values(data, load_database(reference_db))
    # every sample was computed in one of the cluster's worker processes, not in this one
    assert all(w and not w.endswith(f":{os.getpid()}") for w in data["worker"]), data["worker"]


@pytest.mark.slow
def test_export_npz(reference_db, tmp_path):
    out = tmp_path / "db.npz"
    assert export_npz(reference_db, out) == 6
    with np.load(out) as z:
        assert z["via_points"].shape == (6, 3, 3, 3)
        assert z["starts"].shape == (6, 3, 3)
        assert np.all(z["j_pso"] <= z["j_qc"])
        assert "pso_hash" in str(z["meta"])


@pytest.mark.slow
def test_fit_writes_a_model_that_loads_and_plans(reference_db, tmp_path):
    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.planning.planner import Planner

    model = tmp_path / "tiny.npz"
    rc = cli.main(["train", "fit", "--db", str(reference_db), "--model", str(model),
                   "--epochs", "30", "--hidden", "16", "--log-every", "10",
                   # a short fine-tune: its effect is test_finetuning_lowers_the_cost_where_it_can's
                   "--finetune-steps", "2", "--finetune-batch", "4"])
    assert rc == 0
    arm = default_arm()
    m = BpnnModel.load(model, arm)
    assert m.training["database"]["samples"] == 6
    assert m.training["command"]
    assert m.training["epochs_run"] == 30
    csv = (tmp_path / "tiny_loss.csv").read_text().splitlines()
    assert csv[0] == "epoch,train_loss,val_loss" and len(csv) == 31
    assert (tmp_path / "tiny_loss.png").stat().st_size > 1000
    assert "mean" in (tmp_path / "tiny_training.md").read_text()
    # the database and its mirror images travel in the model as exemplars
    assert m.n_exemplars == m.training["exemplars"] == 6 + m.training["mirror_samples"]
    assert "database exemplars stored in the model" in (tmp_path / "tiny_training.md").read_text()
    rc = cli.main(["train", "fit", "--db", str(reference_db), "--model", str(tmp_path / "bare.npz"),
                   "--epochs", "2", "--hidden", "8", "--log-every", "0", "--no-exemplars",
                   "--finetune-steps", "0"])
    assert rc == 0 and BpnnModel.load(tmp_path / "bare.npz", arm).n_exemplars == 0
    goals = load_database(reference_db)["goals"][:, :, 0]
    goal = goals.mean(axis=0)  # inside the training domain
    result = Planner(arm, model=model).plan(np.zeros(3), goal, 1.0, method="bpnn")
    assert np.isfinite(result.objective) and result.objective <= result.objective_qc * (1 + 1e-9)


@pytest.mark.slow
def test_finetune_without_held_out_requests_chooses_on_the_training_ones(reference_db, tmp_path):
    """A split too small to hold out a request (0.01 of a dozen) fine-tunes all the same."""
    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.trainer.fit import fit_database

    fs = fit_database(reference_db, tmp_path / "ft.npz", epochs=2, hidden=8,
                      validation_fraction=0.01, finetune_steps=2, finetune_batch=4,
                      log=lambda _: None)
    m = BpnnModel.load(fs.model_path, default_arm())
    assert m.training["finetune_steps"] == 2 and m.training["validation_size"] == 0
    assert math.isfinite(m.training["finetune_cost_before"])
    assert math.isfinite(m.training["finetune_cost_after"])


def test_validation_split_holds_out_mirror_twins():
    """Drawn by mirror group after augmenting: no validation request has its mirror image
    (added, or the symmetric grid's own twin) in the training split; about the fraction."""
    from flexarm_planner.trainer.train import mirror_augment, mirror_groups, validation_split

    arm = default_arm()
    plan = SamplePlan(grid_points=3, random_goals=20, seed=5)  # 27 grid goals (symmetric) + 20
    samples = plan.samples(arm)
    starts = np.stack([s.start for s in samples])
    goals = np.stack([s.goal for s in samples])
    durations = np.array([s.duration for s in samples])
    via = np.zeros((len(samples), 3, 3, 3))
    s, g, d, v = mirror_augment(arm, starts, goals, durations, via)
    assert len(g) == 47 + 20  # the grid is its own mirror image
    groups = mirror_groups(s, g, d)
    assert groups.max() + 1 == 14 + 20  # 13 grid pairs + the centre, 20 random pairs
    for seed in range(5):
        val, train = validation_split(len(g), 0.2, seed, groups)
        assert np.array_equal(np.sort(np.concatenate([val, train])), np.arange(len(g)))
        assert 13 <= val.size <= 15
        key = lambda i: np.round(g[i, :, 0], 9).tobytes()  # noqa: E731
        train_goals = {key(i) for i in train}
        for i in val:
            mirror = np.round(-g[i, :, 0], 9) + 0.0
            assert mirror.tobytes() not in train_goals and key(i) not in train_goals
    # without groups a plain permutation: mirror twins end up on both sides
    val, train = validation_split(len(g), 0.2, 0)
    assert np.intersect1d(groups[val], groups[train]).size > 0


def test_finetuning_lowers_the_cost_where_it_can(reference_db):
    """A network fitted for only 3 epochs plans far from the optimum; fine-tuning on the
    objective lowers the mean cost of its plans, recomputed here from the plans themselves."""
    from flexarm_planner.physics.coupled import coupled_objective_batch
    from flexarm_planner.physics.vibration import objective_batch
    from flexarm_planner.trainer.train import finetune_bpnn, train_bpnn
    from flexarm_planner.physics.trajectory import limit_violation
    from flexarm_planner.planning.qc import via_point_coefficients, x0_via_points

    arm = default_arm()
    data = load_database(reference_db)
    s, g, d, v = data["starts"], data["goals"], data["durations"], data["via_points"]
    model, _ = train_bpnn(arm, s, g, d, v, hidden=16, epochs=3, validation_fraction=0.0,
                          exemplars=False)

    def cost(m) -> float:
        out = []
        for i in range(len(g)):
            X = np.stack([x0_via_points(s[i], g[i], d[i]), m.via_points(s[i], g[i], d[i])])
            times, coeffs = via_point_coefficients(s[i], g[i], X, d[i])
            Jp = objective_batch(arm, times, coeffs)
            Jc = coupled_objective_batch(arm, times, coeffs, 4e-3)
            # the fine-tuning's cost: paper weight 0.6, plus 20 per rad beyond the limits
            out.append(0.6 * Jp[1] / Jp[0] + 0.4 * Jc[1] / Jc[0]
                       + 20.0 * limit_violation(arm, coeffs[1:], d[i])[0])
        return float(np.mean(out))

    tuned, history = finetune_bpnn(model, arm, s, g, d, steps=30, batch_size=6,
                                   learning_rate=3e-3, seed=0)
    before, after = cost(model), cost(tuned)
    assert history[0] == pytest.approx(before, rel=1e-9)
    assert tuned.training["finetune_cost_after"] == pytest.approx(after, rel=1e-9)
    assert after < 0.9 * before, (before, after, history)


@pytest.mark.slow
def test_fit_refuses_another_arm_and_cli_without_action(reference_db, tmp_path, capsys):
    from flexarm_planner.trainer.fit import fit_database
    import dataclasses

    heavier = dataclasses.replace(default_arm(), masses=(100.0, 50.0, 300.0))
    with pytest.raises(DatabaseMismatchError, match="arm"):
        fit_database(reference_db, tmp_path / "m.npz", arm=heavier, epochs=2)
    assert not (tmp_path / "m.npz").exists()
    assert cli.main(["train"]) == 2
    assert "choose an action" in capsys.readouterr().err


def test_cli_pso_options_reach_pso_settings():
    from flexarm_planner.cli import train as cli_train

    args = cli.build_parser("train").parse_args(
        ["train", "database", "--particles", "8", "--pso", "iterations=3",
         "--pso", "polish_iterations=0", "--goal-lower", "-1", "-1", "-1"])
    s = cli_train._pso_settings(args)
    assert (s.particles, s.iterations, s.polish_iterations) == (8, 3, 0)
    assert cli_train._plan(args).goal_lower == (-1.0, -1.0, -1.0)
    bad = cli.build_parser("train").parse_args(["train", "database", "--pso", "nope=1"])
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        cli_train._pso_settings(bad)


@pytest.mark.slow
def test_fit_adds_extra_databases_of_the_same_settings_only(reference_db, tmp_path):
    from flexarm_planner.planning.bpnn import BpnnModel

    extra = tmp_path / "extra.sqlite"
    build_database(extra, default_arm(), SamplePlan(grid_points=0, random_goals=3, seed=9),
                   TINY_PSO, workers=1, progress=False)
    model = tmp_path / "more.npz"
    rc = cli.main(["train", "fit", "--db", str(reference_db), "--extra-db", str(extra),
                   "--model", str(model), "--epochs", "5", "--hidden", "8", "--log-every", "0",
                   "--finetune-steps", "0", "--no-mirror"])
    assert rc == 0
    m = BpnnModel.load(model, default_arm())
    assert m.training["extra_samples"] == 3 and m.dataset["size"] == 9
    other = tmp_path / "other.sqlite"
    build_database(other, default_arm(), SamplePlan(grid_points=0, random_goals=2, seed=9),
                   PsoSettings(particles=8, iterations=4, polish_iterations=0), workers=1,
                   progress=False)
    from flexarm_planner.trainer.fit import fit_database

    with pytest.raises(DatabaseMismatchError, match="other PSO settings"):
        fit_database(reference_db, tmp_path / "x.npz", extra_dbs=[other], epochs=2,
                     log=lambda s: None)


def test_the_fits_defaults_are_one_set_for_the_library_and_the_command_line():
    """FitSettings holds the fit's defaults; `flexarm train fit` without options fits with
    exactly those (issue 30: the library and the CLI had drifted, 3000 against 1000 epochs)."""
    import argparse

    from flexarm_planner.cli.train import add_arguments
    from flexarm_planner.trainer.settings import FitSettings

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["fit"])
    d = FitSettings()
    assert (args.hidden, args.epochs, args.batch_size, args.learning_rate, args.weight_decay,
            args.validation, args.fit_seed, args.threads, args.log_every, args.finetune_steps,
            args.finetune_batch, args.finetune_learning_rate, args.finetune_workers) == \
        (d.hidden, d.epochs, d.batch_size, d.learning_rate, d.weight_decay,
         d.validation_fraction, d.seed, d.threads, d.log_every, d.finetune_steps,
         d.finetune_batch, d.finetune_learning_rate, d.finetune_workers)
    with pytest.raises(ValueError, match="epochs must be >= 1, got 0"):
        FitSettings(epochs=0)
