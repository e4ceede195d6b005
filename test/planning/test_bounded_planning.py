"""Bounded planning time and trivial requests (issue 18), read like the spec:

* an allowed planning time per request, honoured by every method (the PSO is anytime, the
  bpnn path's fallback search too); the result says whether the deadline cut the search;
* requests whose QC already has negligible vibration (or no motion) are answered with QC at
  once, with an accurate note and no warning, and no search is started;
* long motions are scored at a fixed number of steps per motion, as accurate as 1 ms.
"""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning import planner as planner_module
from flexarm_planner.planning.planner import CandidateSource, PlanOutcome, Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import (NEGLIGIBLE_VIBRATION, motion_energy, qc_trajectory,
                                         relative_vibration, x0_via_points)
from flexarm_planner.resources import default_model_path

ARM = default_arm()
ZERO = [0.0, 0.0, 0.0]
GOAL = [1.0, 0.5, -1.0]
#: What a plan may overrun its allowed planning time by in these tests: one chunk of the
#: search's evaluations (4 ms) slowed down by a loaded machine, and the selection step.  The
#: benchmark (benchmarks/bench_deadline.py) measures the overrun itself (target <= 20 ms).
OVERRUN = 0.05


@pytest.fixture(scope="module")
def planner():
    p = Planner(ARM, model=default_model_path())
    p.warm_up()
    return p


@pytest.fixture
def no_search(monkeypatch):
    """Makes any PSO search started by the planner fail the test."""
    def forbidden(*args, **kwargs):
        raise AssertionError("a search was started")
    monkeypatch.setattr(planner_module, "pso_search", forbidden)


# ---------------------------------------------------------------------------- the allowed time

def test_a_pso_request_with_a_0_2_s_allowance_returns_its_best_so_far_in_time(planner):
    res = planner.plan(ZERO, GOAL, 1.0, "pso", allowed_planning_time=0.2)
    assert res.planning_time <= 0.2 + OVERRUN       # the default search takes seconds
    assert res.deadline_reached and res.allowed_planning_time == 0.2
    assert res.objective <= res.objective_qc         # never worse than QC
    assert res.candidate.source is CandidateSource.PSO and res.objective < res.objective_qc
    assert any("allowed planning time of 0.2 s ended the PSO search" in w for w in res.warnings)
    assert not res.fallback and not res.negligible_vibration
    assert res.outcome is PlanOutcome.DEADLINE_CUT
    assert res.to_dict()["outcome"] == "DEADLINE_CUT"


def test_an_allowance_shorter_than_any_iteration_still_answers_no_worse_than_qc(planner):
    res = planner.plan(ZERO, GOAL, 1.0, "pso", allowed_planning_time=1e-3)
    assert res.deadline_reached and res.objective <= res.objective_qc
    assert res.planning_time <= 1e-3 + OVERRUN


def test_the_bpnn_fallback_search_respects_the_allowance(planner):
    # outside the model's domain (0.5-2.5 s): the seeded short PSO answers
    res = planner.plan([0.3, -0.2, 0.1], GOAL, 3.0, "bpnn", allowed_planning_time=0.05)
    assert res.fallback and res.candidate.source in (CandidateSource.PSO, CandidateSource.QC)
    assert res.planning_time <= 0.05 + OVERRUN
    assert res.deadline_reached
    # outside the domain outranks the cut (deadline_reached says it); the quintic, if it
    # answered, outranks both
    assert res.outcome is {CandidateSource.PSO: PlanOutcome.OUTSIDE_DOMAIN,
                           CandidateSource.QC: PlanOutcome.QC_NOT_BEATEN}[res.candidate.source]
    assert any("ended the short PSO search" in w for w in res.warnings)
    assert res.objective <= res.objective_qc


def test_without_an_allowance_nothing_is_cut():
    quick = Planner(ARM, pso=PsoSettings(particles=8, iterations=3, polish_iterations=2))
    res = quick.plan(ZERO, GOAL, 1.0, "pso")
    assert res.allowed_planning_time is None and not res.deadline_reached
    assert res.outcome is PlanOutcome.PLANNED
    d = res.to_dict()
    assert d["allowed_planning_time"] is None and d["deadline_reached"] is False


