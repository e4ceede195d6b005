"""The planners (issue 4): PSO, BPNN and the one Python API, read like the spec."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.bpnn import BpnnModel, ModelFileError, network_input
from flexarm_planner.trainer.train import train_bpnn
from flexarm_planner.errors import ErrorCode, NoModelError, PlanningRequestError, error_code
from flexarm_planner.planning.planner import Candidate, CandidateSource, PlanOutcome, Planner
from flexarm_planner.planning.request import PlanRequest, validate_request
from flexarm_planner.planning.pso import PsoSettings, pso_search
from flexarm_planner.planning.qc import (qc_trajectory, via_point_coefficients, via_point_trajectory,
                                x0_via_points)
from flexarm_planner.physics.trajectory import Trajectory, limit_violation, rest_state
from flexarm_planner.physics.vibration import objective_batch, paper_response
from flexarm_planner.resources import SOURCE_ROOT, default_model_path
from flexarm_planner.trainer.database import load_export
from support.independent import assert_no_worse_than_qc

ARM = default_arm()
REST = rest_state([0.0, 0.0, 0.0])
GOAL = rest_state([1.5, -1.0, 2.0])
QUICK = PsoSettings(particles=20, iterations=10, polish_iterations=10)


@pytest.mark.slow
def test_pso_cuts_J_by_70_percent_on_a_fixed_goal():
    """Paper settings (99 x 80) plus polish on the spec's goal: J at most 30 % of QC's."""
    res = pso_search(ARM, REST, rest_state([-0.8, 1.36, -0.93]), 1.0, PsoSettings(), seed=0)
    assert res.objective <= 0.30 * res.objective_qc
    # The reported J is the J of the returned via-points under the paper's model.
    traj = via_point_trajectory(REST, rest_state([-0.8, 1.36, -0.93]), res.via_points, 1.0)
    assert paper_response(ARM, traj).J == pytest.approx(res.objective, rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pso_never_returns_J_above_QC(seed):
    goal = rest_state(np.random.default_rng(seed).uniform(-2.0, 2.0, 3))
    res = pso_search(ARM, REST, goal, 1.0, PsoSettings(particles=5, iterations=2,
                                                       polish_iterations=0), seed=seed)
    J_qc = paper_response(ARM, qc_trajectory(REST, goal, 1.0)).J
    assert res.objective_qc == pytest.approx(J_qc, rel=1e-9)
    # the returned via-points' own J (not the search's bookkeeping), no worse than QC's (X0
    # itself, the via-point quintics through the quintic, is within rounding of it)
    J = paper_response(ARM, via_point_trajectory(REST, goal, res.via_points, 1.0)).J
    assert J == pytest.approx(res.objective, rel=1e-9) and J <= J_qc * (1 + 1e-12)
    assert np.all(np.diff(res.history) <= 0.0)  # the best J never gets worse


@pytest.mark.slow
def test_pso_same_seed_same_result_other_seed_differs():
    a = pso_search(ARM, REST, GOAL, 1.0, QUICK, seed=7)
    b = pso_search(ARM, REST, GOAL, 1.0, QUICK, seed=7)
    assert np.array_equal(a.via_points, b.via_points) and a.objective == b.objective
    swarm_only = dataclasses.replace(QUICK, polish_iterations=0)
    c = pso_search(ARM, REST, GOAL, 1.0, swarm_only, seed=7)
    d = pso_search(ARM, REST, GOAL, 1.0, swarm_only, seed=8)
    assert not np.array_equal(c.via_points, d.via_points)  # the seed drives the swarm


@pytest.mark.slow
def test_polish_lowers_J_below_the_swarm_and_is_seed_independent():
    """The polish starts from X0, so unless the swarm beats it the result is the same for
    every seed: a database that is a smooth function of the request."""
    a = pso_search(ARM, REST, GOAL, 1.0, QUICK, seed=7)
    c = pso_search(ARM, REST, GOAL, 1.0, QUICK, seed=8)
    assert a.objective < a.objective_swarm
    assert np.allclose(a.via_points, c.via_points)


def test_pso_keeps_via_points_and_trajectory_inside_joint_limits():
    goal = rest_state([2.3, -2.3, 2.3])  # close to the 3/4 pi limits
    res = pso_search(ARM, REST, goal, 1.0, QUICK, seed=0)
    times, coeffs = via_point_coefficients(REST, goal, res.via_points[None], 1.0)
    assert limit_violation(ARM, coeffs, 1.0)[0] == 0.0
    assert np.all(np.abs(res.via_points[..., 0]) <= 0.75 * math.pi)


@pytest.mark.slow
def test_polish_works_for_a_goal_on_the_joint_limit():
    """A goal on a joint limit: most corrections of the last via-points overshoot it, so a
    polish that saw only J = inf there stalled at X0 (0 % suppression).  With the continuous
    limit penalty and the pull-back the polish alone (a swarm of X0 only) suppresses most of
    the vibration and its plan stays inside the limits."""
    goal = rest_state([-0.75 * math.pi, -0.5 * math.pi, -0.75 * math.pi])
    polish_only = PsoSettings(particles=1, iterations=1, polish_iterations=40)
    res = pso_search(ARM, REST, goal, 1.0, polish_only, seed=0)
    times, coeffs = via_point_coefficients(REST, goal, res.via_points[None], 1.0)
    assert limit_violation(ARM, coeffs, 1.0)[0] == 0.0
    assert res.suppression > 0.5


def test_pso_early_stop_uses_fewer_iterations():
    res = pso_search(ARM, REST, GOAL, 1.0, PsoSettings(particles=10, iterations=80, patience=3,
                                                       tolerance=0.5, polish_iterations=0), seed=0)
    assert len(res.history) < 81


@pytest.mark.parametrize("field,value,match", [
    ("particles", 0, "particles"), ("inertia", -1.0, "inertia"), ("dt", 0.0, "dt"),
    ("polish_objective", "x", "polish_objective"), ("paper_weight", 2.0, "paper_weight"),
    ("limit_penalty", -1.0, "limit_penalty")])
def test_bad_pso_settings_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        PsoSettings(**{field: value})


# --------------------------------------------------------------------------- BPNN

@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    """A BPNN trained on the 36 requests of the shipped PSO database (models/pso_database.npz:
    the paper's PSO from rest at 0 in 1 s) whose goals lie nearest a small goal box: a few
    seconds of training instead of three dozen searches (the searches' own tests are the
    trainer's)."""
    db = load_export(SOURCE_ROOT / "models" / "pso_database.npz")
    lo, hi = np.array([0.3, -1.2, 0.3]), np.array([1.5, -0.2, 1.5])
    spread = np.abs((db["goals"][:, :, 0] - (lo + hi) / 2) / (hi - lo)).max(axis=1)
    idx = np.sort(np.argsort(spread, kind="stable")[:36])
    goals, via = db["goals"][idx, :, 0], db["via_points"][idx]
    model, history = train_bpnn(ARM, db["starts"][idx], db["goals"][idx], db["durations"][idx],
                                via, epochs=400, seed=0)
    path = tmp_path_factory.mktemp("model") / "small.npz"
    model.save(path)
    return path, history, goals, via


@pytest.mark.slow
def test_bpnn_beats_qc_on_goals_it_has_not_seen(small_model):
    path, history, *_ = small_model
    planner = Planner(ARM, model=path)
    rng = np.random.default_rng(99)
    sup = []
    for g in rng.uniform([0.4, -1.1, 0.4], [1.4, -0.3, 1.4], size=(6, 3)):
        res = planner.plan(REST, g, 1.0, "bpnn")
        # the network answered (in its domain: no PSO fallback, no warning)
        assert res.candidate.source is not CandidateSource.PSO
        assert not res.fallback and not res.warnings
        sup.append(1.0 - np.divide(*assert_no_worse_than_qc(ARM, res, REST, g)))
    assert np.mean(sup) > 0.3
    assert history["train"][-1] < history["train"][0]


@pytest.mark.slow
def test_the_default_scoring_step_picks_the_plan_a_fine_step_picks(small_model):
    """The planner scores its candidates at 4 ms (speed); at 0.1 ms it chooses the same one:
    with the paper refinement the very same trajectory; with the default's blended step the
    same candidate and steps, the step itself weighted by J and J_qc at the scoring step, so
    the via-points agree to a fraction of a milliradian."""
    path, *_ = small_model
    rng = np.random.default_rng(5)
    goals = rng.uniform([0.4, -1.1, 0.4], [1.4, -0.3, 1.4], size=(4, 3))
    for model in ("paper", "linearized"):
        fast = Planner(ARM, model=path, refine_model=model)
        fine = Planner(ARM, model=path, dt=1e-4, refine_model=model)
        for g in goals:
            a, b = fast.plan(REST, g, 1.0, "bpnn"), fine.plan(REST, g, 1.0, "bpnn")
            assert a.candidate == b.candidate
            if model == "paper":
                assert a.trajectory == b.trajectory
            else:
                t = np.linspace(0.0, 1.0, 101)
                gap = np.abs(a.trajectory.at_time(t)[0] - b.trajectory.at_time(t)[0]).max()
                assert gap < 1e-4  # (measured: at most 1.6e-6 rad)
            assert a.objective == pytest.approx(b.objective, rel=3e-3)


def test_the_planners_compiled_scoring_matches_the_objective_and_limit_check_bit_for_bit():
    rng = np.random.default_rng(8)
    planner = Planner(ARM)
    checked = []
    for T, goal in ((1.0, rest_state([1.5, -1.0, 2.0])), (0.7, rest_state([2.3, 0.1, -2.3]))):
        req = planner.request(REST, goal, T, "pso")
        x0 = req.x0
        cands = x0 + rng.normal(scale=0.4, size=(6,) + x0.shape)  # some leave the limits
        J, feasible, knots, coeffs_scored = planner.scoring.score(req, cands)
        times, coeffs = via_point_coefficients(REST, goal, np.concatenate([x0[None], cands]), T)
        assert np.array_equal(J, objective_batch(ARM, times, coeffs, planner.dt))
        assert np.array_equal(coeffs_scored, coeffs)
        built = via_point_trajectory(REST, goal, cands[2], T)
        trusted = Trajectory.from_coefficients(times, knots[3], coeffs_scored[3])
        assert built == trusted and np.array_equal(built.coefficients, trusted.coefficients)
        expected = limit_violation(ARM, coeffs[1:], T) == 0.0
        assert np.array_equal(feasible, expected)
        checked += list(expected)
    assert any(checked) and not all(checked)  # both kinds were compared
    J, feasible, *_ = planner.scoring.score(req, x0[None][:0])  # QC alone
    assert J.shape == (1,) and feasible.shape == (0,)


def test_bpnn_input_has_51_values_and_output_27(small_model):
    """IN = [Q, X0]: 8 n + 3 N n = 51 values, the last 27 being X0 itself; the network's
    output ADN and OU = X0 + AD have 3 N n = 27 values (paper Sec. III.C)."""
    x = network_input(REST, GOAL, 1.0)
    assert x.shape == (51,)
    np.testing.assert_array_equal(x[24:], x0_via_points(REST, GOAL, 1.0).ravel())
    model = BpnnModel.load(small_model[0], ARM)
    assert model.W1.shape[0] == 51 and model.W2.shape[1] == 27
    assert model.predict_adjustment(x).shape == (27,)
    ou = model.via_points(REST, GOAL, 1.0)
    assert ou.shape == (3, 3, 3) and np.all(np.isfinite(ou))


@pytest.mark.slow
def test_model_file_round_trip_and_corrupt_or_foreign_files(small_model, tmp_path):
    path, *_ = small_model
    model = BpnnModel.load(path, ARM)
    x = network_input(REST, rest_state([1.0, -0.5, 1.0]), 1.0)
    model.save(tmp_path / "copy.npz")
    assert np.array_equal(BpnnModel.load(tmp_path / "copy.npz").predict_adjustment(x),
                          model.predict_adjustment(x))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelFileError, match="corrupt"):
        BpnnModel.load(truncated)
    with pytest.raises(ModelFileError, match="not found"):
        BpnnModel.load(tmp_path / "missing.npz")
    other = ARM.scaled(payload_factor=1.5)
    with pytest.raises(ModelFileError, match="trained for arm"):
        BpnnModel.load(path, other)
    with pytest.raises(ModelFileError, match="trained for arm"):
        Planner(other, model=path)


@pytest.mark.slow
def test_the_exemplar_of_a_training_request_is_its_own_pso_correction(small_model):
    path, _, goals, via = small_model
    model = BpnnModel.load(path, ARM)
    assert model.n_exemplars == len(goals)
    for i in (0, 17, 35):
        goal = rest_state(goals[i])
        x0 = x0_via_points(REST, goal, 1.0)
        ex = model.exemplar_via_points(REST, goal, 1.0, k=3)
        assert ex.shape == (3,) + x0.shape
        # nearest first: the request itself (stored in float32)
        np.testing.assert_allclose(ex[0], via[i], rtol=1e-5, atol=1e-5 * np.abs(via[i]).max())
        assert not np.allclose(ex[1], via[i], rtol=1e-3)
    assert model.exemplar_via_points(REST, rest_state(goals[0]), 1.0, k=0).shape[0] == 0


@pytest.mark.slow
def test_exemplars_never_make_a_plan_worse_than_the_network_alone(small_model):
    path, *_ = small_model
    # the first round only: the refinement starts from each one's best, so it is not monotone
    with_ex = Planner(ARM, model=path, refine=0, blended_steps=0)
    alone = Planner(ARM, model=path, exemplars=0, refine=0, blended_steps=0)
    rng = np.random.default_rng(3)
    chosen = set()
    for g in rng.uniform([0.4, -1.1, 0.4], [1.4, -0.3, 1.4], size=(8, 3)):
        a, b = with_ex.plan(REST, g, 1.0, "bpnn"), alone.plan(REST, g, 1.0, "bpnn")
        assert a.objective <= b.objective  # the candidates are a superset
        assert b.candidate.source in (CandidateSource.NETWORK, CandidateSource.QC)
        chosen.add(a.candidate.source)
    assert CandidateSource.EXEMPLAR in chosen  # ...and on some requests they are the better one
    with pytest.raises(ValueError, match="exemplars must be >= 0"):
        Planner(ARM, model=path, exemplars=-1)


@pytest.mark.slow
def test_a_model_without_exemplars_plans_with_the_network_and_bad_ones_are_refused(small_model,
                                                                                  tmp_path):
    path, *_ = small_model
    model = BpnnModel.load(path, ARM)
    bare = dataclasses.replace(model, exemplar_keys=None, exemplar_outputs=None)
    bare.save(tmp_path / "bare.npz")
    loaded = BpnnModel.load(tmp_path / "bare.npz", ARM)
    assert loaded.n_exemplars == 0
    res = Planner(ARM, model=loaded).plan(REST, [1.0, -0.5, 1.0], 1.0, "bpnn")
    assert res.candidate.source in (CandidateSource.NETWORK, CandidateSource.QC)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["exemplar_outputs"] = arrays["exemplar_outputs"][:, :5]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ModelFileError, match="exemplars: keys"):
        BpnnModel.load(tmp_path / "bad.npz")


