"""The amortised trainer of the general network (issue 13, items 3-4): the request sampler, the
mirror-odd network, the exported model, checkpoints and resume."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from flexarm_planner.physics import differentiable as dm
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.bpnn import BpnnModel
from flexarm_planner.planning.qc import (motion_scale, qc_trajectory, request_features,
                                         x0_via_points)
from flexarm_planner.trainer import amortized as am
from flexarm_planner.trainer.database import SamplePlan

#: torch and a (tiny) training or the compiled kernels' first load: seconds each
pytestmark = pytest.mark.slow

TINY = am.AmortizedSettings(hidden=8, steps=4, batch_size=8, objective_steps=40,
                            validation_size=8, validate_every=2, checkpoint_every=2)


@pytest.fixture(scope="module")
def arm():
    return default_arm()


def test_sampled_requests_lie_in_the_domain_and_keep_the_motor_limits(arm):
    s = dataclasses.replace(TINY, paper_slice_fraction=0.3)
    b = am.sample_requests(arm, np.random.default_rng(4), 200, s)
    assert len(b) == 200
    for pos in (b.start, b.goal):
        assert np.all((pos >= arm.lower) & (pos <= arm.upper))
    assert np.all((b.duration >= 0.5) & (b.duration <= 2.5))
    paper = np.all(b.start == 0.0, axis=1) & (b.duration == 1.0)
    assert 0.15 < paper.mean() < 0.45  # about the requested share of the paper's slice
    for i in range(0, 200, 20):  # every quintic keeps the limits (dense check, small margin)
        traj = qc_trajectory(rest_state(b.start[i]), rest_state(b.goal[i]), b.duration[i])
        assert limit_ratio(arm, traj.knot_times, traj.coefficients) <= 1.0 + 1e-2


def test_a_family_share_of_the_batch_reaches_the_joint_limits_and_short_moves(arm):
    """Issue 34: the trainer's batches cover the request families, so the network sees goals
    and starts exactly at a joint limit and short moves; the uniform draw alone has none."""
    def kinds(fraction):
        s = dataclasses.replace(TINY, family_fraction=fraction, paper_slice_fraction=0.2)
        b = am.sample_requests(arm, np.random.default_rng(5), 600, s)
        at_limit = np.any((b.start == arm.lower) | (b.start == arm.upper)
                          | (b.goal == arm.lower) | (b.goal == arm.upper), axis=1)
        short = np.all(np.abs(b.goal - b.start) < 0.3, axis=1)
        paper = np.all(b.start == 0.0, axis=1) & (b.duration == 1.0)
        return at_limit.mean(), short.mean(), paper.mean()

    at_limit, short, paper = kinds(0.6)
    # each of the six families draws 1/6 of the share: at_limit alone 0.1, short_move 0.1
    assert 0.05 < at_limit < 0.25 and 0.05 < short < 0.2
    assert 0.12 < paper < 0.28  # the paper slice keeps its own share of the whole batch
    assert kinds(0.0)[:2] == (0.0, 0.0)
    with pytest.raises(ValueError, match="family_fraction must lie in"):
        dataclasses.replace(TINY, family_fraction=0.9, paper_slice_fraction=0.2)


def test_the_sampler_is_reproducible_from_its_seed(arm):
    a = am.sample_requests(arm, np.random.default_rng(9), 16, TINY)
    b = am.sample_requests(arm, np.random.default_rng(9), 16, TINY)
    np.testing.assert_array_equal(a.goal, b.goal)
    np.testing.assert_array_equal(a.duration, b.duration)


def test_the_network_is_odd_under_the_mirror():
    """Angles (5 inputs) change sign, the duration and the modal phases' sin/cos do not."""
    torch.manual_seed(0)
    net = am.GeneralNetwork(3, 3, 16, phase_features=True)
    torch.nn.init.normal_(net.W2)
    x = torch.rand(5, 12, dtype=torch.float64) * 2 - 1
    mirrored = torch.cat([-x[:, :5], x[:, 5:]], dim=1)
    torch.testing.assert_close(net(mirrored), -net(x))


