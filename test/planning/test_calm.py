"""The fastest calm move (issue 15), read like the spec (docs/planning.md "Fastest calm move"):

* the answer meets the tolerance: its residual (recomputed on the returned plan) is at most
  the tolerance, and every shorter duration the search tried did not;
* no answer is shorter than the shortest duration at which the quintic keeps the motor
  limits, and a tolerance the bound itself meets is answered with the bound;
* a looser tolerance never gives a longer motion;
* no duration meeting the tolerance, or no time left, is a result without a plan;
* bad tolerances, a moving goal and a tolerance given with a duration are refused, one
  precise message each.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_planner.errors import MotorLimitError, PlanningRequestError
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.limits import check_trajectory, shortest_feasible_duration
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.planning.calm import (CalmSettings, CalmStatus, calm_requested,
                                           fastest_calm_move, predicted_residual,
                                           residual_amplitude, validate_tolerance)
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings

ARM = default_arm()
ZERO = [0.0, 0.0, 0.0]
GOAL = [1.0, 0.5, -1.0]
T_MIN = shortest_feasible_duration(ARM, rest_state(np.zeros(3)), rest_state(np.array(GOAL)))


@pytest.fixture(scope="module")
def planner():
    p = Planner(ARM, pso=PsoSettings(particles=8, iterations=4, polish_iterations=4))
    p.warm_up(["qc", "pso"])
    return p


@pytest.mark.parametrize("model", ["paper", "both"])
def test_the_answer_meets_the_tolerance_and_shorter_tried_durations_did_not(planner, model):
    settings = CalmSettings(model=model)
    res = fastest_calm_move(planner, ZERO, GOAL, "qc", 0.1, settings=settings)
    assert res.status is CalmStatus.MET and res.met
    assert res.plan.trajectory.duration == pytest.approx(res.duration, abs=1e-12)
    paper, coupled = residual_amplitude(ARM, res.plan.trajectory, settings)
    assert (res.residual_paper, res.residual_coupled) == (paper, coupled) or (
        model == "paper" and res.residual_paper == paper and math.isnan(res.residual_coupled))
    assert res.residual == predicted_residual(paper, coupled) <= 0.1
    if model == "both":
        assert res.residual == max(paper, coupled)
    else:
        assert math.isnan(coupled) and res.residual == paper
    shorter = res.durations < res.duration
    assert shorter.any() and np.all(res.residuals[shorter] > 0.1)
    # the bisection's last bracket: a failing duration within the resolution below the answer
    assert res.duration - res.durations[shorter].max() <= settings.resolution
    assert res.duration >= res.shortest_feasible == T_MIN
    assert check_trajectory(ARM, res.plan.trajectory) is None


def test_the_residual_is_the_largest_tip_excursion_after_the_stop():
    traj = Planner(ARM).plan(ZERO, GOAL, 1.0, "qc").trajectory
    settings = CalmSettings(window=2.0)
    paper, coupled = residual_amplitude(ARM, traj, settings)
    resp = paper_response(ARM, traj, settings.dt, t_after=2.0)
    after = resp.t > 1.0 + 1e-12
    assert after.sum() == 2000
    assert paper == pytest.approx(np.max(resp.end_effector_deflection[after]), rel=1e-12)
    sim = simulate(ARM, traj, 1e-4, t_after=2.0).metrics()["residual_amplitude"]
    assert coupled == pytest.approx(sim, rel=1e-3)  # RK4 at 2 ms against the 0.1 ms simulation


def test_a_pso_answer_meets_the_tolerance_within_the_motor_limits(planner):
    res = fastest_calm_move(planner, ZERO, GOAL, "pso", 0.2, seed=3)
    assert res.met and res.plan.method == "pso"
    assert res.residual == predicted_residual(*residual_amplitude(ARM, res.plan.trajectory))
    assert res.residual <= 0.2
    assert res.duration >= T_MIN
    assert check_trajectory(ARM, res.plan.trajectory) is None


def test_a_tolerance_met_at_the_feasibility_bound_is_answered_with_the_bound(planner):
    res = fastest_calm_move(planner, ZERO, GOAL, "qc", 50.0)
    assert res.met and res.duration == T_MIN and list(res.durations) == [T_MIN]
    # the bound is the quintic's: 1 ms shorter breaks a motor limit
    shorter = Planner(ARM)
    with pytest.raises(MotorLimitError, match="cannot keep the arm's motor limits"):
        shorter.plan(ZERO, GOAL, T_MIN - 1e-3, "qc")


@pytest.mark.parametrize("method", ["qc", "pso"])
def test_a_looser_tolerance_never_gives_a_longer_motion(planner, method):
    tolerances = [0.4, 0.2, 0.1] if method == "pso" else [1.0, 0.4, 0.2, 0.1, 0.05, 0.02]
    durations = [fastest_calm_move(planner, ZERO, GOAL, method, tol, seed=2).duration
                 for tol in tolerances]
    assert all(np.isfinite(durations))
    assert durations == sorted(durations), dict(zip(tolerances, durations))
    assert durations[0] < durations[-1]


def test_no_duration_meeting_the_tolerance_is_a_result_without_plan(planner):
    res = fastest_calm_move(planner, ZERO, GOAL, "qc", 1e-6,
                            settings=CalmSettings(max_duration=1.0))
    assert res.status is CalmStatus.NOT_MET and res.plan is None and math.isnan(res.duration)
    assert res.durations.max() == 1.0 and np.all(res.residuals > 1e-6)
    assert res.best_residual == res.residuals.min()
    assert res.message.startswith(f"no duration from {T_MIN:.3f} s (the shortest within the "
                                  "motor limits) to 1.000 s meets the residual tolerance 1e-06 m")


def test_no_time_left_is_a_deadline_result(planner):
    res = fastest_calm_move(planner, ZERO, GOAL, "pso", 0.1, allowed_planning_time=1e-6)
    assert res.status is CalmStatus.DEADLINE and res.plan is None and res.deadline_reached
    assert "allowed planning time of 1e-06 s ran out" in res.message


def test_an_allowance_bounds_the_search(planner):
    full = fastest_calm_move(planner, ZERO, GOAL, "qc", 0.1)
    cut = fastest_calm_move(planner, ZERO, GOAL, "qc", 0.1,
                            allowed_planning_time=0.5 * full.planning_time)
    assert len(cut.durations) < len(full.durations)
    assert cut.deadline_reached
    if cut.met:  # cut during the bisection: the shortest meeting duration found so far
        assert cut.residual <= 0.1 and cut.duration >= full.duration


@pytest.mark.parametrize("tolerance, match", [
    (0.0, r"residual_tolerance must be positive, got 0 m"),
    (-0.1, r"residual_tolerance must be positive, got -0.1 m"),
    (math.nan, r"residual_tolerance must be a finite number of metres, got nan"),
    (math.inf, r"residual_tolerance must be a finite number of metres, got inf"),
    ("abc", r"residual_tolerance: expected a number of metres, got 'abc'"),
    (True, r"residual_tolerance: expected a number of metres, got True"),
    (None, r"residual_tolerance: expected a number of metres, got None"),
])
def test_bad_tolerances_are_refused(planner, tolerance, match):
    with pytest.raises(PlanningRequestError, match=match):
        validate_tolerance(tolerance)
    with pytest.raises(PlanningRequestError, match=match):
        fastest_calm_move(planner, ZERO, GOAL, "qc", tolerance)


def test_a_tolerance_with_a_duration_is_refused():
    assert calm_requested(0.0, 0.0) and calm_requested(0.0, 0.3)
    assert not calm_requested(1.0, 0.0)
    with pytest.raises(PlanningRequestError, match=r"residual_tolerance \(0.3 m\) applies only "
                       r"to the fastest calm move \(duration 0\); this request has duration "
                       r"1.5 s"):
        calm_requested(1.5, 0.3)
    with pytest.raises(PlanningRequestError, match="residual_tolerance must be positive, got -1 m"):
        calm_requested(0.0, -1.0)


def test_the_request_is_validated_like_any_plan(planner):
    with pytest.raises(PlanningRequestError, match="method 'fast' is unknown"):
        fastest_calm_move(planner, ZERO, GOAL, "fast", 0.1)
    with pytest.raises(PlanningRequestError, match=r"goal position of joint 1 \(joint1\) = 3 rad "
                       "is outside the joint limits"):
        fastest_calm_move(planner, ZERO, [3.0, 0.0, 0.0], "qc", 0.1)
    moving = rest_state(np.array(GOAL))
    moving[1, 1] = 0.5
    with pytest.raises(PlanningRequestError, match=r"the fastest calm move needs a goal at rest: "
                       r"goal velocity of joint 2 \(joint2\) is 0.5, not 0"):
        fastest_calm_move(planner, ZERO, moving, "qc", 0.1)


def test_no_feasible_duration_up_to_the_longest_is_a_motor_limit_error(planner):
    # the request is checked at the longest duration tried: the message gives the bound
    with pytest.raises(MotorLimitError, match=r"a motion of 0.2 s from start to goal cannot "
                       r"keep the arm's motor limits: .*; the shortest feasible duration is "
                       rf"{T_MIN:.3f} s") as info:
        fastest_calm_move(planner, ZERO, GOAL, "qc", 0.1, settings=CalmSettings(max_duration=0.2))
    assert info.value.shortest_duration == T_MIN


@pytest.mark.parametrize("field, value, match", [
    ("model", "exact", "model 'exact' is unknown; choose one of paper, both"),
    ("window", 0.0, "window must be a positive, finite number of seconds"),
    ("coupled_dt", math.nan, "coupled_dt must be a positive, finite number of seconds"),
    ("growth", 1.0, "growth must be a finite ratio above 1"),
    ("resolution", -1e-3, "resolution must be a positive, finite number of seconds"),
    ("max_duration", 61.0, r"max_duration must be in \[0.05, 60\] s"),
])
def test_bad_settings_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        CalmSettings(**{field: value})


def test_the_scan_plans_without_the_rescue_search_and_answers_as_a_planner_without_it(
        monkeypatch):
    """Each scanned duration is a plan of its own: the scan runs with the rescue search off
    (Planner.without_rescue), so a planner with it answers what one without it does, and no
    scanned plan is a rescue's."""
    from flexarm_planner.planning.outcome import PlanOutcome
    from flexarm_planner.resources import default_model_path

    with_rescue = Planner(ARM, default_model_path())
    assert with_rescue.settings.rescue and not with_rescue.without_rescue().settings.rescue
    assert with_rescue.without_rescue() is with_rescue.without_rescue()  # made once
    planned = []
    original = Planner.plan

    def recorded(self, *args, **kwargs):
        res = original(self, *args, **kwargs)
        planned.append((self.settings.rescue, res.outcome))
        return res

    monkeypatch.setattr(Planner, "plan", recorded)
    a = fastest_calm_move(with_rescue, ZERO, [1.5, -1.0, 2.0], "bpnn", 0.2)
    b = fastest_calm_move(Planner(ARM, default_model_path(), rescue=False), ZERO,
                          [1.5, -1.0, 2.0], "bpnn", 0.2)
    assert a.status is CalmStatus.MET and a.duration == b.duration
    assert np.array_equal(a.plan.trajectory.knots, b.plan.trajectory.knots)
    assert planned and not any(rescue for rescue, _ in planned)
    assert all(outcome is not PlanOutcome.SEARCHED for _, outcome in planned)
