"""A tip payload as an input of the general network (issue 33, item 1): the trainer draws a
payload per request and costs it on the arm carrying it, the network reads it (an even input
under the mirror, its modal phases those of the arm carrying it), the model declares its
payload range, and the planner plans payload requests inside the range on the network path."""
from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest
import torch

from flexarm_planner.cli import main
from flexarm_planner.cli.train_general import add_general_options
from flexarm_planner.physics import differentiable as dm
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.bpnn import BpnnModel, general_input
from flexarm_planner.planning.candidates import CandidateSource
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import (modal_phase, motion_scale, qc_trajectory,
                                         request_features, x0_via_points)
from flexarm_planner.resources import default_model_path
from flexarm_planner.trainer import amortized as am
from flexarm_planner.trainer.amortized_settings import RequestBatch

#: torch and a (tiny) training or the compiled kernels' first load: seconds each
pytestmark = pytest.mark.slow

ARM = default_arm()
UPPER = 250.0  # kg: the paper arm's last link mass
TINY = am.AmortizedSettings(hidden=8, steps=3, batch_size=8, objective_steps=40,
                            validation_size=8, validate_every=2, checkpoint_every=2,
                            payload_upper=UPPER)
SHORT = PsoSettings(particles=10, iterations=5, polish_iterations=5)
START, GOAL, T = np.zeros(3), np.array([0.5, -0.8, 1.0]), 1.0


def _carrying(p):
    return dataclasses.replace(ARM, payload=ARM.payload + float(p))


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_the_payload_range_is_checked(bad):
    with pytest.raises(ValueError, match="payload_upper must be a finite mass >= 0 kg"):
        dataclasses.replace(TINY, payload_upper=bad)


def test_without_a_payload_range_the_batches_carry_no_payload():
    nominal = dataclasses.replace(TINY, payload_upper=0.0)
    assert am.sample_requests(ARM, np.random.default_rng(3), 8, nominal).payload is None
    assert am.input_normalisation(ARM, nominal).lo.shape == (12,)
    assert "payload_upper" not in am.general_domain(ARM, nominal)


def test_every_request_carries_a_payload_drawn_uniformly_in_the_range():
    b = am.sample_requests(ARM, np.random.default_rng(4), 400, TINY)
    assert b.payload.shape == (400,)
    assert np.all((b.payload >= 0.0) & (b.payload <= UPPER))
    # uniform: each quarter of the range holds about a quarter (few are refused at 250 kg)
    quarters = np.histogram(b.payload, bins=4, range=(0.0, UPPER))[0] / 400
    assert np.all((quarters > 0.17) & (quarters < 0.33)), quarters


def test_requests_the_motors_cannot_move_with_their_payload_are_drawn_again():
    """With payloads up to 3000 kg many quintics break the motor limits only with theirs: the
    kept requests keep them carrying it (dense check), so that heavy payloads are rarer than in
    a uniform draw; many of the requests drawn without a payload would break them with 3000 kg."""
    heavy = dataclasses.replace(TINY, payload_upper=3000.0, family_fraction=0.0)
    b = am.sample_requests(ARM, np.random.default_rng(5), 300, heavy)
    assert np.mean(b.payload) < 0.45 * 3000.0  # a uniform draw's mean: 0.5 (+- 0.017)
    for i in range(0, 300, 15):
        traj = qc_trajectory(rest_state(b.start[i]), rest_state(b.goal[i]), b.duration[i])
        assert limit_ratio(_carrying(b.payload[i]), traj.knot_times,
                           traj.coefficients) <= 1.0 + 1e-2
    nominal = am.sample_requests(ARM, np.random.default_rng(5), 300,
                                 dataclasses.replace(heavy, payload_upper=0.0))
    broken = []
    for i in range(0, 300, 10):
        traj = qc_trajectory(rest_state(nominal.start[i]), rest_state(nominal.goal[i]),
                             nominal.duration[i])
        broken.append(limit_ratio(_carrying(3000.0), traj.knot_times, traj.coefficients) > 1.0)
    assert np.mean(broken) > 0.3