@pytest.mark.slow
def test_out_of_domain_bpnn_request_falls_back_to_seeded_pso_and_says_so(small_model):
    path, *_ = small_model
    planner = Planner(ARM, model=path, fallback_pso=PsoSettings(particles=8, iterations=3,
                                                                polish_iterations=3))
    res = planner.plan(REST, [-2.0, 1.0, -2.0], 1.0, "bpnn")
    assert res.fallback
    assert res.candidate.source is CandidateSource.PSO
    assert any("outside the model's training domain" in w and "goal position of joint 1" in w
               for w in res.warnings)
    assert_no_worse_than_qc(ARM, res, REST, [-2.0, 1.0, -2.0], strictly=True)


def test_bpnn_without_model_is_refused():
    with pytest.raises(NoModelError, match="needs a trained model") as e:
        Planner(ARM).plan(REST, GOAL, 1.0, "bpnn")
    assert error_code(e.value) is ErrorCode.NO_MODEL
    # a request that is also malformed is refused for that first
    with pytest.raises(PlanningRequestError, match="duration must be positive") as e:
        Planner(ARM).plan(REST, GOAL, 0.0, "bpnn")
    assert error_code(e.value) is ErrorCode.INVALID_REQUEST


# --------------------------------------------------------------------------- the API

@pytest.mark.parametrize("start,goal,duration,method,match", [
    ([0, 0], [1, 1, 1], 1.0, "qc", "start: expected 3 joints, got 2"),
    ([0, 0, 0], [1, 1, 1, 1], 1.0, "qc", "goal: expected 3 joints, got 4"),
    ([0, 0, 0], [[1, 1], [1, 1], [1, 1]], 1.0, "qc", r"goal: expected 3 joint positions .* shape \(3, 2\)"),
    ([0, 0, 0], ["a", 1, 1], 1.0, "qc", "goal: expected numbers"),
    ([0, 0, 0], [1, float("nan"), 1], 1.0, "qc", "goal position of joint 2 .* not a finite"),
    ([0, 0, 0], [1, 1, 2.5], 1.0, "qc", r"goal position of joint 3 .* outside the joint limits"),
    ([-3.0, 0, 0], [1, 1, 1], 1.0, "qc", "start position of joint 1 .* outside the joint limits"),
    ([0, 0, 0], [1, 1, 1], 0.0, "qc", "duration must be positive"),
    ([0, 0, 0], [1, 1, 1], -1.0, "qc", "duration must be positive"),
    ([0, 0, 0], [1, 1, 1], float("inf"), "qc", "duration must be a finite"),
    ([0, 0, 0], [1, 1, 1], 1.0, "magic", "method 'magic' is unknown"),
])
def test_malformed_requests_get_precise_messages(start, goal, duration, method, match):
    with pytest.raises(PlanningRequestError, match=match):
        validate_request(ARM, start, goal, duration, method)
    with pytest.raises(PlanningRequestError, match=match):
        Planner(ARM).plan(start, goal, duration, method)


