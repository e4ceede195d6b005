"""Plans keep the motor limits (issue 15, item 1): a violating candidate is never answered (the
correction is scaled down, then QC answers); a request whose quintic cannot keep them is
refused with the shortest feasible duration; PSO treats violations as infeasible."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.errors import ErrorCode, MotorLimitError, PlanningRequestError, error_code
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.limits import check_trajectory, limit_ratio, motion_peaks
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.planner import CandidateSource, Planner
from flexarm_planner.planning.pso import PsoSettings, pso_search
from flexarm_planner.planning.qc import qc_trajectory, via_point_coefficients
from support.independent import assert_no_worse_than_qc

MODEL = Path(__file__).resolve().parents[2] / "models" / "default.npz"
GOAL = [1.0, 0.5, -1.0]
REST = rest_state([0.0, 0.0, 0.0])


def _tight_arm(factor: float):
    """The paper arm with acceleration limits ``factor`` x the 1 s quintic's peaks to GOAL:
    the quintic keeps them, the via-point plans (which move 2-3 x harder) do not."""
    arm = default_arm()
    qc = qc_trajectory(REST, rest_state(GOAL), 1.0)
    peaks, _ = motion_peaks(arm, qc.knot_times, qc.coefficients)
    return dataclasses.replace(arm, acceleration_limits=tuple(factor * peaks[1]))


def test_a_request_beyond_the_limits_is_refused_with_the_shortest_feasible_duration():
    planner = Planner(default_arm(), model=MODEL)
    with pytest.raises(MotorLimitError, match=r"cannot keep the arm's motor limits: its "
                       r"quintic's (acceleration|torque) of joint \d .* the shortest feasible "
                       r"duration is \d+\.\d{3} s") as info:
        planner.plan(REST, rest_state([2.0, -2.0, 2.0]), duration=0.2, method="bpnn")
    assert error_code(info.value) is ErrorCode.INVALID_REQUEST
    assert isinstance(info.value, PlanningRequestError)
    T = info.value.shortest_duration
    assert f"{T:.3f} s" in str(info.value)
    # the quoted duration plans (the quintic keeps the limits there), 1 ms less is refused
    res = planner.plan(REST, rest_state([2.0, -2.0, 2.0]), duration=T, method="qc")
    assert check_trajectory(default_arm(), res.trajectory) is None
    with pytest.raises(MotorLimitError):
        planner.plan(REST, rest_state([2.0, -2.0, 2.0]), duration=T - 1e-3, method="qc")


def test_a_violating_network_plan_is_scaled_down_or_replaced_by_qc():
    free = Planner(default_arm(), model=MODEL, refine=0, blended_steps=0)
    plain = free.plan(REST, GOAL, 1.0, method="bpnn")
    tight = _tight_arm(1.2)
    # without the tight limits the network's plan breaks them
    assert limit_ratio(tight, plain.trajectory.knot_times, plain.trajectory.coefficients) > 1.0
    # the first round alone (no online refinement): the violating plan itself is never
    # answered; a scaled-down correction (3/4 or 1/2 in the first round, 1/4 after it with a
    # warning) or QC is
    res = Planner(tight, model=MODEL, refine=0, blended_steps=0).plan(REST, GOAL, 1.0,
                                                                      method="bpnn")
    assert check_trajectory(tight, res.trajectory) is None
    assert res.candidate != plain.candidate or not np.allclose(res.trajectory.knots,
                                                               plain.trajectory.knots)
    # (with the shipped 8-head model a first-round candidate that keeps them answers: no
    # fallback, no warning, and a real suppression; the two branches that were here, for a
    # fallback or QC, were never taken)
    assert not res.fallback and not res.warnings
    assert res.candidate.source is CandidateSource.NETWORK
    assert_no_worse_than_qc(tight, res, REST, GOAL, strictly=True)
    # with the refinement its steps keep the tight limits too and never lose to QC; the paper
    # model's steps alone never lose to the first round either (the default's blended step
    # may trade paper J for the coupled model's)
    refined = Planner(tight, model=MODEL).plan(REST, GOAL, 1.0, method="bpnn")
    assert check_trajectory(tight, refined.trajectory) is None
    assert_no_worse_than_qc(tight, refined, REST, GOAL, strictly=True)
    paper = Planner(tight, model=MODEL, refine_model="paper", coupled_guard=False).plan(
        REST, GOAL, 1.0, method="bpnn")
    assert check_trajectory(tight, paper.trajectory) is None
    assert paper.objective <= res.objective


def test_every_answer_keeps_the_limits_on_random_goals():
    rng = np.random.default_rng(7)
    arm = default_arm()
    planner = Planner(arm, model=MODEL)
    for goal in rng.uniform(-2.3, 2.3, size=(20, 3)):
        res = planner.plan(REST, goal, 1.0, method="bpnn")
        assert check_trajectory(arm, res.trajectory) is None, goal


def test_pso_never_returns_a_plan_beyond_the_limits():
    arm = _tight_arm(1.5)
    res = pso_search(arm, REST, rest_state(GOAL), 1.0,
                     PsoSettings(particles=20, iterations=8, polish_iterations=10), seed=0)
    times, c = via_point_coefficients(REST, rest_state(GOAL), res.via_points, 1.0)
    assert float(limit_ratio(arm, times, c)) <= 1.0
    assert res.objective <= res.objective_qc
    free = pso_search(default_arm(), REST, rest_state(GOAL), 1.0,
                      PsoSettings(particles=20, iterations=8, polish_iterations=10), seed=0)
    times, c = via_point_coefficients(REST, rest_state(GOAL), free.via_points, 1.0)
    assert float(limit_ratio(arm, times, c)) > 1.0  # the limits did bind
    assert res.objective >= free.objective
