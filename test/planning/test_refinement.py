"""Online Gauss-Newton refinement of a bpnn plan (issue 13, item 3: "a few batched refinement
steps online"): the step is a descent direction of J (checked against central differences of
the compiled objective, an independent computation), it lowers J on random requests, and the
planner keeps a refined plan only when it is better and inside every limit."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexarm_planner.evaluation.protocol import general_requests
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.kernels import gauss_newton_kernel
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning import planner as planner_module
from flexarm_planner.planning.planner import Candidate, CandidateSource, Planner
# the refinement's constants live in planning.refinement since planner.py's split
from flexarm_planner.planning.refinement import (LINEAR_STRIDE, REFINE_DAMPING,
                                                 REFINE_PER_SEGMENT, REFINE_STRIDE,
                                                 linear_per_segment)
from flexarm_planner.planning.qc import via_point_coefficients, x0_via_points
from flexarm_planner.resources import default_model_path

ARM = default_arm()


def _J(start, goal, via_sets, T):
    times, coeffs = via_point_coefficients(start, goal, via_sets, T)
    return objective_batch(ARM, times, coeffs, dt=T / 400)


def _step(start, goal, via, T):
    out = np.empty_like(via)
    gauss_newton_kernel(start, goal, np.ascontiguousarray(via), T, REFINE_PER_SEGMENT,
                        ARM.arrays(), REFINE_DAMPING, REFINE_STRIDE, out)
    return out


@pytest.mark.parametrize("index", range(4))
def test_the_step_is_a_descent_direction_of_J_and_lowers_it(index):
    starts, goals, durations = general_requests(ARM, 4, 2020)
    s, g, T = rest_state(starts[index]), rest_state(goals[index]), float(durations[index])
    x0 = x0_via_points(s, g, T)
    step = _step(s, g, x0, T)
    # central differences of the compiled objective along the step: dJ/de at e = 0
    e = 1e-4
    Jm, J0, Jp = _J(s, g, np.stack([x0 - e * step, x0, x0 + e * step]), T)
    assert (Jp - Jm) / (2 * e) < 0.0
    # the linearised model's step itself (or its half) lowers J a lot from the quintic
    assert min(_J(s, g, np.stack([x0 + step, x0 + 0.5 * step]), T)) < 0.8 * J0


def test_no_motion_gives_no_step():
    s = rest_state([0.4, -0.3, 0.2])
    step = _step(s, s, x0_via_points(s, s, 1.0), 1.0)
    assert np.all(step == 0.0)


@pytest.fixture(scope="module")
def planners():
    """The first round alone, and the paper model's refinement alone (the default's blended
    step after it trades paper J for the coupled model's: tested further down)."""
    return (Planner(ARM, model=default_model_path(), refine=0, blended_steps=0),
            Planner(ARM, model=default_model_path(), refine_model="paper",
                    coupled_guard=False))


def test_refined_plans_are_never_worse_and_keep_the_limits(planners):
    plain, refined = planners
    starts, goals, durations = general_requests(ARM, 12, 2020)
    gained = 0
    for s, g, T in zip(starts, goals, durations):
        a, b = plain.plan(s, g, T, "bpnn"), refined.plan(s, g, T, "bpnn")
        assert b.objective <= a.objective * (1 + 1e-12)
        assert b.objective <= b.objective_qc
        traj = b.trajectory
        assert limit_ratio(ARM, traj.knot_times, traj.coefficients) <= 1.0
        pos = traj.at_time(np.linspace(0.0, T, 400))[0]
        assert np.all((pos >= ARM.lower - 1e-9) & (pos <= ARM.upper + 1e-9))
        gained += b.candidate.refined > 0
        assert b.candidate.refined == 0 or b.objective < a.objective
    assert gained >= 6  # refinement helps on most requests


def test_refinement_honours_the_allowed_planning_time(planners):
    _, refined = planners
    starts, goals, durations = general_requests(ARM, 1, 2020)
    res = refined.plan(starts[0], goals[0], durations[0], "bpnn", allowed_planning_time=1e-4)
    assert res.candidate.refined == 0  # no time for a step: the first round's answer


@pytest.mark.parametrize("candidate, text", [
    (Candidate(CandidateSource.NETWORK, refined=2), "network +gn2"),
    (Candidate(CandidateSource.NETWORK, scale=0.5, refined=1), "network x0.5 +gn1"),
    (Candidate(CandidateSource.EXEMPLAR, exemplar=1, refined=2), "exemplar 1 +gn2"),
    (Candidate(CandidateSource.QC, refined=1), "qc +gn1"),
    (Candidate(CandidateSource.NETWORK, head=4, refined=2), "network head 4 +gn2"),
])
def test_refined_candidates_print_and_parse_back(candidate, text):
    assert str(candidate) == text
    assert Candidate.parse(text) == candidate
    assert dataclasses.replace(candidate, refined=0) == Candidate.parse(text.split(" +gn")[0])