def test_an_allowance_that_is_not_cut_changes_nothing():
    quick = Planner(ARM, pso=PsoSettings(particles=8, iterations=3, polish_iterations=2))
    free = quick.plan(ZERO, GOAL, 1.0, "pso", seed=3)
    timed = quick.plan(ZERO, GOAL, 1.0, "pso", seed=3, allowed_planning_time=600.0)
    assert not timed.deadline_reached and timed.allowed_planning_time == 600.0
    np.testing.assert_array_equal(timed.trajectory.knots, free.trajectory.knots)
    assert timed.objective == free.objective and timed.warnings == free.warnings == []


@pytest.mark.parametrize("value, match", [
    (0.0, "allowed_planning_time must be a positive, finite number of seconds, got 0.0"),
    (-1.0, "allowed_planning_time must be a positive, finite number of seconds, got -1.0"),
    (float("nan"), "allowed_planning_time must be a positive, finite number of seconds, got nan"),
    (float("inf"), "allowed_planning_time must be a positive, finite number of seconds, got inf"),
    ("soon", "allowed_planning_time: expected a number of seconds, got 'soon'"),
])
def test_a_bad_allowance_is_refused_with_a_precise_message(value, match):
    with pytest.raises(PlanningRequestError, match=match):
        Planner(ARM).plan(ZERO, GOAL, 1.0, "qc", allowed_planning_time=value)


# ---------------------------------------------------------------------------- trivial requests

def _quickest(plan, tries: int = 3):
    """The result of the quickest of ``tries`` identical plans: the planner's own clock is wall
    time, and a busy machine may deschedule one call for longer than the whole answer takes
    (no search runs in these: ``no_search`` fails the test if one starts)."""
    return min((plan() for _ in range(tries)), key=lambda r: r.planning_time)


@pytest.mark.parametrize("method", ["pso", "bpnn"])
def test_a_zero_motion_is_answered_with_qc_at_once_without_a_search(planner, no_search, method):
    res = _quickest(lambda: planner.plan(ZERO, ZERO, 1.0, method, allowed_planning_time=5.0))
    assert res.planning_time < 0.010                  # the planner's own clock
    assert res.candidate.source is CandidateSource.QC and res.method == method
    assert res.objective == res.objective_qc == 0.0
    assert res.negligible_vibration and not res.fallback and not res.deadline_reached
    assert res.outcome is PlanOutcome.NEGLIGIBLE_VIBRATION
    assert res.warnings == []                         # no false "worse than the quintic"
    assert res.note == ("the request does not make the arm vibrate (J_qc = 0): answered with "
                        "the quintic (qc) at once, no search")


@pytest.mark.parametrize("method", ["pso", "bpnn"])
def test_a_60_s_motion_is_answered_with_qc_at_once_without_a_search(planner, no_search, method):
    res = _quickest(lambda: planner.plan(ZERO, GOAL, 60.0, method))
    assert res.planning_time < 0.010
    assert res.candidate.source is CandidateSource.QC and res.negligible_vibration
    assert res.outcome is PlanOutcome.NEGLIGIBLE_VIBRATION
    assert res.warnings == [] and not res.fallback
    assert 0 < res.objective == res.objective_qc
    assert res.note.startswith(f"the quintic's vibration is negligible (J_qc = "
                               f"{res.objective_qc:.3g}, ")
    assert res.note.endswith(f"of the motion's spring energy, at most {NEGLIGIBLE_VIBRATION:g}): "
                             "answered with the quintic (qc) at once, no search")
    np.testing.assert_array_equal(res.trajectory.knots,
                                  qc_trajectory(rest_state(ZERO), rest_state(GOAL), 60.0).knots)


def test_a_1_s_motion_is_not_negligible_and_is_searched():
    quick = Planner(ARM, pso=PsoSettings(particles=8, iterations=3, polish_iterations=2))
    res = quick.plan(ZERO, GOAL, 1.0, "pso")
    assert not res.negligible_vibration and res.note == ""
    assert res.outcome is PlanOutcome.PLANNED
    assert res.candidate.source is CandidateSource.PSO and res.objective < res.objective_qc