def test_wrong_joint_names_are_refused():
    with pytest.raises(PlanningRequestError, match="joint_names"):
        validate_request(ARM, [0, 0, 0], [1, 1, 1], 1.0, "qc", ["a", "b", "c"])


def test_qc_plan_is_the_quintic_and_reports_its_J():
    """At the paper's 1 ms the spec's J (17182 within 0.3 %, physics-spec.md); at the
    planner's default 4 ms within 0.3 % of the 1 ms value."""
    res = Planner(ARM, dt=1e-3).plan([0, 0, 0], [1.5, -1.0, 2.0], 1.0, "qc")
    assert res.objective == res.objective_qc == pytest.approx(17182.0, rel=3e-3)
    fast = Planner(ARM).plan([0, 0, 0], [1.5, -1.0, 2.0], 1.0, "qc")
    assert fast.objective == pytest.approx(res.objective, rel=3e-3)
    assert res.trajectory == qc_trajectory(REST, GOAL, 1.0, ARM.joint_names)
    d = res.to_dict()
    assert set(d) >= {"joint_names", "points", "objective", "objective_qc", "method",
                      "planning_time", "warnings"}


@pytest.mark.slow
def test_plan_accepts_full_states_with_velocity_and_acceleration():
    start = np.array([[0.0, 0.5, 0.0], [0.2, 0.0, 1.0], [0.0, 0.0, 0.0]])
    res = Planner(ARM, pso=QUICK).plan(start, [1.0, 1.0, 1.0], 1.5, "pso", seed=1)
    pos, vel, acc = res.trajectory.at_time(0.0)
    assert np.allclose(pos, start[:, 0]) and np.allclose(vel, start[:, 1])
    assert np.allclose(acc, start[:, 2])
    assert res.trajectory.duration == 1.5
    assert_no_worse_than_qc(ARM, res, start, [1.0, 1.0, 1.0], strictly=True)
    # objective equals the J of the returned trajectory (no stale numbers)
    times, coeffs = res.trajectory.knot_times, res.trajectory.coefficients[None]
    planner_dt = Planner(ARM).dt
    assert objective_batch(ARM, times, coeffs, planner_dt)[0] == pytest.approx(res.objective, rel=1e-9)