def test_general_input_reads_the_payload_and_the_phases_of_the_arm_carrying_it():
    q = request_features(rest_state([0.1, 0.4, -0.3]), rest_state([1.0, -0.5, 0.6]), 1.4)
    x = general_input(q, ARM, 120.0)
    assert x.shape == (13,) and x[-1] == 120.0
    phi = modal_phase(_carrying(120.0), q[:, 0], q[:, 4], 1.4)
    np.testing.assert_allclose(x[6:9], np.sin(phi), rtol=1e-14)
    np.testing.assert_allclose(x[9:12], np.cos(phi), rtol=1e-14)
    assert not np.allclose(phi, modal_phase(ARM, q[:, 0], q[:, 4], 1.4))
    np.testing.assert_array_equal(general_input(q, ARM, 0.0)[:12], general_input(q, ARM))


def test_a_model_without_the_payload_input_is_read_as_before():
    model = BpnnModel.load(default_model_path(), ARM)
    assert not model.payload_input and model.payload_range == (0.0, 0.0)
    assert model.W1.shape[0] == 12
    req = Planner(ARM, model=model).request(START, GOAL, T, "bpnn")
    np.testing.assert_array_equal(  # a payload is not one of its inputs
        model.head_via_points(req.features, req.x0, req.scale, payload=100.0),
        model.head_via_points(req.features, req.x0, req.scale))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp("payload") / "payload.npz"
    am.train_general(ARM, path, TINY, resume=False)
    return path, BpnnModel.load(path, ARM)


def test_the_exported_model_declares_its_payload_input_and_range(trained):
    model = trained[1]
    assert model.payload_input and model.payload_range == (0.0, UPPER)
    assert model.W1.shape == (13, TINY.hidden)
    assert (model.input_norm.lo[-1], model.input_norm.hi[-1]) == (0.0, UPPER)
    assert model.training["settings"]["payload_upper"] == UPPER


def _batch(payloads):
    b = am.sample_requests(ARM, np.random.default_rng(1), len(payloads),
                           dataclasses.replace(TINY, payload_upper=0.0))
    return RequestBatch(b.start, b.goal, b.duration, np.asarray(payloads, dtype=float))


def test_the_payload_model_plans_in_numpy_what_the_trained_network_plans(trained):
    path, loaded = trained
    net = am.GeneralNetwork(3, 3, TINY.hidden, True, payload_input=True)
    net.load_state_dict(torch.load(str(path) + ".ckpt", weights_only=False)["best_net"])
    batch = _batch([0.0, 80.0, 250.0])
    with torch.no_grad():
        via, _ = am.network_via_points(net, am.input_normalisation(ARM, TINY), batch, 3,
                                       dm.TorchArm.from_arm(ARM))
    heads = []
    for i, p in enumerate(batch.payload):
        s, g, d = rest_state(batch.start[i]), rest_state(batch.goal[i]), float(batch.duration[i])
        x0, scale = x0_via_points(s, g, d, 3), motion_scale(s, g, d, 3)
        heads.append(loaded.head_via_points(request_features(s, g, d), x0, scale, payload=p))
        np.testing.assert_allclose(heads[-1], via[i].numpy(), rtol=1e-9, atol=1e-9)
        # even under the mirror: the mirrored request with the same payload, the mirrored plan
        mirrored = loaded.head_via_points(request_features(-s, -g, d), -x0, scale, payload=p)
        np.testing.assert_allclose(mirrored, -heads[-1], atol=1e-12)
    s, g, d = rest_state(batch.start[1]), rest_state(batch.goal[1]), float(batch.duration[1])
    other = loaded.via_points(s, g, d, payload=200.0)
    assert np.abs(other - heads[1][0]).max() > 1e-6  # the payload is an input


def test_the_planner_plans_payloads_inside_the_range_on_the_network_path(trained):
    model = trained[1]
    planner = Planner(ARM, model=model, fallback_pso=SHORT)
    seen = []
    proposals = model.proposals

    def spy(*args, **kwargs):
        seen.append(kwargs.get("payload"))
        return proposals(*args, **kwargs)

    model.proposals = spy
    try:
        for p in (0.0, 100.0, UPPER):
            res = planner.plan(START, GOAL, T, "bpnn", payload=p)
            assert not res.fallback and res.method == "bpnn"
            assert res.candidate.source is not CandidateSource.PSO
            assert not any("payload range" in w for w in res.warnings), res.warnings
        assert seen == [0.0, 100.0, UPPER]  # the network read each request's payload
        outside = planner.plan(START, GOAL, T, "bpnn", payload=1.2 * UPPER)
    finally:
        del model.proposals
    assert outside.fallback and outside.candidate.source is CandidateSource.PSO
    assert any("payload 300 kg is outside the model's payload range [0, 250] kg" in w
               for w in outside.warnings), outside.warnings