def test_the_threshold_is_a_setting_zero_searches_every_moving_request():
    strict = Planner(ARM, pso=PsoSettings(particles=4, iterations=1, polish_iterations=0),
                     negligible_vibration=0.0)
    res = strict.plan(ZERO, GOAL, 60.0, "pso")
    assert not res.negligible_vibration          # the 60 s motion was searched this time
    assert strict.plan(ZERO, ZERO, 1.0, "pso").negligible_vibration  # J_qc = 0 stays trivial


def test_motion_energy_is_the_spring_energy_of_a_deflection_as_large_as_the_motion():
    s, g = rest_state(ZERO), rest_state(GOAL)
    x0 = x0_via_points(s, g, 1.0)
    expected = 0.5 * np.sum(ARM.stiffness * np.square(GOAL))
    assert motion_energy(ARM.stiffness, s, g, x0) == pytest.approx(expected, rel=1e-12)
    # a start velocity brought back to the start position moves the arm: energy > 0
    moving = s.copy()
    moving[0, 1] = 1.0
    x0m = x0_via_points(moving, s, 1.0)
    assert motion_energy(ARM.stiffness, moving, s, x0m) > 0
    assert motion_energy(ARM.stiffness, s, s, x0_via_points(s, s, 1.0)) == 0.0


def test_relative_vibration_of_no_vibration_is_zero_and_of_vibration_without_motion_inf():
    assert relative_vibration(0.0, 0.0) == 0.0
    assert relative_vibration(0.0, 5.0) == 0.0
    assert relative_vibration(1.0, 0.0) == float("inf")
    assert relative_vibration(2.0, 4.0) == 0.5


# ---------------------------------------------------------------------------- resolution

@pytest.mark.parametrize("T", [10.0, 60.0])
def test_the_planners_objective_of_a_long_motion_matches_the_1ms_objective(T):
    """500 steps per motion beyond 2 s (4 ms up to 2 s): J within 3e-3 of J at 1 ms."""
    res = Planner(ARM).plan(ZERO, GOAL, T, "qc")
    traj = res.trajectory
    J_1ms = objective_batch(ARM, traj.knot_times, traj.coefficients[None], 1e-3)[0]
    assert res.objective == pytest.approx(J_1ms, rel=3e-3)
    assert Planner(ARM, resolution_duration=None).plan(ZERO, GOAL, T, "qc").objective \
        == pytest.approx(J_1ms, rel=3e-3)


# ---------------------------------------------------------------------------- warm-up

def _loaded_kernels() -> dict:
    """name -> number of compiled (or cache-loaded) signatures of every numba kernel."""
    from numba.core.registry import CPUDispatcher

    from flexarm_planner.physics import coupled, dynamics, kernels, trajectory, vibration
    from flexarm_planner.planning import pso, qc

    out = {}
    for module in (coupled, dynamics, kernels, trajectory, vibration, planner_module, pso, qc):
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher):
                out[f"{obj.py_func.__module__}.{name}"] = len(obj.overloads)
    return out


def test_after_warm_up_no_plan_loads_a_kernel():
    """The first request's allowed planning time is spent planning, not loading kernels (a
    read-only request array is a signature of its own: the warm-up plans through plan())."""
    p = Planner(ARM, model=default_model_path())
    p.warm_up()
    before = _loaded_kernels()
    p.plan(ZERO, GOAL, 1.0, "pso", allowed_planning_time=0.05)
    p.plan(ZERO, GOAL, 1.0, "pso", seed=1, allowed_planning_time=0.05)
    p.plan(ZERO, GOAL, 1.0, "bpnn", allowed_planning_time=0.05)
    p.plan([0.3, -0.2, 0.1], GOAL, 1.2, "bpnn", allowed_planning_time=0.05)
    p.plan([0.3, -0.2, 0.1], GOAL, 3.0, "bpnn", allowed_planning_time=0.05)  # outside: PSO
    p.plan(ZERO, GOAL, 60.0, "pso")
    p.plan(ZERO, GOAL, 1.0, "qc")
    assert _loaded_kernels() == before
