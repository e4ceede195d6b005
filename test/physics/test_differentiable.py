"""The differentiable torch models (issue 13, item 3) against the compiled kernels, and their
gradient against finite differences of the compiled objective (an independent computation);
with a payload per request (a batched arm, issue 33) against the kernels of each arm carrying
its payload."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from flexarm_planner.physics import differentiable as dm
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.dynamics import inverse_dynamics, mass_matrix
from flexarm_planner.physics.kernels import linear_objective_kernel
from flexarm_planner.physics.limits import motion_peaks
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning.qc import via_point_coefficients, x0_via_points

#: torch and a (tiny) training or the compiled kernels' first load: seconds each
pytestmark = pytest.mark.slow

STEPS = 160


@pytest.fixture(scope="module")
def arm():
    return default_arm()


@pytest.fixture(scope="module")
def tarm(arm):
    return dm.TorchArm.from_arm(arm)


def _requests(seed=3, count=4):
    """Random rest-to-rest requests with perturbed via-points: (start, goal, T, via) each."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        T = float(rng.uniform(0.5, 2.5))
        s, g = rest_state(rng.uniform(-2, 2, 3)), rest_state(rng.uniform(-2, 2, 3))
        x0 = x0_via_points(s, g, T)
        out.append((s, g, T, x0 + rng.normal(0, 0.03, x0.shape) * [1, 1 / T, 1 / T**2]))
    return out


def _torch_paper_J(tarm, s, g, T, via):
    knots = torch.tensor(np.concatenate([s[None], via, g[None]])[None])
    dur = torch.tensor([T], dtype=torch.float64)
    coeffs = dm.quintic_coefficients(dur / 4, knots)
    return dm.paper_objective(tarm, dm.sample_motion(coeffs, dur, STEPS))


def test_quintic_coefficients_match_the_kernel():
    for s, g, T, via in _requests():
        _, ref = via_point_coefficients(s, g, via[None], T)
        knots = torch.tensor(np.concatenate([s[None], via, g[None]])[None])
        got = dm.quintic_coefficients(torch.tensor([T / 4], dtype=torch.float64), knots).numpy()
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_rigid_matches_the_compiled_dynamics(arm, tarm):
    rng = np.random.default_rng(0)
    th, om, al = (rng.normal(size=(5, 3)) for _ in range(3))
    M, tau = dm.rigid(tarm, *(torch.tensor(a) for a in (th, om, al)))
    np.testing.assert_allclose(M.numpy(), mass_matrix(arm, th), rtol=1e-12)
    np.testing.assert_allclose(tau.numpy(), inverse_dynamics(arm, th, om, al), rtol=1e-10,
                               atol=1e-8)
    Md, _ = dm.rigid(tarm, *(torch.tensor(a) for a in (th, om, al)), full_mass=False)
    np.testing.assert_allclose(Md.numpy(), np.diagonal(mass_matrix(arm, th), axis1=-2, axis2=-1))


def test_paper_objective_matches_the_fast_stepper_at_the_same_step(arm, tarm):
    """The affine scan is the fast stepper's recurrence: same J to rounding."""
    for s, g, T, via in _requests():
        times, coeffs = via_point_coefficients(s, g, via[None], T)
        ref = objective_batch(arm, times, coeffs, dt=T / STEPS)[0]
        assert _torch_paper_J(tarm, s, g, T, via).item() == pytest.approx(ref, rel=1e-7)


def test_coupled_objective_matches_the_compiled_rk4(arm, tarm):
    s, g, T, via = _requests(count=1)[0]
    times, coeffs = via_point_coefficients(s, g, via[None], T)
    steps = int(round(T / 2e-3))
    ref = coupled_objective_batch(arm, times, coeffs, dt=T / steps)[0]
    got = dm.coupled_objective(tarm, torch.tensor(coeffs), torch.tensor([T], dtype=torch.float64), steps).item()
    assert got == pytest.approx(ref, rel=1e-6)