def test_a_payload_training_starts_from_the_shipped_model():
    """load_weights: a model without the payload input starts a payload network (its column's
    weights 0), which then plans payload 0 as the model does; a payload model of another
    range is refused (its input is normalised over its range)."""
    model = BpnnModel.load(default_model_path(), ARM)
    settings = am.AmortizedSettings(heads=model.heads, payload_upper=UPPER)
    net = am.GeneralNetwork(3, 3, model.W1.shape[1], True, heads=model.heads,
                            payload_input=True)
    am.load_weights(net, model, settings)
    W1 = net.W1.detach().numpy()
    np.testing.assert_array_equal(W1[:-1], model.W1)
    assert np.all(W1[-1] == 0.0)
    batch = _batch([0.0, 0.0])
    with torch.no_grad():
        via, _ = am.network_via_points(net, am.input_normalisation(ARM, settings), batch, 3,
                                       dm.TorchArm.from_arm(ARM))
    for i in range(2):
        s, g, d = rest_state(batch.start[i]), rest_state(batch.goal[i]), float(batch.duration[i])
        ref = model.head_via_points(request_features(s, g, d), x0_via_points(s, g, d, 3),
                                    motion_scale(s, g, d, 3))
        np.testing.assert_allclose(via[i].numpy(), ref, rtol=1e-9, atol=1e-9)
    payload_model = dataclasses.replace(
        model, W1=W1, payload_input=True, exemplar_keys=None, exemplar_outputs=None,
        domain=dict(model.domain, payload_lower=0.0, payload_upper=100.0))
    with pytest.raises(ValueError, match=r"payload model of the range \[0, 100\] kg"):
        am.load_weights(net, payload_model, settings)
    with pytest.raises(ValueError, match="not a general model of this size"):
        am.load_weights(am.GeneralNetwork(3, 3, model.W1.shape[1], True, heads=model.heads),
                        payload_model, settings)


def test_flexarm_train_general_takes_the_payload_range(tmp_path):
    p = argparse.ArgumentParser()
    add_general_options(p)
    text = " ".join(p.format_help().split())
    assert "--payload-upper KG" in text and "kg" in text and "(default: 0, no payload input" in text
    out = tmp_path / "p.npz"
    assert main(["train", "--no-progress", "general", "--stages", "1", "--steps", "1",
                 "--batch-size", "4", "--hidden", "8", "--objective-steps", "40",
                 "--payload-upper", "100", "--exemplars", "none", "--threads", "1",
                 "--model", str(out)]) == 0
    assert BpnnModel.load(out, ARM).payload_range == (0.0, 100.0)


def test_a_payload_model_is_fine_tuned_from_the_shipped_model(tmp_path):
    """train_general(init=models/default.npz) with a payload range: at a vanishing learning
    rate the model keeps the shipped weights, and adds the payload column (0) and range."""
    shipped = BpnnModel.load(default_model_path(), ARM)
    settings = am.AmortizedSettings(hidden=shipped.W1.shape[1], heads=shipped.heads, steps=1,
                                    batch_size=4, objective_steps=40, validation_size=4,
                                    learning_rate=1e-15, payload_upper=UPPER)
    model, _ = am.train_general(ARM, tmp_path / "payload.npz", settings, resume=False,
                                init=default_model_path())
    assert model.payload_input and model.payload_range == (0.0, UPPER)
    np.testing.assert_allclose(model.W1[:-1], shipped.W1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.W1[-1], 0.0, atol=1e-12)


def test_checkpoints_of_nominal_trainings_keep_their_identity(tmp_path):
    """payload_upper 0 is not part of a checkpoint's identity (the checkpoints made before the
    option resume); a payload range is."""
    for upper in (0.0, UPPER):
        path = tmp_path / f"m{upper:g}.npz"
        am.train_general(ARM, path, dataclasses.replace(TINY, payload_upper=upper),
                         resume=False, max_seconds=0.0)
        identity = torch.load(str(path) + ".ckpt", weights_only=False)["identity"]
        assert ("payload_upper" in identity["settings"]) == (upper > 0.0)