@pytest.fixture(scope="module")
def trained(arm, tmp_path_factory):
    path = tmp_path_factory.mktemp("general") / "general.npz"
    model, info = am.train_general(arm, path, TINY, resume=False)
    return path, model, info


def _exported_and_trained(arm, path, settings):
    """The model file at ``path``, 3 requests, and the via-points of every head (B, heads, N,
    n, 3) that the trained network (its checkpoint's best weights) gives them in torch."""
    loaded = BpnnModel.load(path, arm)
    state = torch.load(str(path) + ".ckpt", weights_only=False)["best_net"]
    net = am.GeneralNetwork(3, 3, settings.hidden, settings.phase_features, heads=settings.heads)
    net.load_state_dict(state)
    batch = am.sample_requests(arm, np.random.default_rng(1), 3, settings)
    with torch.no_grad():
        via, _ = am.network_via_points(net, am.input_normalisation(arm, settings), batch, 3,
                                       dm.TorchArm.from_arm(arm))
    return loaded, batch, via


def test_the_exported_model_plans_what_the_trained_network_plans(arm, trained):
    loaded, batch, via = _exported_and_trained(arm, trained[0], TINY)
    assert loaded.inputs == "general" and loaded.symmetric
    for i in range(3):
        got = loaded.via_points(rest_state(batch.start[i]), rest_state(batch.goal[i]),
                                float(batch.duration[i]))
        np.testing.assert_allclose(got, via[i, 0].numpy(), rtol=1e-9, atol=1e-9)


def test_the_model_gives_the_mirrored_request_the_mirrored_plan(arm, trained):
    model = trained[1]
    s, g = rest_state([0.3, -0.4, 0.9]), rest_state([1.2, 0.5, -1.0])
    np.testing.assert_allclose(model.via_points(-s, -g, 1.3), -model.via_points(s, g, 1.3),
                               atol=1e-12)


def test_the_model_declares_the_rest_to_rest_domain(arm, trained):
    model = trained[1]
    assert model.domain_violations(rest_state([2.0, -2.0, 1.0]), rest_state([-2.0, 2.0, 0.0]),
                                   2.4) == []
    moving = rest_state([0.0, 0.0, 0.0])
    moving[0, 1] = 0.5
    assert any("start velocity of joint 1" in r
               for r in model.domain_violations(moving, rest_state([1, 0, 0]), 1.0))
    assert any("duration 3 s is outside" in r
               for r in model.domain_violations(rest_state([0, 0, 0]), rest_state([1, 0, 0]), 3.0))


def test_a_killed_run_resumes_to_the_same_model(arm, tmp_path, trained):
    """Stopped after its first step (max_seconds=0) and resumed: the weights of an
    uninterrupted run, bit for bit (same thread count)."""
    path = tmp_path / "resumed.npz"
    model, info = am.train_general(arm, path, TINY, resume=False, max_seconds=0.0)
    assert model is None and info["stopped_at"] == 1
    model, _ = am.train_general(arm, path, TINY, resume=True)
    np.testing.assert_array_equal(model.W1, trained[1].W1)
    np.testing.assert_array_equal(model.W2, trained[1].W2)


def test_a_checkpoint_of_other_settings_is_refused(arm, tmp_path):
    path = tmp_path / "m.npz"
    am.train_general(arm, path, TINY, resume=False, max_seconds=0.0)
    with pytest.raises(ValueError, match="other settings"):
        am.train_general(arm, path, dataclasses.replace(TINY, hidden=9), resume=True)