def test_gradient_of_J_agrees_with_finite_differences_of_the_compiled_objective(arm, tarm):
    """dJ/d(via-points) by autograd against central differences of objective_batch (numba)."""
    s, g, T, via = _requests(seed=11, count=1)[0]
    v = torch.tensor(via, requires_grad=True)
    knots = torch.cat([torch.tensor(s)[None], v, torch.tensor(g)[None]])[None]
    dur = torch.tensor([T], dtype=torch.float64)
    J = dm.paper_objective(tarm, dm.sample_motion(dm.quintic_coefficients(dur / 4, knots), dur,
                                                  STEPS))
    (grad,) = torch.autograd.grad(J.sum(), v)
    grad = grad.numpy().ravel()
    scale = np.broadcast_to(np.array([1.0, 1 / T, 1 / T**2]), via.shape).ravel()
    h = 1e-6 * scale
    D = via.size
    plus = via.ravel() + np.diag(h)
    minus = via.ravel() - np.diag(h)
    sets = np.concatenate([plus, minus]).reshape(2 * D, *via.shape)
    times, coeffs = via_point_coefficients(s, g, sets, T)
    Js = objective_batch(arm, times, coeffs, dt=T / STEPS)
    fd = (Js[:D] - Js[D:]) / (2 * h)
    big = np.abs(fd) > 1e-3 * np.abs(fd).max()
    np.testing.assert_allclose(grad[big], fd[big], rtol=2e-4)
    np.testing.assert_allclose(grad, fd, atol=1e-4 * np.abs(fd).max())


LINEAR_STEPS = 60  # the planner's 15 exact steps per segment


def _linear_kernel_J(arm, times, coeffs, T):
    J = np.empty(len(coeffs))
    linear_objective_kernel(times, np.ascontiguousarray(coeffs), T / LINEAR_STEPS, LINEAR_STEPS,
                            arm.arrays(), J)
    return J


def _torch_linear_J(tarm, knots, T):
    dur = torch.tensor([T] * knots.shape[0], dtype=torch.float64)
    coeffs = dm.quintic_coefficients(dur / 4, knots)
    return dm.linearized_objective(tarm, dm.sample_motion(coeffs, dur, LINEAR_STEPS))


def test_linearized_objective_matches_the_compiled_exact_steps(arm, tarm):
    """The scan of 6 x 6 affine maps is linear_objective_kernel's recurrence: same J to 1e-7."""
    for s, g, T, via in _requests():
        times, coeffs = via_point_coefficients(s, g, via[None], T)
        knots = torch.tensor(np.concatenate([s[None], via, g[None]])[None])
        assert _torch_linear_J(tarm, knots, T).item() == pytest.approx(
            _linear_kernel_J(arm, times, coeffs, T)[0], rel=1e-7)


