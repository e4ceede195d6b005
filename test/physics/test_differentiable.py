"""The differentiable torch models (issue 13, item 3) against the compiled kernels, and their
gradient against finite differences of the compiled objective (an independent computation)."""
from __future__ import annotations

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