def test_modal_phase_in_torch_is_the_numpy_one(arm):
    from flexarm_planner.planning.qc import modal_phase

    b = am.sample_requests(arm, np.random.default_rng(2), 4, TINY)
    got = am.modal_phase(dm.TorchArm.from_arm(arm), torch.as_tensor(b.start),
                         torch.as_tensor(b.goal), torch.as_tensor(b.duration))
    np.testing.assert_allclose(got.numpy(), modal_phase(arm, b.start, b.goal, b.duration),
                               rtol=1e-12)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="multiple of N \\+ 1"):
        am.AmortizedSettings(objective_steps=150)
    with pytest.raises(ValueError, match="loss must be"):
        am.AmortizedSettings(loss="mse")
    with pytest.raises(ValueError, match="coupled_weight must lie in"):
        am.AmortizedSettings(coupled_weight=1.5)
    with pytest.raises(ValueError, match="linear_step must be positive"):
        am.AmortizedSettings(linear_step=0.0)


def test_the_blended_training_cost_is_the_planners_blend_of_both_models(arm):
    """With coupled_weight c the fit term is (1 - c) J/J_qc (paper) + c J_lin/J_lin,qc, the
    linearised ratio that of the compiled kernel (physics.kernels.linear_objective_kernel)
    on the same plans; c = 0 is the paper model alone, and the gradient reaches the weights."""
    from flexarm_planner.physics.kernels import linear_objective_kernel
    from flexarm_planner.planning.qc import via_point_coefficients

    tarm = dm.TorchArm.from_arm(arm)
    ratio_only = dataclasses.replace(TINY, loss="ratio", limit_weight=0.0, position_weight=0.0)
    blended = dataclasses.replace(ratio_only, coupled_weight=0.4)
    norm = am.input_normalisation(arm, TINY)
    batch = am.sample_requests(arm, np.random.default_rng(5), 3, TINY)
    torch.manual_seed(1)
    net = am.GeneralNetwork(3, 3, TINY.hidden, TINY.phase_features)
    torch.nn.init.normal_(net.W2, std=0.05)
    paper_cost, paper_parts = am.plan_cost(net, arm, tarm, norm, batch, ratio_only)
    cost, parts = am.plan_cost(net, arm, tarm, norm, batch, blended)
    np.testing.assert_allclose(paper_cost.detach().numpy(), paper_parts["ratio"], rtol=1e-12)
    np.testing.assert_allclose(cost.detach().numpy(),
                               0.6 * parts["ratio"] + 0.4 * parts["linear_ratio"], rtol=1e-12)
    with torch.no_grad():
        via, x0 = am.network_via_points(net, norm, batch, 3, tarm)
    K = 4
    steps = K * int(np.ceil(batch.duration.max() / (K * blended.linear_step) - 1e-9))
    for i in range(3):
        s, g, T = rest_state(batch.start[i]), rest_state(batch.goal[i]), float(batch.duration[i])
        J = np.empty(2)
        times, coeffs = via_point_coefficients(s, g, np.stack([via[i, 0].numpy(),
                                                               x0[i].numpy()]), T)
        linear_objective_kernel(times, coeffs, T / steps, steps, arm.arrays(), J)
        assert parts["linear_ratio"][i] == pytest.approx(J[0] / J[1], rel=1e-7)
    cost.sum().backward()
    assert float(net.W2.grad.abs().sum()) > 0.0


def test_a_blended_training_records_the_coupled_figure(arm, tmp_path):
    """A (tiny) training on the blended cost: the model's meta names the objective, and the
    learning curve and report carry the validation J/J_qc of the linearised coupled model."""
    settings = dataclasses.replace(TINY, steps=2, batch_size=4, validation_size=4,
                                   coupled_weight=0.4, linear_step=0.05)
    path = tmp_path / "blend.npz"
    model, info = am.train_general(arm, path, settings, resume=False)
    assert "0.4 J/J_qc (coupled model linearised" in model.training["objective"]
    lines = am.write_general_outputs(path, model, info)
    rows = (tmp_path / "blend_loss.csv").read_text().splitlines()
    assert rows[0].endswith(",val_linear_ratio") and len(rows) == 3
    last = rows[-1].split(",")
    assert len(last) == 7 and 0.0 < float(last[-1]) < 10.0
    assert any("linearised coupled model: mean J/J_qc" in x for x in lines)