def test_bpnn_mirror_symmetry_the_mirror_plan_has_the_same_J():
    """theta -> -theta maps a plan to one with the same J under both models (no gravity)."""
    from flexarm_planner.trainer.train import mirror_augment
    from flexarm_planner.physics.coupled import coupled_objective_batch

    goal = rest_state([1.1, -0.4, 0.9])
    via = pso_search(ARM, REST, goal, 1.0, QUICK, seed=0).via_points
    times, c = via_point_coefficients(REST, goal, via[None], 1.0)
    _, cm = via_point_coefficients(-REST, -goal, -via[None], 1.0)
    assert objective_batch(ARM, times, cm)[0] == pytest.approx(objective_batch(ARM, times, c)[0],
                                                                rel=1e-12)
    assert coupled_objective_batch(ARM, times, cm)[0] == pytest.approx(
        coupled_objective_batch(ARM, times, c)[0], rel=1e-12)
    # augmentation: a mirrored copy per new request, none for a request already present,
    # none that would leave the joint limits
    goals = np.stack([goal, -goal, rest_state([2.3, 0.0, 0.0])])
    vias = np.stack([via, -via, np.zeros((3, 3, 3))])
    vias[2, ..., 0] = 2.3
    starts = np.zeros_like(goals)
    starts[2, 0, 0] = -2.35  # its mirror start (2.35) is inside, the mirror goal too: added
    s, g, d, v = mirror_augment(ARM, starts, goals, np.ones(3), vias)
    assert len(g) == 4 and np.allclose(g[3], -goals[2]) and np.allclose(v[3], -vias[2])
    starts[2, 0, 0] = 2.35
    goals[2, 0, 0] = -2.356194490192345 - 0.0  # at the limit: mirror stays inside
    vias[2, 0, 0, 0] = -2.4  # a via-point beyond the limit: its mirror is left out
    s, g, d, v = mirror_augment(ARM, starts, goals, np.ones(3), vias)
    assert len(g) == 3


