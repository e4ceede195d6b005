"""Input shapers (issue 7): unit sum, cancellation of an undamped oscillator, exact representation;
the EI shaper's defining properties (vibration V at the design frequency, wider 5 % band)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.shapers import (EI_VTOL, SHAPERS, ShaperTooLongError, convolve,
                                     ei_shaper, first_mode_frequencies, make_shaper,
                                     residual_vibration, shaped_quintic, zv_shaper, zvd_shaper)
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


def _residual_amplitude(w, impulses, t_end, zeta=0.0):
    """x'' + 2 zeta w x' + w^2 x = w^2 u(t), u = shaped unit step; amplitude of x - 1 at t_end,
    after the last impulse (scipy solve_ivp, tight tolerances)."""
    amps, times = impulses

    def u(t):
        return sum(a for a, tk in zip(amps, times) if t >= tk)

    def rhs(t, y):
        return [y[1], w * w * (u(t) - y[0]) - 2.0 * zeta * w * y[1]]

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
    wd = w * math.sqrt(1.0 - zeta * zeta)
    return math.hypot(x, (v + zeta * w * x) / wd)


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
    sh = [SHAPERS[kind](w) for w in freqs]
    out = [np.zeros((t.size, len(freqs))) for _ in range(3)]
    for j, s in enumerate(sh):
        q = qc_trajectory(np.array([[start[j], 0, 0]]), np.array([[goal[j], 0, 0]]), T - s.length)
        for a, tk in zip(s.amplitudes, s.times):
            p, v, acc = q.at_time(t - tk)
            out[0][:, j] += a * p[:, 0]
            out[1][:, j] += a * v[:, 0]
            out[2][:, j] += a * acc[:, 0]
    return out


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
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


@pytest.mark.parametrize("design,kind", [("multimode", "zv"), ("per_joint", "zvd"),
                                         ("per_joint", "ei")])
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


# --- EI (extra-insensitive) shaper --------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.1, 0.3])
@pytest.mark.parametrize("v_tol", [0.02, EI_VTOL, 0.1])
def test_ei_unit_sum_positive_increasing(zeta, v_tol):
    sh = ei_shaper(W, zeta, v_tol)
    assert sh.kind == "ei" and sh.amplitudes.size == 3
    assert sh.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert np.all(sh.amplitudes > 0)
    assert sh.times[0] == 0.0 and np.all(np.diff(sh.times) > 0)


def test_ei_undamped_closed_form_and_one_period():
    V = 0.05
    sh = ei_shaper(W)
    np.testing.assert_allclose(sh.amplitudes, [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4], rtol=1e-15)
    np.testing.assert_allclose(sh.times, [0.0, math.pi / W, 2 * math.pi / W], rtol=1e-15)
    # the delay it adds: one period, as ZVD
    assert sh.length == pytest.approx(2 * math.pi / W, rel=1e-15) == zvd_shaper(W).length
    same = make_shaper("ei", W)
    np.testing.assert_array_equal(same.amplitudes, sh.amplitudes)
    np.testing.assert_array_equal(same.times, sh.times)
    with pytest.raises(ValueError, match="tolerance"):
        ei_shaper(W, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown shaper"):
        make_shaper("eii", W)


@pytest.mark.parametrize("zeta", [0.0, 0.1])
def test_ei_residual_is_v_at_design_frequency(zeta):
    # EI's defining property: residual V (not 0) at the design frequency, a local maximum there
    V = EI_VTOL
    sh = ei_shaper(W, zeta)
    assert residual_vibration(sh, W, zeta) == pytest.approx(V, abs=1e-12)
    # independent check: the damped oscillator integrated with scipy: the shaped step's residual
    # amplitude at the last impulse t_N against an unshaped step's just after it is given (the
    # normalisation of V(w): an unshaped step at t_N)
    shaped = _residual_amplitude(W, (sh.amplitudes, sh.times), sh.length, zeta)
    unshaped = _residual_amplitude(W, ([1.0], [0.0]), 1e-9, zeta)
    assert shaped / unshaped == pytest.approx(V, rel=1e-6)
    # dV/dw = 0 at w (local maximum): V just either side is below V, to second order
    for f in (0.99, 1.01):
        r = float(residual_vibration(sh, f * W, zeta))
        assert V - 1e-3 < r < V
    # and two zeros either side of the design frequency
    w = np.linspace(0.7, 1.3, 60001) * W
    v = residual_vibration(sh, w, zeta)
    lo, hi = w < W, w > W
    assert v[lo].min() < 1e-4 and v[hi].min() < 1e-4


def _band(kind, V=EI_VTOL, zeta=0.0):
    """(lo, hi): the band of w'/w around 1 where V(w') <= V, measured on a 1e-5 grid."""
    x = np.linspace(0.5, 1.5, 100001)
    v = residual_vibration(make_shaper(kind, W, zeta), x * W, zeta)
    ok = v <= V + 1e-12
    i = 50000  # x = 1
    assert ok[i]
    lo = i - np.argmin(ok[i::-1])  # first index of the run of ok containing i
    hi = i + np.argmin(ok[i:]) - 1
    return x[lo], x[hi]


def test_ei_insensitivity_band_wider_than_zvd():
    # Undamped, at 5 % vibration (closed forms: ZV |w'/w - 1| <= 1 - 2 arccos(V)/pi = 3.18 %,
    # ZVD 1 - 2 arccos(sqrt V)/pi = 14.36 %, EI 1 - arccos((3V - 1)/(1 + V))/pi = 19.97 %)
    bands = {k: _band(k) for k in ("zv", "zvd", "ei")}
    for k, half in (("zv", 1 - 2 * math.acos(0.05) / math.pi),
                    ("zvd", 1 - 2 * math.acos(math.sqrt(0.05)) / math.pi),
                    ("ei", 1 - math.acos((3 * 0.05 - 1) / 1.05) / math.pi)):
        assert bands[k] == pytest.approx((1 - half, 1 + half), abs=2e-5)
    np.testing.assert_allclose(bands["zv"], (0.9682, 1.0318), atol=1e-4)
    np.testing.assert_allclose(bands["zvd"], (0.8564, 1.1436), atol=1e-4)
    np.testing.assert_allclose(bands["ei"], (0.8003, 1.1997), atol=1e-4)
    # where ZVD is above 5 % (just outside its band) EI is still within it
    zvd, ei = zvd_shaper(W), ei_shaper(W)
    for x in np.concatenate([np.linspace(0.801, 0.856, 50), np.linspace(1.144, 1.199, 50)]):
        assert residual_vibration(zvd, x * W) > 0.05
        assert residual_vibration(ei, x * W) <= 0.05
    # same delay, 39 % wider band
    assert (bands["ei"][1] - bands["ei"][0]) > 1.35 * (bands["zvd"][1] - bands["zvd"][0])
    # lightly damped too (zeta = 0.05): EI's band still contains ZVD's
    zl, zh = _band("zvd", zeta=0.05)
    el, eh = _band("ei", zeta=0.05)
    assert el < zl and eh > zh


def test_ei_shaped_quintic_ends_at_goal_at_rest_one_period_later():
    # a quintic of duration Tq shaped with EI ends Tq + one period later, at the goal, at rest
    start, goal = np.array([0.2, -0.4]), np.array([1.1, 0.6])
    freqs = np.array([9.0, 23.0])
    Tq = 0.6
    T = Tq + 2 * math.pi / freqs[0]  # joint 1: one period added
    traj = shaped_quintic(start, goal, T, freqs, "ei")
    assert traj.duration == pytest.approx(T)
    p, v, a = traj.at_time(np.array([0.0, T]))
    np.testing.assert_allclose(p, [start, goal], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    q = qc_trajectory(np.array([[start[0], 0, 0]]), np.array([[goal[0], 0, 0]]), Tq)
    t = np.linspace(0.0, T, 401)
    want = ei_shaper(freqs[0]).apply(lambda tt: q.at_time(tt)[0][:, 0], t)
    np.testing.assert_allclose(traj.at_time(t)[0][:, 0], want, atol=1e-9)
    # still moving until the very end (the last impulse's quintic ends at T)
    assert abs(traj.at_time(np.array([T - 0.05]))[1][0, 0]) > 1e-3


def test_ei_multimode_cancels_within_tolerance_every_mode():
    ws = [20.0, 30.0, 40.0]
    start, goal = np.zeros(3), np.array([1.0, -0.5, 0.8])
    traj = shaped_quintic(start, goal, 1.0, ws, "ei", design="multimode")
    c = ei_shaper(ws[0])
    for w in ws[1:]:
        c = convolve(c, ei_shaper(w))
    assert c.length == pytest.approx(sum(2 * math.pi / w for w in ws))
    for w in ws:  # each factor contributes at most V: the product is <= V at every design w
        assert residual_vibration(c, w) <= EI_VTOL + 1e-12
    t = np.linspace(0.0, 1.0, 301)
    for j in range(3):
        q = qc_trajectory(np.array([[0.0, 0, 0]]), np.array([[goal[j], 0, 0]]), 1.0 - c.length)
        want = c.apply(lambda tt: q.at_time(tt)[0][:, 0], t)
        np.testing.assert_allclose(traj.at_time(t)[0][:, j], want, atol=1e-9)
    p, v, _ = traj.at_time(np.array([1.0]))
    np.testing.assert_allclose(p[0], goal, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)


def test_residual_vibration_matches_closed_form_of_zv_zvd():
    w = np.linspace(0.5, 1.5, 11) * W
    phi = math.pi * w / W
    np.testing.assert_allclose(residual_vibration(zv_shaper(W), w), np.abs(np.cos(phi / 2)),
                               atol=1e-14)
    np.testing.assert_allclose(residual_vibration(zvd_shaper(W), w), np.cos(phi / 2) ** 2,
                               atol=1e-14)
    # damped: ZV/ZVD designed with zeta cancel exactly at w (as test_damped_shaper_... above)
    assert residual_vibration(zvd_shaper(W, 0.1), W, 0.1) < 1e-12
