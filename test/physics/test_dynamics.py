"""Kinematics and rigid dynamics (issue 3, item 2), checked against hand computations
and against independent finite-difference forms of the same mechanics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import ArmParameters, default_arm
from flexarm_planner.physics.dynamics import (bias_forces, end_effector, forward_kinematics,
                                      inverse_dynamics, mass_matrix)

from support.arms import ARMS, L  # noqa: E402  (test/ is on sys.path)
from support.reference import kinetic_energy


@pytest.fixture(params=sorted(ARMS), ids=lambda n: f"n{n}")
def arm(request):
    return ARMS[request.param]


def _e(a):
    return np.array([math.cos(a), math.sin(a)])


def _configs(arm, count, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.lower, arm.upper, size=(count, arm.n))


# ---------------------------------------------------------------------------- kinematics

def test_forward_kinematics_by_hand():
    arm = default_arm()
    th = np.array([0.3, -0.5, 0.7])
    a1, a2, a3 = 0.3, -0.2, 0.5                       # absolute link angles
    O2 = 2.0 * _e(a1)
    O3 = O2 + 1.0 * _e(a2)
    tip = O3 + 1.0 * _e(a3)
    joints, cents = forward_kinematics(arm, th)
    np.testing.assert_allclose(joints, [[0, 0], O2, O3, tip], atol=1e-15)
    np.testing.assert_allclose(cents, [1.0 * _e(a1), O2 + 0.5 * _e(a2), O3 + 1.0 * _e(a3)],
                               atol=1e-15)
    np.testing.assert_allclose(end_effector(arm, th), tip, atol=1e-15)
    np.testing.assert_allclose(end_effector(arm, [0, 0, 0]), [4.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(end_effector(arm, [math.pi / 2, 0, 0]), [0.0, 4.0], atol=1e-15)
    np.testing.assert_allclose(end_effector(arm, [0, math.pi / 2, 0]), [2.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(end_effector(arm, [0, math.pi / 2, -math.pi / 2]), [3.0, 1.0],
                               atol=1e-15)


def test_mass_matrix_at_zero_by_hand():
    # Straight arm along x: O = 0, 2, 3; centroids at x = 1, 2.5, 4.
    M = mass_matrix(default_arm(), np.zeros(3))
    assert M[0, 0] == pytest.approx(4412.5, rel=1e-14)  # spec reference value
    expected = np.array([[4412.5, 2062.5, 1000.0],
                         [2062.5, 1012.5, 500.0],
                         [1000.0, 500.0, 250.0]])
    np.testing.assert_allclose(M, expected, rtol=1e-14)


def test_broadcast_shapes(arm):
    n = arm.n
    th = _configs(arm, 20).reshape(4, 5, n)
    om = np.linspace(-1, 1, n)                        # broadcast against (4, 5, n)
    al = np.ones((4, 5, n))
    joints, cents = forward_kinematics(arm, th)
    assert joints.shape == (4, 5, n + 1, 2) and cents.shape == (4, 5, n, 2)
    assert end_effector(arm, th).shape == (4, 5, 2)
    assert mass_matrix(arm, th).shape == (4, 5, n, n)
    assert inverse_dynamics(arm, th, om, al).shape == (4, 5, n)
    assert bias_forces(arm, th, om).shape == (4, 5, n)
    assert kinetic_energy(arm, th, om).shape == (4, 5)
    assert mass_matrix(arm, th[0, 0]).shape == (n, n)
    # Batched results equal the one-configuration results.
    np.testing.assert_allclose(mass_matrix(arm, th)[2, 3], mass_matrix(arm, th[2, 3]), rtol=1e-15)
    np.testing.assert_allclose(inverse_dynamics(arm, th, om, al)[1, 4],
                               inverse_dynamics(arm, th[1, 4], om, al[1, 4]), rtol=1e-15)
    with pytest.raises(ValueError):
        mass_matrix(arm, np.zeros((2, n + 1)))


# ---------------------------------------------------------------------------- mass matrix

def test_mass_matrix_is_inverse_dynamics_of_unit_accelerations(arm):
    n = arm.n
    th = _configs(arm, 25, seed=1)
    M = mass_matrix(arm, th)
    z = np.zeros_like(th)
    for j in range(n):
        unit = np.zeros_like(th)
        unit[:, j] = 1.0
        col = inverse_dynamics(arm, th, z, unit)
        np.testing.assert_allclose(col, M[:, :, j], rtol=1e-12, atol=1e-12 * np.abs(M).max())


def test_mass_matrix_symmetric_positive_definite(arm):
    M = mass_matrix(arm, _configs(arm, 200, seed=2))
    np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 0.0
    # Diagonal entry i is the moment of links i..n about O_i: at least m_n * (distance)^2 > 0.
    assert np.all(np.diagonal(M, axis1=-2, axis2=-1) > 0)


def test_kinetic_energy_from_centroid_velocities(arm):
    """1/2 w^T M w = 1/2 sum m_i |v_i|^2 with v_i from central differences of forward kinematics."""
    rng = np.random.default_rng(3)
    th = _configs(arm, 20, seed=3)
    w = rng.uniform(-2.0, 2.0, size=th.shape)
    eps = 1e-6
    v = (forward_kinematics(arm, th + eps * w)[1] - forward_kinematics(arm, th - eps * w)[1]) / (2 * eps)
    T_fd = 0.5 * np.sum(np.asarray(arm.masses)[:, None] * v**2, axis=(-2, -1))
    T = kinetic_energy(arm, th, w)
    np.testing.assert_allclose(T, T_fd, rtol=1e-8)
    np.testing.assert_allclose(T, 0.5 * np.einsum("bi,bij,bj->b", w, mass_matrix(arm, th), w),
                               rtol=1e-13)


# ---------------------------------------------------------------------------- bias forces

def test_bias_forces_match_lagrangian_form_from_finite_differences_of_M(arm):
    """c_i = sum_jk (dM_ij/dtheta_k - 1/2 dM_jk/dtheta_i) w_j w_k, dM by central differences."""
    n = arm.n
    rng = np.random.default_rng(4)
    th = _configs(arm, 15, seed=4)
    w = rng.uniform(-2.0, 2.0, size=th.shape)
    eps = 1e-5
    dM = np.empty(th.shape + (n, n))                 # dM[b, k, i, j] = dM_ij / dtheta_k
    for k in range(n):
        e = np.zeros(n)
        e[k] = eps
        dM[:, k] = (mass_matrix(arm, th + e) - mass_matrix(arm, th - e)) / (2 * eps)
    c_lag = (np.einsum("bkij,bj,bk->bi", dM, w, w)
             - 0.5 * np.einsum("bijk,bj,bk->bi", dM, w, w))
    c = bias_forces(arm, th, w)
    scale = np.abs(c_lag).max()
    np.testing.assert_allclose(c, c_lag, rtol=1e-6, atol=1e-8 * scale)
    # Zero velocity: no bias torque; c is quadratic in w.
    np.testing.assert_allclose(bias_forces(arm, th, 0 * w), 0.0, atol=1e-12)
    np.testing.assert_allclose(bias_forces(arm, th, 3 * w), 9 * c, rtol=1e-12, atol=1e-9 * scale)


def test_inverse_dynamics_is_M_alpha_plus_c(arm):
    rng = np.random.default_rng(5)
    th = _configs(arm, 15, seed=5)
    w = rng.uniform(-2, 2, size=th.shape)
    a = rng.uniform(-10, 10, size=th.shape)
    tau = inverse_dynamics(arm, th, w, a)
    expected = np.einsum("bij,bj->bi", mass_matrix(arm, th), a) + bias_forces(arm, th, w)
    np.testing.assert_allclose(tau, expected, rtol=1e-11, atol=1e-9 * np.abs(tau).max())


def _smooth_motion(n, t):
    """theta(t) and its first two derivatives, a sum of sines per joint, t (S,)."""
    j = np.arange(1, n + 1)
    A, f, p = 0.6 / j, 1.3 + 0.7 * j, 0.4 * j
    th = A * np.sin(f * t[:, None] + p)
    om = A * f * np.cos(f * t[:, None] + p)
    al = -A * f**2 * np.sin(f * t[:, None] + p)
    return th, om, al


def test_inverse_dynamics_is_newton_euler_with_finite_difference_accelerations(arm):
    """tau_i = sum_{j>=i} m_j (r_j - O_i) x r_j'' with r_j'' from central differences in time."""
    n = arm.n
    t = np.linspace(0.0, 2.0, 9)
    h = 1e-4
    th, om, al = _smooth_motion(n, t)
    r = [forward_kinematics(arm, _smooth_motion(n, t + s)[0]) for s in (-h, 0.0, h)]
    joints, cents = r[1]
    acc = (r[2][1] - 2 * r[1][1] + r[0][1]) / h**2                  # (S, n, 2)
    m = np.asarray(arm.masses)
    tau_ne = np.zeros_like(th)
    for i in range(n):
        for j in range(i, n):
            d = cents[:, j] - joints[:, i]
            tau_ne[:, i] += m[j] * (d[:, 0] * acc[:, j, 1] - d[:, 1] * acc[:, j, 0])
    tau = inverse_dynamics(arm, th, om, al)
    np.testing.assert_allclose(tau, tau_ne, rtol=1e-5, atol=1e-6 * np.abs(tau).max())


def test_power_balance_along_a_motion(arm):
    """dT/dt = w . tau (no gravity, no springs): kinetic energy rate by central differences."""
    n = arm.n
    t = np.linspace(0.1, 1.9, 7)
    h = 1e-5
    th, om, al = _smooth_motion(n, t)
    Tp = kinetic_energy(arm, *_smooth_motion(n, t + h)[:2])
    Tm = kinetic_energy(arm, *_smooth_motion(n, t - h)[:2])
    power = np.sum(om * inverse_dynamics(arm, th, om, al), axis=-1)
    np.testing.assert_allclose((Tp - Tm) / (2 * h), power, rtol=1e-6,
                               atol=1e-7 * np.abs(power).max())