def test_the_matrix_exponential_is_scipys():
    """differentiable._expm (scaling and squaring, Taylor degree 8) against scipy's expm on
    matrices of 1-norm 1e-3 to 1e3, and its gradient against torch.linalg.matrix_exp's."""
    from scipy.linalg import expm

    rng = np.random.default_rng(4)
    X = rng.normal(size=(6, 6, 6)) * np.logspace(-3, 2, 6)[:, None, None]
    got = dm._expm(torch.tensor(X)).numpy()
    for x, e in zip(X, got):
        ref = expm(x)
        np.testing.assert_allclose(e, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
    Xt = torch.tensor(X[:4], requires_grad=True)
    W = torch.tensor(rng.normal(size=(4, 6, 6)))
    (g1,) = torch.autograd.grad((dm._expm(Xt) * W).sum(), Xt)
    (g2,) = torch.autograd.grad((torch.linalg.matrix_exp(Xt) * W).sum(), Xt)
    np.testing.assert_allclose(g1.numpy(), g2.numpy(), rtol=1e-6, atol=1e-9 * g2.abs().max().item())


def test_gradient_of_the_linearized_J_agrees_with_finite_differences_of_the_kernel(arm, tarm):
    """dJ_lin/d(via-points) by autograd (through matrix_exp, the solves and the forward
    differences of G_theta, G_omega) against central differences of the numba kernel."""
    s, g, T, via = _requests(seed=12, count=1)[0]
    v = torch.tensor(via, requires_grad=True)
    knots = torch.cat([torch.tensor(s)[None], v, torch.tensor(g)[None]])[None]
    (grad,) = torch.autograd.grad(_torch_linear_J(tarm, knots, T).sum(), v)
    grad = grad.numpy().ravel()
    scale = np.broadcast_to(np.array([1.0, 1 / T, 1 / T**2]), via.shape).ravel()
    h = 1e-5 * scale
    D = via.size
    sets = np.concatenate([via.ravel() + np.diag(h), via.ravel() - np.diag(h)]).reshape(
        2 * D, *via.shape)
    times, coeffs = via_point_coefficients(s, g, sets, T)
    Js = _linear_kernel_J(arm, times, coeffs, T)
    fd = (Js[:D] - Js[D:]) / (2 * h)
    big = np.abs(fd) > 1e-3 * np.abs(fd).max()
    np.testing.assert_allclose(grad[big], fd[big], rtol=1e-3)
    np.testing.assert_allclose(grad, fd, atol=1e-4 * np.abs(fd).max())


def test_motion_peaks_agree_with_the_dense_check(arm, tarm):
    """The grid's peaks (40 points per segment) are close to the dense check's (other points)."""
    for s, g, T, via in _requests(seed=5):
        times, coeffs = via_point_coefficients(s, g, via[None], T)
        ref, _ = motion_peaks(arm, times, coeffs[0])
        motion = dm.sample_motion(torch.tensor(coeffs), torch.tensor([T], dtype=torch.float64), STEPS)
        got = dm.motion_peaks(tarm, motion)[0].numpy()
        np.testing.assert_allclose(got, ref, rtol=2e-2)


def test_sample_motion_needs_whole_segments(tarm):
    coeffs = torch.zeros(1, 4, 3, 6, dtype=torch.float64)
    with pytest.raises(ValueError, match="multiple of the 4 segments"):
        dm.sample_motion(coeffs, torch.tensor([1.0]), 150)


# ---------------------------------------------------------------------- a payload per request
PAYLOADS = np.array([0.0, 40.0, 125.0, 250.0])  # kg; 250 = the paper arm's last link mass


def _carrying(arm, p):
    """The arm file's arm carrying ``p`` kg at its tip, as the planner makes it."""
    return dataclasses.replace(arm, payload=arm.payload + float(p))


def test_a_batched_arm_is_the_arm_carrying_each_requests_payload(arm, tarm):
    """with_payloads: row b's masses and centroids are those of the arm carrying payload b
    (ArmParameters.effective_masses), and rigid's M and tau per request those of the compiled
    dynamics of that arm."""
    batched = tarm.with_payloads(torch.tensor(PAYLOADS))
    assert batched.batched and not tarm.batched and batched.m.shape == (4, 3)
    rng = np.random.default_rng(1)
    th, om, al = (rng.normal(size=(4, 7, 3)) for _ in range(3))  # (B, G, n)
    M, tau = dm.rigid(batched, *(torch.tensor(a) for a in (th, om, al)))
    for b, p in enumerate(PAYLOADS):
        m, lg = _carrying(arm, p).effective_masses
        np.testing.assert_allclose(batched.m[b].numpy(), m, rtol=1e-15)
        np.testing.assert_allclose(batched.lg[b].numpy(), lg, rtol=1e-15)
        np.testing.assert_allclose(M[b].numpy(), mass_matrix(_carrying(arm, p), th[b]),
                                   rtol=1e-12)
        np.testing.assert_allclose(tau[b].numpy(),
                                   inverse_dynamics(_carrying(arm, p), th[b], om[b], al[b]),
                                   rtol=1e-10, atol=1e-8)
    assert not np.allclose(M[0].numpy(), M[-1].numpy(), rtol=0.05)  # the payload counts


def _one_request_per_payload(seed=6):
    """One random request with perturbed via-points, its knots repeated per payload."""
    s, g, T, via = _requests(seed=seed, count=1)[0]
    times, coeffs = via_point_coefficients(s, g, via[None], T)
    knots = torch.tensor(np.concatenate([s[None], via, g[None]])[None]).repeat(len(PAYLOADS),
                                                                              1, 1, 1)
    return T, times, coeffs, knots, torch.full((len(PAYLOADS),), T, dtype=torch.float64)


def test_paper_objective_per_payload_is_the_compiled_objective_of_the_arm_carrying_it(arm, tarm):
    """J of a batched arm, request b carrying payload b, against the compiled fast stepper on
    dataclasses.replace(arm, payload=p) at the same step; its gradient (via-points and
    payloads) is finite."""
    T, times, coeffs, knots, dur = _one_request_per_payload()
    knots.requires_grad_(True)
    payload = torch.tensor(PAYLOADS, requires_grad=True)
    J = dm.paper_objective(tarm.with_payloads(payload), dm.sample_motion(
        dm.quintic_coefficients(dur / 4, knots), dur, STEPS))
    ref = [objective_batch(_carrying(arm, p), times, coeffs, dt=T / STEPS)[0] for p in PAYLOADS]
    np.testing.assert_allclose(J.detach().numpy(), ref, rtol=1e-7)
    assert ref[-1] > 1.2 * ref[0]  # a payload changes J: the comparison can tell
    gk, gp = torch.autograd.grad(J.sum(), (knots, payload))
    assert torch.isfinite(gk).all() and torch.isfinite(gp).all() and gk.abs().sum() > 0


def test_the_linearized_objective_per_payload_is_the_kernels_of_the_arm_carrying_it(arm, tarm):
    T, times, coeffs, knots, dur = _one_request_per_payload(seed=7)
    got = dm.linearized_objective(tarm.with_payloads(torch.tensor(PAYLOADS)), dm.sample_motion(
        dm.quintic_coefficients(dur / 4, knots), dur, LINEAR_STEPS))
    ref = [_linear_kernel_J(_carrying(arm, p), times, coeffs, T)[0] for p in PAYLOADS]
    np.testing.assert_allclose(got.numpy(), ref, rtol=1e-7)


def test_the_coupled_objective_per_payload_is_the_compiled_rk4_of_the_arm_carrying_it(arm, tarm):
    T, times, coeffs, _, _ = _one_request_per_payload(seed=8)
    steps = int(round(T / 4e-3))
    two = PAYLOADS[[0, -1]]
    got = dm.coupled_objective(tarm.with_payloads(torch.tensor(two)),
                               torch.tensor(coeffs).repeat(2, 1, 1, 1),
                               torch.tensor([T, T], dtype=torch.float64), steps)
    ref = [coupled_objective_batch(_carrying(arm, p), times, coeffs, dt=T / steps)[0]
           for p in two]
    np.testing.assert_allclose(got.numpy(), ref, rtol=1e-6)


def test_motion_peaks_per_payload_are_those_of_the_arm_carrying_it(arm, tarm):
    T, times, coeffs, knots, dur = _one_request_per_payload(seed=9)
    motion = dm.sample_motion(dm.quintic_coefficients(dur / 4, knots), dur, STEPS)
    got = dm.motion_peaks(tarm.with_payloads(torch.tensor(PAYLOADS)), motion).numpy()
    for b, p in enumerate(PAYLOADS):
        one = dm.Motion(*(a[b:b + 1] for a in (motion.theta, motion.omega, motion.alpha)),
                        motion.h[b:b + 1], motion.duration[b:b + 1])
        ref = dm.motion_peaks(dm.TorchArm.from_arm(_carrying(arm, p)), one)[0].numpy()
        np.testing.assert_allclose(got[b], ref, rtol=1e-12)
    assert got[-1, 2].max() > 1.2 * got[0, 2].max()  # the torque grows with the payload


def test_a_batched_arm_is_refused_where_it_does_not_fit(tarm):
    batched = tarm.with_payloads(torch.tensor([0.0, 10.0]))
    with pytest.raises(ValueError, match="batched already"):
        batched.with_payloads(torch.tensor([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"payloads must be of shape \(B,\)"):
        tarm.with_payloads(torch.tensor([[1.0]]))
    th = torch.zeros(3, 5, 3, dtype=torch.float64)  # 3 requests for an arm of 2
    with pytest.raises(ValueError, match="their first dimension must be the requests'"):
        dm.rigid(batched, th, th, th)
