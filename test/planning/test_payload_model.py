"""The payload model beside the default model (issue 33, "payload per request"): a Planner's
``payload_model`` plans the bpnn requests that carry a payload (p > 0) on the network path, the
requests of payload 0 keep ``model`` bit for bit, and a payload model that plans no payload or
is for another arm is refused with one precise message each."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from flexarm_planner.errors import NoModelError
from flexarm_planner.physics.arm import default_arm, load_arm
from flexarm_planner.planning.bpnn import BpnnModel, ModelFileError
from flexarm_planner.planning.planner import PlanOutcome, Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.resources import (SOURCE_ROOT, default_model_path,
                                       default_payload_model_path)

ARM = default_arm()
START, GOAL, T = np.zeros(3), np.array([0.5, -0.8, 1.0]), 1.0
PAYLOADS = (0.2 * ARM.masses[-1], 0.8 * ARM.masses[-1])
SHORT = PsoSettings(particles=20, iterations=10, polish_iterations=10)
OUTSIDE = "outside the model's training domain"
TWO_LINK_ARM = SOURCE_ROOT / "config" / "arms" / "two_link_lab.yaml"
TWO_LINK_MODEL = SOURCE_ROOT / "models" / "two_link_lab.npz"


@pytest.fixture(scope="module")
def models():
    """(the shipped model, the shipped payload model), loaded once."""
    return BpnnModel.load(default_model_path(), ARM), BpnnModel.load(
        default_payload_model_path(), ARM)


@pytest.fixture(scope="module")
def with_payload_model(models):
    return Planner(ARM, model=models[0], payload_model=models[1], fallback_pso=SHORT)


@pytest.fixture(scope="module")
def without(models):
    return Planner(ARM, model=models[0], fallback_pso=SHORT)


def test_the_shipped_payload_model_declares_payloads_and_the_default_none(models):
    assert models[0].payload_range == (0.0, 0.0)
    lo, hi = models[1].payload_range
    assert lo == 0.0 and hi >= max(PAYLOADS) and models[1].payload_input
    assert default_payload_model_path().name == "general_families_payload.npz"


@pytest.mark.parametrize("payload", PAYLOADS)
def test_a_payload_request_is_planned_by_the_payload_model_on_the_network_path(
        with_payload_model, without, models, payload):
    payload_model = models[1]
    seen = []
    proposals = payload_model.proposals

    def spy(*args, **kwargs):
        seen.append(kwargs.get("payload"))
        return proposals(*args, **kwargs)

    payload_model.proposals = spy
    try:
        res = with_payload_model.plan(START, GOAL, T, "bpnn", payload=payload)
    finally:
        del payload_model.proposals
    assert seen == [payload]  # the payload model's network read the request's payload
    assert not res.fallback and res.method == "bpnn"
    assert res.outcome is not PlanOutcome.OUTSIDE_DOMAIN
    assert not any(OUTSIDE in w for w in res.warnings), res.warnings
    assert res.objective < res.objective_qc
    # without a payload model the default model plans it: outside its payload range
    plain = without.plan(START, GOAL, T, "bpnn", payload=payload)
    assert plain.fallback and plain.outcome is PlanOutcome.OUTSIDE_DOMAIN
    assert any(OUTSIDE in w and f"payload {payload:g} kg is outside the model's payload range "
               "[0, 0] kg" in w for w in plain.warnings), plain.warnings
    # the same quintic baseline: only the model differs
    assert res.objective_qc == plain.objective_qc


def test_payload_zero_is_planned_bit_for_bit_as_without_a_payload_model(with_payload_model,
                                                                         without, models):
    payload_model = models[1]

    def never(*args, **kwargs):
        raise AssertionError("the payload model planned a request of payload 0")

    payload_model.proposals = payload_model.predict_via_points = never
    try:
        for kw in ({}, {"payload": 0.0}):
            a = with_payload_model.plan(START, GOAL, T, "bpnn", **kw)
            b = without.plan(START, GOAL, T, "bpnn", **kw)
            np.testing.assert_array_equal(a.trajectory.knot_times, b.trajectory.knot_times)
            np.testing.assert_array_equal(a.trajectory.knots, b.trajectory.knots)
            np.testing.assert_array_equal(a.trajectory.coefficients, b.trajectory.coefficients)
            assert (a.objective, a.objective_qc, str(a.candidate), a.outcome, a.warnings) == \
                (b.objective, b.objective_qc, str(b.candidate), b.outcome, b.warnings)
    finally:
        del payload_model.proposals, payload_model.predict_via_points
    assert with_payload_model.for_payload(0.0) is with_payload_model
    assert with_payload_model.model is models[0]


def test_the_payload_planners_and_every_clone_keep_the_payload_model(with_payload_model,
                                                                     without, models):
    model, payload_model = models
    carrying = with_payload_model.for_payload(PAYLOADS[0])
    assert carrying.model is payload_model and carrying.payload_model is payload_model
    assert carrying.extra_payload == PAYLOADS[0]
    no_rescue = with_payload_model.without_rescue()
    assert no_rescue.model is model and no_rescue.payload_model is payload_model
    assert no_rescue.for_payload(PAYLOADS[0]).model is payload_model
    assert copy.copy(with_payload_model).for_payload(PAYLOADS[1]).model is payload_model
    # without a payload model the clones keep the model (today's behaviour)
    assert without.payload_model is None and without.for_payload(PAYLOADS[0]).model is model
    # the request's via-point count and the no-model check are those of the payload's model
    req = with_payload_model.request(START, GOAL, T, "bpnn", payload=PAYLOADS[0])
    assert req.payload == PAYLOADS[0] and req.n_via == payload_model.n_via


def test_warm_up_plans_with_planners_that_keep_the_payload_model(models, monkeypatch):
    made = []
    init = Planner.__init__

    def spy(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append(self.payload_model)

    monkeypatch.setattr(Planner, "__init__", spy)
    planner = Planner(ARM, model=models[0], payload_model=models[1], refine_model="paper")
    planner.warm_up(["bpnn"])
    assert len(made) == 3  # the planner, its tiny copy and the guard's planner
    assert all(m is models[1] for m in made)


def test_a_payload_model_without_a_model_plans_payloads_only(models):
    planner = Planner(ARM, payload_model=models[1], fallback_pso=SHORT)
    res = planner.plan(START, GOAL, T, "bpnn", payload=PAYLOADS[0])
    assert not res.fallback and not any(OUTSIDE in w for w in res.warnings)
    with pytest.raises(NoModelError, match="method 'bpnn' needs a trained model"):
        planner.plan(START, GOAL, T, "bpnn")


def test_a_payload_model_that_declares_no_payload_is_refused(models):
    path = default_model_path()
    with pytest.raises(ModelFileError, match=rf"model file {path} cannot be the payload model: "
                                             r"it declares the payload range \[0, 0\] kg, no "
                                             r"payload above 0 kg"):
        Planner(ARM, model=path, payload_model=path)
    with pytest.raises(ModelFileError, match=r"the model given cannot be the payload model: it "
                                             r"declares the payload range \[0, 0\] kg"):
        Planner(ARM, model=models[0], payload_model=models[0])


def test_a_payload_model_for_another_arm_is_refused(models):
    two_link = load_arm(TWO_LINK_ARM)
    # the shipped payload model on the two-link lab arm, the lab arm's model on the paper arm
    with pytest.raises(ModelFileError, match="model is for a 3-joint arm, this arm has 2; train "
                                             "a model for this arm"):
        Planner(two_link, model=TWO_LINK_MODEL, payload_model=default_payload_model_path())
    with pytest.raises(ModelFileError, match="model is for a 2-joint arm, this arm has 3"):
        Planner(ARM, model=default_model_path(), payload_model=TWO_LINK_MODEL)
    # an arm of three joints whose springs differ: the fingerprint refuses it
    stiff = ARM.scaled(stiffness_factor=2.0)
    with pytest.raises(ModelFileError, match="model was trained for arm"):
        Planner(stiff, payload_model=default_payload_model_path())
    with pytest.raises(ModelFileError, match="model was trained for arm"):
        Planner(stiff, payload_model=models[1])