@pytest.mark.parametrize("text", ["network +gn0", "network +gn", "network +gnx", "qc +gn-1"])
def test_bad_refinement_counts_are_refused(text):
    with pytest.raises(ValueError, match="not a candidate"):
        Candidate.parse(text)


def test_bad_refine_setting_is_refused():
    with pytest.raises(ValueError, match="refine must be >= 0"):
        Planner(ARM, refine=-1)


def test_scoring_the_refinement_steps_without_qc_is_the_same_scoring():
    """The refinement scores its steps without QC again (``Scoring.score(with_qc=False)``): J, the
    joint-limit flags, knots and coefficients of each set equal those of the scoring with QC;
    a set beyond the joint limits is flagged in either."""
    planner = Planner(ARM)
    req = planner.request([0.2, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "pso")
    rng = np.random.default_rng(3)
    sets = req.x0 + 0.05 * rng.standard_normal((3,) + req.x0.shape)
    sets[2, 1, 0, 0] = ARM.upper[0] + 0.2  # a via-point beyond joint 1's upper limit
    J, inside, knots, coeffs = planner.scoring.score(req, sets)
    J2, inside2, knots2, coeffs2 = planner.scoring.score(req, sets, with_qc=False)
    assert J2.shape == (3,) and inside2.shape == (3,)
    np.testing.assert_array_equal(J2, J[1:])
    np.testing.assert_array_equal(inside2, inside)
    np.testing.assert_array_equal(knots2, knots[1:])
    np.testing.assert_array_equal(coeffs2, coeffs[1:])
    assert inside.tolist() == [True, True, False]
    np.testing.assert_allclose(J2, _J(req.start, req.goal, sets, 1.3), rtol=2e-3)


# ---------------------------------------------------------------- refinement on the linearised model

def _linear_J(tr, per_segment=None):
    """J of the compiled linearised model at ``per_segment`` steps per segment (None: the
    planner's, steps of at most LINEAR_STEP)."""
    from flexarm_planner.physics.kernels import linear_objective_kernel

    K = len(tr.knot_times) - 1
    steps = (per_segment or linear_per_segment(tr.duration, K)) * K
    J = np.empty(1)
    linear_objective_kernel(tr.knot_times, tr.coefficients[None], tr.duration / steps, steps,
                            ARM.arrays(), J)
    return J[0]


def _bpnn_plans(count, seed):
    planner = Planner(ARM, model=default_model_path())
    return [planner.plan(s, g, T, "bpnn").trajectory
            for s, g, T in zip(*general_requests(ARM, count, seed))]


def test_the_compiled_linearised_objective_converges_to_rk4_of_the_numpy_model():
    """linear_objective_kernel (exact steps of the model with its matrices frozen per step)
    against reference.linearized_objective (independent code, RK4 at 0.2 ms) on bpnn plans:
    within 8 % at steps of at most 10 ms (the planner's until 2026-12-21; its LINEAR_STEP of
    30 ms is chosen for the plans its steps make, not for J) and within 0.5 % at a quarter of
    them (measured: 7.4 % and 0.1 % at most), so the difference is the frozen matrices' error
    and falls with the step."""
    from flexarm_planner.physics.reference import linearized_objective

    for tr in _bpnn_plans(3, 2020):
        ref = linearized_objective(ARM, tr, "full", 2e-4)
        per = linear_per_segment(tr.duration, len(tr.knot_times) - 1, 1e-2)
        assert _linear_J(tr, per) == pytest.approx(ref, rel=8e-2)
        assert _linear_J(tr, 4 * per) == pytest.approx(ref, rel=5e-3)


def test_the_exact_linearised_step_needs_not_resolve_the_stiff_mode():
    """QC motions of 0.6-2.2 s in 20 steps (30-110 ms: omega h of 16 and more for the arm's
    stiffest mode, 529 rad/s, far past RK4's stability limit of 2.8): RK4 on the same model
    (reference.linearized_objective at that step) blows up, the exact step stays within a
    factor 2 of the RK4 reference at 0.2 ms, because it is exact for the frozen model and its
    error is that of the frozen matrices, not of the oscillation."""
    from flexarm_planner.physics.reference import linearized_objective
    from flexarm_planner.planning.qc import qc_trajectory

    for s, g, T in zip(*general_requests(ARM, 6, 2021)):
        tr = qc_trajectory(rest_state(s), rest_state(g), T)
        ref = linearized_objective(ARM, tr, "full", 2e-4)
        with np.errstate(over="ignore", invalid="ignore"):
            rk4 = linearized_objective(ARM, tr, "full", T / 20)
        assert not rk4 < 1e3 * ref  # nan or huge
        assert 0.5 < _linear_J(tr, 20) / ref < 2.0


@pytest.mark.parametrize("index", range(3))
def test_the_blended_step_is_a_descent_direction_of_the_blended_cost(index):
    """Central differences of 0.6 J/J_qc (paper) + 0.4 J/J_qc (linearised) along the step of
    blended_gauss_newton_kernel from X0 are negative, and the step or its half lowers it."""
    from flexarm_planner.physics.kernel_types import BlendedCost
    from flexarm_planner.physics.kernels import blended_gauss_newton_kernel
    from flexarm_planner.planning.qc import via_point_trajectory

    starts, goals, durations = general_requests(ARM, 3, 2021)
    s, g, T = rest_state(starts[index]), rest_state(goals[index]), float(durations[index])
    x0 = x0_via_points(s, g, T)

    def cost(via):
        tr = via_point_trajectory(s, g, via, T)
        return 0.6 * _J(s, g, via[None], T)[0] / Jp + 0.4 * _linear_J(tr) / Jl

    Jp = _J(s, g, x0[None], T)[0]
    Jl = _linear_J(via_point_trajectory(s, g, x0, T))
    step, seed = np.empty_like(x0), np.empty(1)
    blended_gauss_newton_kernel(np.ascontiguousarray(s), np.ascontiguousarray(g),
                                np.ascontiguousarray(x0), T, REFINE_PER_SEGMENT, ARM.arrays(),
                                REFINE_DAMPING, REFINE_STRIDE,
                                BlendedCost(0.6, Jp, linear_per_segment(T, len(x0) + 1),
                                            LINEAR_STRIDE, Jl), step, seed)
    e = 1e-4
    assert (cost(x0 + e * step) - cost(x0 - e * step)) / (2 * e) < 0.0
    assert min(cost(x0 + step), cost(x0 + 0.5 * step)) < 0.9 * cost(x0)
    # the seed's linearised J from the step's own run is linear_objective_kernel's (the planner
    # takes it instead of a run of its own); with the paper model alone there is none
    assert seed[0] == pytest.approx(Jl, rel=1e-9)
    blended_gauss_newton_kernel(np.ascontiguousarray(s), np.ascontiguousarray(g),
                                np.ascontiguousarray(x0), T, REFINE_PER_SEGMENT, ARM.arrays(),
                                REFINE_DAMPING, REFINE_STRIDE,
                                BlendedCost(1.0, Jp, linear_per_segment(T, len(x0) + 1),
                                            LINEAR_STRIDE, Jl), step, seed)
    assert np.isnan(seed[0])


def test_the_linearised_refinement_lowers_the_coupled_vibration_and_never_loses_to_qc():
    """refine_model='linearized' on 4 general requests: each plan no worse than QC under the
    paper model and the linearised one, inside the limits, and on average far less vibration
    on the coupled model (support.coupled_judge: DOP853 of the coupled equations, not the
    compiled RK4 that the linearised planner's coupled check runs) than the paper model's
    refinement alone (without the coupled guard, which takes the same steps where it
    catches a plan: test_coupled_guard.py).  "No worse than QC under the paper model" is
    judged by the paper model's DOP853 too (support.independent)."""
    from flexarm_planner.planning.qc import qc_trajectory
    from support.coupled_judge import coupled_J
    from support.independent import assert_no_worse_than_qc

    paper = Planner(ARM, model=default_model_path(), refine_model="paper", coupled_guard=False)
    linear = Planner(ARM, model=default_model_path(), refine_model="linearized")
    assert linear.refine == planner_module.REFINE_STEPS
    assert linear.blended_steps == planner_module.BLENDED_STEPS
    starts, goals, durations = general_requests(ARM, 4, 2020)

    ratios = {"paper": [], "linearized": []}
    for s, g, T in zip(starts, goals, durations):
        qc = qc_trajectory(rest_state(s), rest_state(g), T)
        for name, planner in (("paper", paper), ("linearized", linear)):
            res = planner.plan(s, g, T, "bpnn")
            tr = res.trajectory
            assert_no_worse_than_qc(ARM, res, s, g)
            assert limit_ratio(ARM, tr.knot_times, tr.coefficients) <= 1.0
            if name == "linearized":
                assert _linear_J(tr) <= _linear_J(qc) * (1 + 1e-9)
            ratios[name].append(coupled_J(tr) / coupled_J(qc))
    assert np.mean(ratios["linearized"]) < 0.8 * np.mean(ratios["paper"])


def test_an_unknown_refine_model_is_refused():
    with pytest.raises(ValueError, match="refine_model must be one of paper, linearized"):
        Planner(ARM, refine_model="coupled")
