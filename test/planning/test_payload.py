"""A payload per request (issue 33, item 1): the planner plans for the arm carrying it (physics,
quintic, motor limits, PSO, the network's fallback), refuses bad payloads with one precise
message each, and a model declares the payload range it was trained for."""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from flexarm_planner.errors import MotorLimitError, PlanningRequestError
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.vibration import objective_step, paper_response
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.request import check_payload
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.resources import default_model_path

ARM = default_arm()
START, GOAL, T = np.zeros(3), np.array([0.5, -0.8, 1.0]), 1.0
PAYLOAD = 0.2 * ARM.masses[-1]
SHORT = PsoSettings(particles=20, iterations=10, polish_iterations=10)


@pytest.fixture(scope="module")
def planner():
    return Planner(ARM, model=default_model_path(), pso=SHORT, fallback_pso=SHORT)


@pytest.mark.parametrize("payload, match", [
    (-1.0, r"payload must be >= 0 kg \(0: none\), got -1 kg"),
    (float("nan"), "payload must be a finite mass in kg, got nan"),
    (float("inf"), "payload must be a finite mass in kg, got inf"),
    ("heavy", "payload: expected a mass in kg, got 'heavy'"),
    (True, "payload: expected a mass in kg, got True"),
])
def test_bad_payloads_are_refused(planner, payload, match):
    with pytest.raises(PlanningRequestError, match=match):
        check_payload(payload)
    with pytest.raises(PlanningRequestError, match=match):
        planner.plan(START, GOAL, T, "qc", payload=payload)


def test_a_payload_the_motors_cannot_move_is_refused_with_the_shortest_duration(planner):
    planner.plan(START, GOAL, 0.4, "qc")  # the arm alone can make this move
    with pytest.raises(MotorLimitError, match="carrying a payload of 1000 kg cannot keep the "
                                              "arm's motor limits") as info:
        planner.plan(START, GOAL, 0.4, "qc", payload=1000.0)
    assert info.value.shortest_duration == pytest.approx(0.567, abs=2e-3)


def test_the_quintic_baseline_is_that_of_the_arm_carrying_the_payload(planner):
    # the objective eq. 53 of QC, computed independently on an arm file with the payload
    carrying = dataclasses.replace(ARM, payload=PAYLOAD)
    res = planner.plan(START, GOAL, T, "qc", payload=PAYLOAD)
    qc = qc_trajectory(rest_state(START), rest_state(GOAL), T)
    expected = paper_response(carrying, qc, dt=objective_step(T, planner.dt, 2.0)).J
    assert res.objective == pytest.approx(expected, rel=1e-3)
    assert res.objective > 1.2 * planner.plan(START, GOAL, T, "qc").objective


def test_planning_for_the_payload_beats_ignoring_it_on_the_arm_that_carries_it(planner):
    carrying = dataclasses.replace(ARM, payload=PAYLOAD)

    def coupled(traj):
        return simulate(carrying, traj, dt=1e-4, t_after=1.0, record_every=10).J

    J_qc = coupled(planner.plan(START, GOAL, T, "qc").trajectory)
    planned = coupled(planner.plan(START, GOAL, T, "pso", payload=PAYLOAD).trajectory)
    ignored = coupled(planner.plan(START, GOAL, T, "pso").trajectory)
    assert planned < 0.5 * J_qc
    assert planned < 0.85 * ignored


def test_bpnn_outside_the_models_payload_range_answers_the_seeded_search(planner):
    assert planner.model.payload_range == (0.0, 0.0)
    res = planner.plan(START, GOAL, T, "bpnn", payload=PAYLOAD)
    assert res.fallback and res.method == "bpnn"
    assert any(f"payload {PAYLOAD:g} kg is outside the model's payload range [0, 0] kg" in w
               for w in res.warnings), res.warnings
    assert res.objective < res.objective_qc


def test_bpnn_inside_a_declared_payload_range_stays_on_the_network_path():
    model = copy.deepcopy(Planner(ARM, model=default_model_path()).model)
    model.domain = dict(model.domain, payload_lower=0.0, payload_upper=PAYLOAD)
    planner = Planner(ARM, model=model)
    res = planner.plan(START, GOAL, T, "bpnn", payload=0.5 * PAYLOAD)
    assert not res.fallback and not res.warnings
    assert res.candidate.source.name in ("NETWORK", "EXEMPLAR")
    outside = planner.plan(START, GOAL, T, "bpnn", payload=2 * PAYLOAD)
    assert outside.fallback


def test_payload_planners_are_kept_and_bounded(planner):
    a = planner.for_payload(1.0)
    assert planner.for_payload(1.0) is a and planner.for_payload(0.0) is planner
    assert a.arm.payload == pytest.approx(ARM.payload + 1.0) and a.extra_payload == 1.0
    assert planner.arm.payload == ARM.payload  # the arm file's arm is untouched
    for p in range(2, 2 + Planner.PAYLOAD_PLANNERS):
        planner.for_payload(float(p))
    assert planner.for_payload(1.0) is not a  # dropped: the least recently made
    req = planner.request(START, GOAL, T, "qc", payload=1.0)
    assert req.payload == 1.0
    # a request carries its payload: any planner of the arm plans it for the arm carrying it
    assert planner.plan_request(req).objective == a.plan_request(req).objective
    assert a.plan(START, GOAL, T, "qc").objective == planner.plan_request(req).objective
    with pytest.raises(ValueError, match="this planner's arm carries 1 kg"):
        a.for_payload(2.0)
