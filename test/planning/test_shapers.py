"""Input shapers (issue 7): unit sum, cancellation of an undamped oscillator, exact representation."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.shapers import (ShaperTooLongError, convolve, first_mode_frequencies,
                                     make_shaper, shaped_quintic, zv_shaper, zvd_shaper)
from flexarm_planner.physics.vibration import paper_response

W = 2.0 * math.pi * 1.3  # design frequency, rad/s


@pytest.mark.parametrize("make", [zv_shaper, zvd_shaper])
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.3])
def test_unit_sum_and_times(make, zeta):
    sh = make(W, zeta)
    assert sh.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert np.all(sh.amplitudes > 0)
    wd = W * math.sqrt(1 - zeta**2)
    expected = [0.0, math.pi / wd, 2 * math.pi / wd][:len(sh.times)]
    np.testing.assert_allclose(sh.times, expected, rtol=1e-14)


def test_undamped_amplitudes():
    np.testing.assert_allclose(zv_shaper(W).amplitudes, [0.5, 0.5])
    np.testing.assert_allclose(zvd_shaper(W).amplitudes, [0.25, 0.5, 0.25])


def _residual_amplitude(w, impulses, t_end):
    """x'' + w^2 x = w^2 u(t), u = shaped unit step; amplitude of x - 1 after the last impulse
    (scipy solve_ivp, tight tolerances)."""
    amps, times = impulses

    def u(t):
        return sum(a for a, tk in zip(amps, times) if t >= tk)

    def rhs(t, y):
        return [y[1], w * w * (u(t) - y[0])]

    # integrate piecewise so the step discontinuities fall on interval ends
    y = np.zeros(2)
    edges = list(times[1:]) + [t_end]
    t0 = 0.0
    for t1 in edges:
        sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-14,
                        t_eval=None)
        y = sol.y[:, -1]
        t0 = t1
    # after the last impulse the motion is free: amplitude from the state
    x, v = y[0] - 1.0, y[1]
    return math.hypot(x, v / w)


@pytest.mark.parametrize("make", [zv_shaper, zvd_shaper])
def test_cancels_undamped_oscillator(make):
    unshaped = _residual_amplitude(W, ([1.0], [0.0]), 3.0)
    assert unshaped == pytest.approx(1.0, rel=1e-6)  # closed form: 1 - cos(w t)
    sh = make(W)
    shaped = _residual_amplitude(W, (sh.amplitudes, sh.times), 3.0)
    assert shaped < 0.01 * unshaped
    # closed form too: residual = |sum A_k exp(i w t_k)|
    closed = abs(np.sum(sh.amplitudes * np.exp(1j * W * sh.times)))
    assert closed < 1e-12


def test_zvd_more_robust_than_zv():
    # 20 % frequency error: ZVD leaves less vibration than ZV (its selling point)
    w = 1.2 * W
    zv, zvd = zv_shaper(W), zvd_shaper(W)
    r_zv = abs(np.sum(zv.amplitudes * np.exp(1j * w * zv.times)))
    r_zvd = abs(np.sum(zvd.amplitudes * np.exp(1j * w * zvd.times)))
    assert r_zvd < r_zv < 1.0


def test_damped_shaper_cancels_damped_oscillator():
    zeta = 0.1
    for make in (zv_shaper, zvd_shaper):
        sh = make(W, zeta)
        wd = W * math.sqrt(1 - zeta**2)
        # residual of a damped mode ~ |sum A_k exp(zeta w t_k) exp(i wd t_k)|
        r = abs(np.sum(sh.amplitudes * np.exp(zeta * W * sh.times) * np.exp(1j * wd * sh.times)))
        assert r < 1e-12


def _direct_sum(start, goal, T, freqs, kind, t):
    sh = [(zv_shaper if kind == "zv" else zvd_shaper)(w) for w in freqs]
    out = [np.zeros((t.size, len(freqs))) for _ in range(3)]
    for j, s in enumerate(sh):
        q = qc_trajectory(np.array([[start[j], 0, 0]]), np.array([[goal[j], 0, 0]]), T - s.length)
        for a, tk in zip(s.amplitudes, s.times):
            p, v, acc = q.at_time(t - tk)
            out[0][:, j] += a * p[:, 0]
            out[1][:, j] += a * v[:, 0]
            out[2][:, j] += a * acc[:, 0]
    return out


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_piecewise_quintic_is_exact(kind):
    rng = np.random.default_rng(1)
    start = np.array([0.1, -0.3, 0.2])
    goal = np.array([1.5, -1.0, 2.0])
    freqs = np.array([8.45, 20.4, 29.0])
    T = 1.0
    traj = shaped_quintic(start, goal, T, freqs, kind)
    assert traj.duration == pytest.approx(T)
    t = np.concatenate([rng.uniform(0, T, 500), traj.knot_times])
    got = traj.at_time(t)
    want = _direct_sum(start, goal, T, freqs, kind, t)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-9, rtol=0)
    p, v, a = traj.at_time(np.array([0.0, T]))
    np.testing.assert_allclose(p, [start, goal], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)


def test_first_mode_frequency_and_midpoint_choice():
    arm = default_arm()
    w = first_mode_frequencies(arm, np.zeros(3))
    M = mass_matrix(arm, np.zeros(3))
    assert M[0, 0] == pytest.approx(4412.5)
    np.testing.assert_allclose(w, np.sqrt(arm.stiffness / np.diag(M)))
    goal = np.array([1.5, -1.0, 2.0])
    t_default = shaped_quintic(np.zeros(3), goal, 1.0, kind="zvd", arm=arm)
    t_mid = shaped_quintic(np.zeros(3), goal, 1.0,
                           first_mode_frequencies(arm, goal / 2), kind="zvd", arm=arm)
    assert t_default == t_mid


def test_shaper_longer_than_motion_raises():
    with pytest.raises(ShaperTooLongError, match="joint 1"):
        shaped_quintic(np.zeros(2), np.ones(2), 0.5, [2 * math.pi / 0.6, 50.0], "zvd")


def test_convolved_shaper_cancels_every_mode():
    ws = [8.0, 21.0, 29.0]
    sh = zv_shaper(ws[0])
    for w in ws[1:]:
        sh = convolve(sh, zv_shaper(w))
    assert sh.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert sh.length == pytest.approx(sum(math.pi / w for w in ws))
    for w in ws:
        assert abs(np.sum(sh.amplitudes * np.exp(1j * w * sh.times))) < 1e-12
    # merging impulses at equal times: ZV * ZV = ZVD (undamped)
    zz = convolve(zv_shaper(W), zv_shaper(W))
    np.testing.assert_allclose(zz.amplitudes, zvd_shaper(W).amplitudes, atol=1e-15)
    np.testing.assert_allclose(zz.times, zvd_shaper(W).times, atol=1e-12)


@pytest.mark.parametrize("design,kind", [("multimode", "zv"), ("per_joint", "zvd")])
def test_exact_for_both_designs(design, kind):
    arm = default_arm()
    goal = np.array([1.5, -1.0, 2.0])
    traj = shaped_quintic(np.zeros(3), goal, 1.0, kind=kind, arm=arm, design=design)
    t = np.random.default_rng(3).uniform(0, 1, 300)
    freqs = first_mode_frequencies(arm, goal / 2)
    sh = [make_shaper(kind, w) for w in freqs]
    if design == "multimode":
        c = sh[0]
        for x in sh[1:]:
            c = convolve(c, x)
        sh = [c] * 3
    for j in range(3):
        q = qc_trajectory(np.array([[0.0, 0, 0]]), np.array([[goal[j], 0, 0]]), 1.0 - sh[j].length)
        want = sh[j].apply(lambda tt: q.at_time(tt)[0][:, 0], t)
        np.testing.assert_allclose(traj.at_time(t)[0][:, j], want, atol=1e-9)


def test_multimode_zv_reduces_vibration_on_arm():
    # On the paper's reference motion the multimode ZV-shaped quintic leaves less end-of-motion
    # energy and a lower J than QC (per-joint shaping does not, see the module docstring).
    arm = default_arm()
    goal = np.array([1.5, -1.0, 2.0])
    qc = paper_response(arm, qc_trajectory(np.zeros((3, 3)),
                                           np.stack([goal, np.zeros(3), np.zeros(3)], -1), 1.0))
    zv = paper_response(arm, shaped_quintic(np.zeros(3), goal, 1.0, kind="zv", arm=arm,
                                            design="multimode"))
    assert zv.V_end < 0.5 * qc.V_end
    assert zv.J < qc.J
    with pytest.raises(ShaperTooLongError):  # three ZVD delays exceed 1 s on this arm
        shaped_quintic(np.zeros(3), goal, 1.0, kind="zvd", arm=arm, design="multimode")
