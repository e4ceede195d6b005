"""The paper's vibration model (Theorem 1), its solvers, residual energy and J
(issue 3, items 3-4), against the spec's reference values and a DOP853 integration."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import ArmParameters, default_arm
from flexarm_planner.physics.dynamics import end_effector, inverse_dynamics, mass_matrix
from flexarm_planner.planning.qc import (qc_trajectory, via_point_coefficients, via_point_trajectory,
                                x0_via_points)
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.reference import (exact_objective, reference_response,
                                               theorem2_response)
from flexarm_planner.physics.vibration import (n_steps, objective, objective_batch,
                                               objective_step, paper_response, residual_energy)
from flexarm_planner.planning.pso import swarm_like_trajectories

from support.arms import ARMS, GOALS, L  # noqa: E402  (test/ is on sys.path)
START3, GOAL3 = rest_state([0.0, 0.0, 0.0]), rest_state([1.5, -1.0, 2.0])  # the spec's QC move


def _via(n, goal, seed=7):
    """A fixed via-point trajectory: X0 plus a deterministic perturbation."""
    s, g = rest_state(np.zeros(n)), rest_state(goal)
    x0 = x0_via_points(s, g, 1.0)
    rng = np.random.default_rng(seed)
    return via_point_trajectory(s, g, x0 + rng.normal(scale=[0.05, 0.15, 1.0], size=x0.shape), 1.0)


@pytest.fixture(scope="module")
def arm():
    return default_arm()


@pytest.fixture(scope="module")
def cases():
    """name -> (trajectory, exact J of the DOP853 reference, reference response)."""
    out = {}
    for name, traj in (("qc", qc_trajectory(START3, GOAL3, 1.0)), ("via", _via(3, GOALS[3]))):
        ref = reference_response(default_arm(), traj)
        out[name] = (traj, exact_objective(ref), ref)
    return out


# ---------------------------------------------------------------------------- spec reference values

def test_spec_reference_values(arm, cases):
    traj, J_ref, ref = cases["qc"]
    fast = paper_response(arm, traj)
    th2 = theorem2_response(arm, traj)
    for J in (J_ref, ref.J, fast.J, th2.J):
        assert J == pytest.approx(17182.0, rel=3e-3)
    for r in (ref, fast):
        assert r.V_end == pytest.approx(9070.5, rel=1e-4)
        np.testing.assert_allclose(r.delta[-1], [-0.1255, 0.0163, -0.0099], atol=6e-5)
    assert th2.V_end == pytest.approx(9070.5, rel=1e-3)
    np.testing.assert_allclose(th2.delta[-1], [-0.1255, 0.0163, -0.0099], atol=3e-4)


# ---------------------------------------------------------------------------- solvers vs reference

@pytest.mark.parametrize("name", ["qc", "via"])
def test_solvers_match_reference_at_1ms(arm, cases, name):
    traj, J_ref, ref = cases[name]
    for solver in (paper_response, theorem2_response):
        r = solver(arm, traj, dt=1e-3)
        assert abs(r.J - J_ref) / J_ref < 1e-3, solver.__name__
        np.testing.assert_allclose(r.t, ref.t, rtol=0, atol=1e-12)
        # Histories, not only J: deflection error below 0.5 % of the peak deflection.
        err = np.max(np.abs(r.delta - ref.delta), axis=0)
        assert np.all(err < 5e-3 * np.max(np.abs(ref.delta), axis=0)), (solver.__name__, err)
    # The fast stepper is much closer than required.
    fast = paper_response(arm, traj, dt=1e-3)
    assert abs(fast.J - J_ref) / J_ref < 1e-4


@pytest.mark.parametrize("name", ["qc", "via"])
@pytest.mark.parametrize("solver, order", [(paper_response, 2.0), (theorem2_response, 1.0)])
def test_solvers_converge(arm, cases, name, solver, order):
    """Error in J shrinks as the step shrinks, at the expected order
    (fast stepper: midpoint-frozen mass, second order; Theorem 2: mass frozen at the
    step start, first order)."""
    traj, J_ref, _ = cases[name]
    err = {dt: abs(solver(arm, traj, dt=dt).J - J_ref) / J_ref for dt in (2e-3, 1e-3, 5e-4)}
    assert err[5e-4] < err[1e-3] < err[2e-3]
    observed = math.log2(err[2e-3] / err[5e-4]) / 2.0
    assert abs(observed - order) < 0.3, (err, observed)


def test_theorem2_forcing_fit_is_exact_for_the_step(arm, cases):
    """With a fine step Theorem 2 and the fast stepper agree with each other and the reference."""
    traj, J_ref, _ = cases["qc"]
    assert abs(theorem2_response(arm, traj, dt=2.5e-4).J - J_ref) / J_ref < 1e-4
    assert abs(paper_response(arm, traj, dt=2.5e-4).J - J_ref) / J_ref < 1e-6


# ---------------------------------------------------------------------------- batched stepper

def test_objective_batch_equals_paper_response_per_trajectory(arm):
    rng = np.random.default_rng(11)
    x0 = x0_via_points(START3, GOAL3, 1.0)
    via = x0 + rng.normal(scale=[0.05, 0.2, 1.5], size=(8,) + x0.shape)
    via[0] = x0                                          # the QC trajectory itself
    times, coeffs = via_point_coefficients(START3, GOAL3, via, 1.0)
    for dt in (1e-3, 2e-3):
        J = objective_batch(arm, times, coeffs, dt=dt)
        assert J.shape == (8,)
        single = [paper_response(arm, via_point_trajectory(START3, GOAL3, v, 1.0), dt=dt).J
                  for v in via]
        np.testing.assert_allclose(J, single, rtol=1e-12)
    # Particle 0 is QC: same J as the QC quintic.
    assert J[0] == pytest.approx(paper_response(arm, qc_trajectory(START3, GOAL3, 1.0), dt=2e-3).J,
                                 rel=1e-10)
    # Order within the batch does not matter.
    np.testing.assert_allclose(objective_batch(arm, times, coeffs[::-1], dt=2e-3), J[::-1],
                               rtol=1e-15)


# ---------------------------------------------------------------------------- energy and J

def test_residual_energy_and_objective_by_hand(arm):
    th = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5]])
    d = np.array([[0.01, -0.02, 0.03], [0.0, 0.001, 0.0]])
    dr = np.array([[0.5, 0.1, -0.2], [0.2, 0.0, 0.0]])
    V = residual_energy(arm, th, d, dr)
    Md = np.diagonal(mass_matrix(arm, th), axis1=-2, axis2=-1)
    expected = [0.5 * np.sum(arm.stiffness * d[b] ** 2) + 0.5 * np.sum(Md[b] * dr[b] ** 2)
                for b in range(2)]
    np.testing.assert_allclose(V, expected, rtol=1e-14)
    # At theta = 0: M_11 = 4412.5, M_22 = 1012.5, M_33 = 250.
    assert V[0] == pytest.approx(0.5 * (3.15e5 * 1e-4 + 4.2e5 * 4e-4 + 2.1e5 * 9e-4)
                                 + 0.5 * (4412.5 * 0.25 + 1012.5 * 0.01 + 250 * 0.04), rel=1e-13)
    t = np.linspace(0.0, 2.0, 201)
    assert objective(t, np.full_like(t, 3.0)) == pytest.approx(6.0, rel=1e-14)   # V(tf) + mean V
    assert objective(t, t) == pytest.approx(2.0 + 1.0, rel=1e-14)


def test_metrics_consistent_with_histories(arm):
    traj = qc_trajectory(START3, GOAL3, 1.0)
    r = paper_response(arm, traj, t_after=1.0)
    m = r.metrics()
    motion = r.t <= 1.0 + 1e-12
    after = ~motion
    assert r.t[-1] == pytest.approx(2.0)
    assert m["J"] == pytest.approx(r.J) and m["V_end"] == pytest.approx(r.V_end)
    assert m["J"] == pytest.approx(paper_response(arm, traj).J, rel=1e-13)   # t_after leaves J alone
    np.testing.assert_allclose(m["peak_deflection"], np.abs(r.delta[motion]).max(axis=0), rtol=1e-15)
    # End-effector numbers recomputed independently from forward kinematics.
    eed = np.linalg.norm(end_effector(arm, r.theta + r.delta) - end_effector(arm, r.theta), axis=-1)
    assert m["peak_end_effector_deflection"] == pytest.approx(eed[motion].max(), rel=1e-12)
    assert m["final_end_effector_deflection"] == pytest.approx(eed[motion][-1], rel=1e-12)
    assert m["residual_amplitude"] == pytest.approx(eed[after].max(), rel=1e-12)
    np.testing.assert_allclose(m["residual_deflection"], np.abs(r.delta[after]).max(axis=0),
                               rtol=1e-15)
    assert 0 < m["final_end_effector_deflection"] <= m["peak_end_effector_deflection"]
    # After the motion the commanded arm stands still: the decoupled model conserves V exactly.
    V_after = r.V[after]
    assert np.ptp(V_after) / r.V_end < 1e-9
    # Amplitude view: per joint the residual amplitude is sqrt(2 V_i / k_i), i.e. it scales with
    # the square root of the energy, so energy suppression overstates amplitude suppression.
    k = arm.stiffness
    Md = np.diagonal(mass_matrix(arm, GOAL3[:, 0]))
    d_end, v_end = r.delta[motion][-1], r.delta_rate[motion][-1]
    amplitude = np.sqrt(d_end**2 + Md * v_end**2 / k)
    np.testing.assert_allclose(m["residual_deflection"], amplitude, rtol=1e-3)
    # So an energy suppression s of a joint is an amplitude suppression of 1 - sqrt(1 - s)
    # (docs/physics.md): a calmer plan of the same goal (QC in 1.5 s), its residual energy per
    # joint from its own end state, against the free vibration measured after each motion.
    r2 = paper_response(arm, qc_trajectory(START3, GOAL3, 1.5), t_after=1.0)
    motion2 = r2.t <= 1.5 + 1e-12
    d2, v2 = r2.delta[motion2][-1], r2.delta_rate[motion2][-1]
    s = 1.0 - (k * d2**2 + Md * v2**2) / (k * d_end**2 + Md * v_end**2)   # per-joint energy
    assert np.all((s > 0.3) & (s < 1.0)), s                 # a real suppression on every joint
    amplitude_suppression = 1.0 - np.array(r2.metrics()["residual_deflection"]) / np.array(
        m["residual_deflection"])
    np.testing.assert_allclose(amplitude_suppression, 1.0 - np.sqrt(1.0 - s), atol=1e-4)
    assert np.all(amplitude_suppression < s)                # energy overstates amplitude


def test_metrics_without_settling_time(arm):
    r = paper_response(arm, qc_trajectory(START3, GOAL3, 1.0))
    m = r.metrics()
    assert m["residual_amplitude"] == pytest.approx(m["final_end_effector_deflection"])
    np.testing.assert_allclose(m["residual_deflection"], np.abs(r.delta[-1]))


def test_forcing_is_minus_inverse_dynamics(arm):
    """The model's forcing is -tau of the commanded motion: a trajectory with zero
    inverse dynamics (standing still) produces no vibration at all."""
    still = qc_trajectory(GOAL3, GOAL3, 1.0)
    for solver in (paper_response, theorem2_response, reference_response):
        r = solver(arm, still)
        assert np.max(np.abs(r.delta)) == 0.0 and r.J == 0.0
    t = np.linspace(0, 1, 5)
    assert np.all(inverse_dynamics(arm, *still.at_time(t)) == 0.0)


# ---------------------------------------------------------------------------- any n

@pytest.mark.parametrize("n", [2, 4])
def test_other_arm_sizes_run_through_every_solver(n):
    arm = ARMS[n]
    s, g = rest_state(np.zeros(n)), rest_state(GOALS[n])
    qc = qc_trajectory(s, g, 1.0)
    ref = reference_response(arm, qc)
    J_ref = exact_objective(ref)
    assert J_ref > 0
    S = 1001
    for solver in (paper_response, theorem2_response):
        r = solver(arm, qc)
        assert r.t.shape == (S,) and r.V.shape == (S,)
        for a in (r.theta, r.omega, r.delta, r.delta_rate):
            assert a.shape == (S, n)
        assert r.end_effector_actual.shape == (S, 2) and r.end_effector_deflection.shape == (S,)
        assert abs(r.J - J_ref) / J_ref < 1e-3
        assert len(r.metrics()["peak_deflection"]) == n
    x0 = x0_via_points(s, g, 1.0)
    assert x0.shape == (3, n, 3)
    times, coeffs = via_point_coefficients(s, g, np.stack([x0, x0 * 1.01]), 1.0)
    J = objective_batch(arm, times, coeffs)
    assert J.shape == (2,)
    assert J[0] == pytest.approx(paper_response(arm, qc).J, rel=1e-12)
    # Energy conservation of the decoupled model once the motion is over.
    r = paper_response(arm, qc, t_after=0.5)
    V_after = r.V[r.t > 1.0 + 1e-12]
    assert np.ptp(V_after) / r.V_end < 1e-9


# ---------------------------------------------------------------------------- resolution rule

def test_objective_step_keeps_dt_up_to_the_full_resolution_duration_then_fixes_the_step_count():
    assert objective_step(1.0, 1e-3, 2.0) == 1e-3          # 1 s motions: today's 1 ms exactly
    assert objective_step(2.0, 1e-3, 2.0) == 1e-3
    assert objective_step(60.0, 1e-3, None) == 1e-3         # no rule: dt at every duration
    for T in (2.001, 2.5, 7.3, 60.0):
        h = objective_step(T, 1e-3, 2.0)
        assert n_steps(T, h) == 2000 and h == pytest.approx(T / 2000, rel=1e-15)


@pytest.mark.parametrize("T", [2.5, 10.0, 60.0])
def test_capped_resolution_matches_the_1ms_objective(arm, T):
    """2000 steps per motion (the PSO's default resolution_duration of 2 s): J within 2e-4 of
    J at 1 ms (measured: 1.3e-4 at most, bench_deadline.py part 5), on QC and on swarm-like
    trajectories."""
    rng = np.random.default_rng(int(T * 10))
    for _ in range(3):
        times, coeffs = swarm_like_trajectories(arm, T, rng)
        J_1ms = objective_batch(arm, times, coeffs, 1e-3)
        J = objective_batch(arm, times, coeffs, objective_step(T, 1e-3, 2.0))
        np.testing.assert_allclose(J, J_1ms, rtol=2e-4)