def test_a_second_stage_starts_from_the_given_models_weights(arm, tmp_path, trained):
    """--init: at a vanishing learning rate the second stage ends where the first did (its
    weights were loaded, not drawn afresh); a model of another size is refused."""
    path = tmp_path / "second.npz"
    still = dataclasses.replace(TINY, steps=2, learning_rate=1e-15)
    model, _ = am.train_general(arm, path, still, resume=False, init=trained[0])
    np.testing.assert_allclose(model.W1, trained[1].W1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.W2, trained[1].W2, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="not a general model of this size"):
        am.train_general(arm, tmp_path / "other.npz", dataclasses.replace(still, hidden=9),
                         resume=False, init=trained[0])


# ---------------------------------------------------------------------- several heads
HEADS = dataclasses.replace(TINY, heads=3)


@pytest.fixture(scope="module")
def trained_heads(arm, tmp_path_factory):
    path = tmp_path_factory.mktemp("heads") / "heads.npz"
    model, info = am.train_general(arm, path, HEADS, resume=False)
    return path, model, info


def _one_head(net: am.GeneralNetwork, k: int) -> am.GeneralNetwork:
    """A one-head network with ``net``'s hidden layer and its head ``k``."""
    one = am.GeneralNetwork(3, 3, net.W1.shape[1], True)
    with torch.no_grad():
        one.W1.copy_(net.W1)
        one.b1.copy_(net.b1)
        one.W2.copy_(net.W2[:, k * net.outputs:(k + 1) * net.outputs])
    return one