# --------------------------------------------------------------------------- request and outcome

def test_validate_request_returns_the_frozen_request_with_its_derived_values():
    from flexarm_planner.planning.qc import motion_scale, request_features, x0_via_points

    req = validate_request(ARM, [0, 0, 0], [1.0, 0.5, -1.0], 1.2, "pso", seed=4, n_via=3)
    assert isinstance(req, PlanRequest)
    assert req.start.shape == req.goal.shape == (3, 3) and req.goal[:, 0].tolist() == [1.0, 0.5, -1.0]
    assert req.duration == 1.2 and req.method == "pso" and req.seed == 4 and req.n_via == 3
    assert req.joint_names == tuple(ARM.joint_names)
    np.testing.assert_array_equal(req.x0, x0_via_points(req.start, req.goal, 1.2, 3))
    np.testing.assert_array_equal(req.scale, motion_scale(req.start, req.goal, 1.2, 3))
    np.testing.assert_array_equal(req.features, request_features(req.start, req.goal, 1.2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        req.duration = 2.0
    for a in (req.start, req.goal, req.x0, req.scale, req.features):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0


def test_validate_request_does_not_alias_the_callers_array():
    goal = np.zeros((3, 3))
    goal[:, 0] = [1.0, 0.5, -1.0]
    req = validate_request(ARM, REST, goal, 1.0, "qc")
    goal[0, 0] = 2.0
    assert req.goal[0, 0] == 1.0 and goal.flags.writeable


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed_is_refused(seed):
    with pytest.raises(PlanningRequestError, match="seed must be a non-negative integer"):
        validate_request(ARM, REST, GOAL, 1.0, "pso", seed=seed)


def test_planner_request_uses_the_models_via_point_count():
    planner = Planner(ARM, model=default_model_path())
    assert planner.request(REST, GOAL, 1.0, "bpnn").n_via == planner.model.n_via
    assert planner.request(REST, GOAL, 1.0, "qc").n_via == planner.pso.n_via
    req = planner.request(REST, GOAL, 1.0, "qc")
    a, b = planner.plan_request(req), planner.plan(REST, GOAL, 1.0, "qc")
    assert a.trajectory == b.trajectory and a.objective == b.objective


@pytest.mark.parametrize("candidate, text", [
    (Candidate(CandidateSource.QC), "qc"),
    (Candidate(CandidateSource.PSO), "pso"),
    (Candidate(CandidateSource.PSO, scale=0.5), "pso x0.5"),
    (Candidate(CandidateSource.NETWORK), "network"),
    (Candidate(CandidateSource.NETWORK, scale=0.75), "network x0.75"),
    (Candidate(CandidateSource.NETWORK, scale=0.25), "network x0.25"),
    (Candidate(CandidateSource.EXEMPLAR, exemplar=1), "exemplar 1"),
    (Candidate(CandidateSource.EXEMPLAR, exemplar=12), "exemplar 12"),
    (Candidate(CandidateSource.NETWORK, head=3), "network head 3"),
    (Candidate(CandidateSource.NETWORK, head=2, scale=0.5), "network head 2 x0.5"),
])
def test_candidate_strings_are_the_services_and_parse_back(candidate, text):
    assert str(candidate) == text
    assert Candidate.parse(text) == candidate


@pytest.mark.parametrize("candidate, fields", [
    (Candidate(CandidateSource.QC), ("qc", 0, 0, 0.0, 0)),
    (Candidate(CandidateSource.QC, refined=2), ("qc", 0, 0, 0.0, 2)),
    (Candidate(CandidateSource.PSO), ("pso", 0, 0, 1.0, 0)),
    (Candidate(CandidateSource.PSO, scale=0.5), ("pso", 0, 0, 0.5, 0)),
    (Candidate(CandidateSource.NETWORK), ("network", 1, 0, 1.0, 0)),
    (Candidate(CandidateSource.NETWORK, scale=0.75, refined=3), ("network", 1, 0, 0.75, 3)),
    (Candidate(CandidateSource.NETWORK, head=3, refined=5), ("network", 3, 0, 1.0, 5)),
    (Candidate(CandidateSource.EXEMPLAR, exemplar=2, refined=7), ("exemplar", 0, 2, 1.0, 7)),
])
def test_candidates_are_the_services_fields_and_read_back_from_them(candidate, fields):
    """The service's candidate_* fields and refinement_steps (0 where one does not apply; the
    quintic's scale 0: it has no correction), and back without the string."""
    names = ("candidate_source", "candidate_head", "candidate_exemplar", "candidate_scale",
             "refinement_steps")
    assert candidate.fields() == dict(zip(names, fields))
    assert Candidate.from_fields(*fields) == candidate


@pytest.mark.parametrize("fields, match", [
    (("", 0, 0, 0.0, 0), "is not a valid CandidateSource"),
    (("qc", 1, 0, 0.0, 0), "candidate_head 1 is given for source qc"),
    (("network", 1, 2, 1.0, 0), "candidate_exemplar 2 is given for source network"),
    (("qc", 0, 0, 1.0, 0), "candidate_scale 1.0 is given for source qc"),
    (("network", 0, 0, 1.0, 0), "heads count from 1"),
    (("exemplar", 0, 0, 1.0, 0), "exemplar rank"),
    (("pso", 0, 0, 0.0, 0), "scale 0.0 is not valid for source pso"),
    (("network", 1, 0, 1.0, -1), "refined counts steps"),
])
def test_fields_of_no_candidate_are_refused(fields, match):
    with pytest.raises(ValueError, match=match):
        Candidate.from_fields(*fields)


@pytest.mark.parametrize("kw, match", [
    (dict(source=CandidateSource.EXEMPLAR), "exemplar rank"),
    (dict(source=CandidateSource.NETWORK, exemplar=1), "exemplar rank"),
    (dict(source=CandidateSource.EXEMPLAR, exemplar=0), "counts from 1"),
    (dict(source=CandidateSource.QC, scale=0.5), "not valid for source qc"),
    (dict(source=CandidateSource.NETWORK, scale=1.5), "not valid for source network"),
    (dict(source="magic"), "magic"),
    (dict(source=CandidateSource.NETWORK, head=0), "heads count from 1"),
    (dict(source=CandidateSource.PSO, head=2), "only the network has several"),
])
def test_impossible_candidates_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Candidate(**kw)


@pytest.mark.parametrize("text", ["", "network x", "network 0.5", "exemplar", "exemplar one",
                                  "rrt", "qc x0.5", "network x1", "network head 1",
                                  "network head", "network head x0.5", "pso head 2",
                                  "network head 02", "network x0.5 head 2"])
def test_candidate_parse_refuses_other_text(text):
    with pytest.raises(ValueError, match="not a candidate"):
        Candidate.parse(text)


def test_fallback_is_set_exactly_when_a_fallback_answered():
    """In the domain the first round answers (no fallback, no warning); outside it the seeded
    PSO (fallback, its warning); qc never falls back; the method is always the request's, also
    when the seeded PSO answered a bpnn request."""
    planner = Planner(ARM, model=default_model_path(),
                      fallback_pso=PsoSettings(particles=6, iterations=3, polish_iterations=2))
    inside = planner.plan(REST, [1.0, 0.5, -1.0], 1.0, "bpnn")
    assert not inside.fallback and not inside.warnings
    assert inside.outcome is PlanOutcome.PLANNED
    assert inside.candidate.source in (CandidateSource.NETWORK, CandidateSource.EXEMPLAR)
    moving = REST.copy()
    moving[0, 1] = 0.3  # the model knows rest-to-rest motions only
    outside = planner.plan(moving, [1.0, 0.5, -1.0], 1.2, "bpnn")
    assert outside.method == "bpnn" and outside.fallback
    assert any("outside the model's training domain" in w for w in outside.warnings)
    assert outside.candidate.source in (CandidateSource.PSO, CandidateSource.QC)
    assert outside.to_dict()["fallback"] is True and outside.to_dict()["method"] == "bpnn"
    assert outside.outcome is {CandidateSource.PSO: PlanOutcome.OUTSIDE_DOMAIN,
                               CandidateSource.QC: PlanOutcome.QC_NOT_BEATEN}[
        outside.candidate.source]
    assert outside.to_dict()["outcome"] == outside.outcome.name
    qc = planner.plan(REST, GOAL, 1.0, "qc")
    assert (qc.method, qc.fallback, qc.candidate) == ("qc", False, Candidate(CandidateSource.QC))
    assert qc.outcome is PlanOutcome.PLANNED
    for res in (inside, outside, qc):
        assert res.fallback == res.outcome.fallback


def test_the_package_exports_the_public_api_without_loading_it_at_import():
    import subprocess
    import sys

    import flexarm_planner
    from flexarm_planner.planning.request import PlanRequest as Defined

    assert flexarm_planner.PlanRequest is Defined and flexarm_planner.Planner is Planner
    assert set(flexarm_planner.__all__) <= set(dir(flexarm_planner))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        flexarm_planner.nothing  # noqa: B018
    code = "import sys, flexarm_planner; print('numba' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_searches_says_which_requests_start_a_pso_search():
    """pso always; bpnn only outside the model's domain (here: a 3 s move, the shipped model
    covers 0.5-2.5 s); qc and bpnn inside the domain never (the CLI warms up for a search)."""
    p = Planner(ARM, model=default_model_path())
    z, g = [0.0, 0.0, 0.0], [1.0, 0.5, -1.0]
    assert p.searches(p.request(z, g, 1.0, "pso"))
    assert p.searches(p.request(z, g, 3.0, "bpnn"))
    assert not p.searches(p.request(z, g, 1.0, "bpnn"))
    assert not p.searches(p.request([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn"))
    assert not p.searches(p.request(z, g, 3.0, "qc"))
