"""Property-based tests over every request field (issue 14): the validator answers a
PlanRequest or one PlanningRequestError, never anything else, and every request it accepts
is planned by every method without an internal error, inside the joint limits.

Quick by default (300 + 150 examples); the slow test runs FLEXARM_PROPERTY_EXAMPLES
(default 500, so that the suite stays within its time budget; the issue-14 figure of 10,000 is
``FLEXARM_PROPERTY_EXAMPLES=10000 pytest -m slow test/planning/test_request_properties.py``)
generated requests through the validator and the planner (its own method).
"""
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexarm_planner.errors import FlexarmError, PlanningRequestError
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.bounds import MAX_JOINT_ACCELERATION, MAX_JOINT_SPEED
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.request import (MAX_DURATION, METHODS, MIN_DURATION, PlanRequest,
                                              validate_request)
from flexarm_planner.resources import default_model_path
from support.request_strategies import LIMIT, as_validator_args, request_fields

ARM = default_arm()
TINY = PsoSettings(particles=4, iterations=2, polish_iterations=2)
PLANNER = Planner(ARM, model=str(default_model_path()), pso=TINY, fallback_pso=TINY)
SLOW_EXAMPLES = int(os.environ.get("FLEXARM_PROPERTY_EXAMPLES", "500"))
COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                    HealthCheck.filter_too_much])


def _validate(args):
    """PlanRequest or the PlanningRequestError; any other exception fails the test."""
    try:
        return validate_request(ARM, **args)
    except PlanningRequestError as exc:
        assert str(exc), "empty refusal message"
        return exc


def _check_accepted(req: PlanRequest, args) -> None:
    assert req.method in METHODS and req.method == args["method"]
    for st in (req.start, req.goal):
        assert st.shape == (ARM.n, 3) and np.all(np.isfinite(st))
        assert np.all(st[:, 0] >= ARM.lower) and np.all(st[:, 0] <= ARM.upper)
        assert np.all(np.abs(st[:, 1]) <= MAX_JOINT_SPEED)
        assert np.all(np.abs(st[:, 2]) <= MAX_JOINT_ACCELERATION)
    assert MIN_DURATION <= req.duration <= MAX_DURATION
    assert req.seed >= 0


def _plan(req: PlanRequest, methods=METHODS) -> None:
    for method in methods:
        try:
            res = PLANNER.plan(req.start, req.goal, req.duration, method, seed=req.seed)
        except FlexarmError as exc:  # a deliberate outcome (e.g. NO_MODEL), never internal
            assert exc.code.name != "INTERNAL_ERROR", exc
            continue
        knots = res.trajectory.knots
        assert np.all(np.isfinite(knots)) and np.isfinite(res.objective)
        assert np.all(knots[..., 0] >= ARM.lower - 1e-9) and np.all(knots[..., 0] <= ARM.upper + 1e-9)
        np.testing.assert_array_equal(knots[0], req.start)
        np.testing.assert_array_equal(knots[-1], req.goal)


def _property(fields, plan: str) -> str:
    """plan: "" (validator only), "all" (every method), "own" (the request's method).
    Returns "accepted" or "refused"."""
    args = as_validator_args(fields)
    out = _validate(args)
    if isinstance(out, PlanRequest):
        _check_accepted(out, args)
        if plan:
            _plan(out, METHODS if plan == "all" else (out.method,))
        return "accepted"
    return "refused"


def _run(examples: int, plan: str) -> None:
    """``examples`` generated requests through :func:`_property`, then the acceptance count:
    a validator that refused every request (or accepted every one) would pass each example,
    so at least a fifth of them must have been accepted, and planned, and a fifth refused."""
    seen = {"accepted": 0, "refused": 0}

    @settings(max_examples=examples, **COMMON)
    @given(request_fields())
    def one(fields):
        seen[_property(fields, plan)] += 1

    one()
    assert seen["accepted"] >= 0.2 * examples and seen["refused"] >= 0.2 * examples, seen


def test_validator_refuses_precisely_or_accepts_a_sound_request():
    _run(300, plan="")


def test_every_accepted_request_is_planned_by_every_method():
    _run(100, plan="all")


@pytest.mark.slow
def test_many_generated_requests_validator_and_planner():
    """Each generated request through the validator, and each accepted one planned with its
    own method."""
    _run(SLOW_EXAMPLES, plan="own")


#: well inside every bound: positions within half the joint limits, at rest or slow, 1-5 s
_SOUND_STATE = st.tuples(st.lists(st.floats(-0.5 * LIMIT, 0.5 * LIMIT), min_size=3, max_size=3),
                         st.one_of(st.just([]),
                                   st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3)),
                         st.just([]))


@settings(max_examples=100, **COMMON)
@given(st.fixed_dictionaries({
    "start": _SOUND_STATE, "goal": _SOUND_STATE, "duration": st.floats(1.0, 5.0),
    "method": st.sampled_from(sorted(METHODS)), "seed": st.integers(0, 2**31 - 1),
    "joint_names": st.sampled_from([[], list(ARM.joint_names)])}))
def test_every_sound_request_is_accepted(fields):
    """The other side of the refusals: a request with every field well inside its bounds is
    always accepted, as asked (a validator that refused too much fails here)."""
    args = as_validator_args(fields)
    out = _validate(args)
    assert isinstance(out, PlanRequest), out
    _check_accepted(out, args)
    np.testing.assert_allclose(out.goal[:, 0], fields["goal"][0])
    assert out.duration == fields["duration"] and out.seed == fields["seed"]


@pytest.mark.parametrize("change, message", [
    (dict(method=" bpnn "), "method ' bpnn ' is unknown"),
    (dict(method="BPNN"), "method 'BPNN' is unknown"),
    (dict(start=[[0, 1e6, 0], [0, 0, 0], [0, 0, 0]]),
     r"start velocity of joint 1 \(joint1\) = 1e\+06 rad/s exceeds the bound \+-1000 rad/s"),
    (dict(goal=[[1, 0, 0], [0, 0, -2e5], [0, 0, 0]]),
     r"goal acceleration of joint 2 \(joint2\) = -200000 rad/s\^2 exceeds the bound"),
    (dict(start=[[0, 50.0, 0], [0, 0, 0], [0, 0, 0]]),
     r"the quintic \(qc\) from start to goal in 1 s leaves the joint limits: joint 1 \(joint1\)"),
    (dict(duration=True), "duration: expected a number of seconds, got True"),
])
def test_boundary_state_refusals(change, message):
    args = dict(start=[0.0, 0.0, 0.0], goal=[1.0, 0.5, -1.0], duration=1.0, method="bpnn")
    args.update(change)
    with pytest.raises(PlanningRequestError, match=message):
        validate_request(ARM, **args)


def test_start_velocity_1e6_is_refused_by_the_planner_not_an_internal_error():
    """The issue's case: the out-of-domain PSO built an inverted box from it."""
    with pytest.raises(PlanningRequestError, match="exceeds the bound"):
        PLANNER.plan([[0, 1e6, 0], [0, 0, 0], [0, 0, 0]], [1.0, 0.5, -1.0], 1.0, "bpnn")