def test_a_request_costs_what_its_best_head_costs_relaxed_by_the_others(arm):
    """Winner-takes-all: with epsilon 0 a request's cost is the least of its heads' costs (each
    head's computed as a one-head network), with epsilon e it is (1 - e) that + e times the
    mean of the other heads'; the parts are the best head's."""
    tarm, norm = dm.TorchArm.from_arm(arm), am.input_normalisation(arm, HEADS)
    batch = am.sample_requests(arm, np.random.default_rng(6), 5, HEADS)
    torch.manual_seed(2)
    net = am.GeneralNetwork(3, 3, HEADS.hidden, True, heads=3)
    torch.nn.init.normal_(net.W2, std=0.05)
    with torch.no_grad():
        per_head = torch.stack([am.plan_cost(_one_head(net, k), arm, tarm, norm, batch,
                                             TINY)[0] for k in range(3)])
        ratios = np.stack([am.plan_cost(_one_head(net, k), arm, tarm, norm, batch, TINY)[1]
                           ["ratio"] for k in range(3)])
        best, parts = am.plan_cost(net, arm, tarm, norm, batch, HEADS, epsilon=0.0)
        relaxed, _ = am.plan_cost(net, arm, tarm, norm, batch, HEADS, epsilon=0.2)
    lowest, winner = per_head.min(dim=0)
    torch.testing.assert_close(best, lowest, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(parts["head"], winner.numpy())
    np.testing.assert_allclose(parts["ratio"], ratios[winner.numpy(), np.arange(5)], rtol=1e-10)
    others = (per_head.sum(dim=0) - lowest) / 2
    torch.testing.assert_close(relaxed, 0.8 * lowest + 0.2 * others, rtol=1e-10, atol=1e-12)
    assert len(set(winner.tolist())) > 1 or per_head.std(dim=0).min() > 0  # distinct heads


def test_only_the_winning_head_learns_when_epsilon_is_zero(arm):
    tarm, norm = dm.TorchArm.from_arm(arm), am.input_normalisation(arm, HEADS)
    batch = am.sample_requests(arm, np.random.default_rng(8), 1, HEADS)
    torch.manual_seed(3)
    net = am.GeneralNetwork(3, 3, HEADS.hidden, True, heads=3)
    torch.nn.init.normal_(net.W2, std=0.05)
    cost, parts = am.plan_cost(net, arm, tarm, norm, batch, HEADS, epsilon=0.0)
    cost.sum().backward()
    O, k = net.outputs, int(parts["head"][0])
    grads = [float(net.W2.grad[:, h * O:(h + 1) * O].abs().sum()) for h in range(3)]
    assert grads[k] > 0.0 and all(g == 0.0 for h, g in enumerate(grads) if h != k)


def test_a_one_head_model_starts_every_head_of_a_wider_network(arm, trained):
    """--init with a one-head model: head 1 is its head, the others start from it plus noise
    (head_spread; 0: copies), so that the winner-takes-all training can part them."""
    model = trained[1]
    O = model.W2.shape[1]
    for spread in (0.5, 0.0):
        settings = dataclasses.replace(HEADS, head_spread=spread)
        net = am.GeneralNetwork(3, 3, TINY.hidden, True, heads=3)
        am.load_weights(net, model, settings)
        W2 = net.W2.detach().numpy()
        np.testing.assert_array_equal(W2[:, :O], model.W2)
        for k in (1, 2):
            if spread:
                assert not np.allclose(W2[:, k * O:(k + 1) * O], model.W2)
            else:
                np.testing.assert_array_equal(W2[:, k * O:(k + 1) * O], model.W2)
    three = dataclasses.replace(model, W2=np.tile(model.W2, 3), b2=np.zeros(3 * O), heads=3)
    with pytest.raises(ValueError, match="heads"):  # 3 heads do not fit a 2-head network
        am.load_weights(am.GeneralNetwork(3, 3, TINY.hidden, True, heads=2), three, settings)


def test_the_exported_heads_plan_what_the_trained_heads_plan(arm, trained_heads):
    """Every head of the model file (BpnnModel.head_via_points, the primary first) is the
    trained network's head, and every head is odd under the mirror."""
    loaded, batch, via = _exported_and_trained(arm, trained_heads[0], HEADS)
    assert loaded.heads == 3 and loaded.W2.shape == (HEADS.hidden, 3 * 27)
    for i in range(3):
        s, g, T = rest_state(batch.start[i]), rest_state(batch.goal[i]), float(batch.duration[i])
        x0, scale = x0_via_points(s, g, T, 3), motion_scale(s, g, T, 3)
        heads = loaded.head_via_points(request_features(s, g, T), x0, scale)
        np.testing.assert_allclose(heads, via[i].numpy(), rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(heads[0], loaded.via_points(s, g, T))
        mirrored = loaded.head_via_points(request_features(-s, -g, T), -x0, scale)
        np.testing.assert_allclose(mirrored, -heads, atol=1e-12)


def test_the_validation_stream_is_no_other_purposes_stream(arm):
    # the database draws its random goals from default_rng([seed, 1]) and the trainer its
    # batches from default_rng(seed): the validation requests must come from neither (drawn
    # uniformly: the families' corner requests at the joint limits repeat in every stream)
    tiny = dataclasses.replace(TINY, family_fraction=0.0)
    val = am.sample_requests(arm, am.validation_stream(0), 64, tiny)
    again = am.sample_requests(arm, am.validation_stream(0), 64, tiny)
    np.testing.assert_array_equal(val.start, again.start)
    db_goals = np.stack([s.goal[:, 0] for s in SamplePlan(seed=0).samples(arm)])
    old = am.sample_requests(arm, np.random.default_rng([0, 1]), 64, tiny)  # the earlier stream
    assert np.abs(old.start[:, None] - db_goals[None]).max(axis=-1).min() < 1e-12
    batch = am.sample_requests(arm, np.random.default_rng(0), 64, tiny)
    moving = np.any(val.start != 0.0, axis=1)  # the paper's slice starts at 0 in every stream
    assert moving.sum() > 16
    for mine, other in ((val.start[moving], db_goals), (val.goal, db_goals),
                        (val.goal, batch.goal), (val.start[moving], batch.start)):
        assert np.abs(mine[:, None] - other[None]).max(axis=-1).min() > 1e-6
