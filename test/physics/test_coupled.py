"""Coupled ground-truth dynamics M(phi) phi'' + c = -K (phi - theta(t)) (issue 3, item 5):
free-vibration energy conservation, fixed-step RK4 against DOP853, spec reference value."""
from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import ArmParameters, default_arm
from flexarm_planner.physics.dynamics import end_effector, mass_matrix
from flexarm_planner.planning.qc import qc_trajectory, via_point_trajectory, x0_via_points
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.reference import coupled_energy, simulate_reference
from flexarm_sim.simulator import CoupledSimulator

from support.arms import ARMS, GOALS, L  # noqa: E402  (test/ is on sys.path)
SIM_STEP = 1e-4   # the simulator's step: 10 kHz, ~12 steps per period of the 529 rad/s mode


def _free_vibration_drift(arm, theta0, delta0, dt, duration=2.0, chunk=0.01):
    """Max relative change of coupled_energy over ``duration`` of free vibration."""
    sim = CoupledSimulator(arm, dt=dt, initial_positions=theta0)
    sim.phi = theta0 + delta0
    E0 = float(coupled_energy(arm, sim.phi, sim.phi_rate, theta0))
    per = int(round(chunk / dt))
    drift = 0.0
    for _ in range(int(round(duration / chunk))):
        sim.step(per)
        E = float(coupled_energy(arm, sim.phi, sim.phi_rate, theta0))
        drift = max(drift, abs(E - E0) / E0)
    assert sim.t == pytest.approx(duration)
    # The commanded arm stood still the whole time.
    np.testing.assert_array_equal(sim.commanded()[0], theta0)
    return drift, E0


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("config", ["straight", "bent"])
def test_free_vibration_conserves_energy(n, config):
    arm = ARMS[n]
    theta0 = np.zeros(n) if config == "straight" else np.linspace(0.4, -1.1, n)
    delta0 = 0.02 * np.cos(np.arange(n) + 0.5)
    drift, E0 = _free_vibration_drift(arm, theta0, delta0, SIM_STEP)
    assert E0 > 0
    assert drift < 1e-4, drift


@pytest.mark.slow
def test_free_vibration_at_the_simulators_default_step():
    """The issue asks for drift below 1e-4 over 2 s *at the simulator's step*.  The straight
    arm's highest coupled mode is ~529 rad/s, so the default step must be ~1e-4 s: at 1e-3 s
    RK4 loses ~40 % of the energy in 2 s."""
    arm = default_arm()
    w = np.sqrt(np.linalg.eigvals(np.linalg.solve(mass_matrix(arm, np.zeros(3)),
                                                  np.diag(arm.stiffness))).real)
    assert w.max() == pytest.approx(529.0, rel=2e-3)
    default_dt = CoupledSimulator(arm).dt
    sim_default = inspect.signature(simulate).parameters["dt"].default
    assert sim_default == default_dt
    drift, _ = _free_vibration_drift(arm, np.zeros(3), np.array([0.01, -0.02, 0.03]), default_dt)
    assert drift < 1e-4, f"default step {default_dt} s: energy drift {drift:.3g} over 2 s"


@pytest.mark.slow
def test_rk4_against_dop853_and_spec_value():
    arm = default_arm()
    qc = qc_trajectory(rest_state([0, 0, 0]), rest_state([1.5, -1.0, 2.0]), 1.0)
    rk4 = simulate(arm, qc, dt=SIM_STEP, record_every=10)       # sampled every 1 ms
    ref = simulate_reference(arm, qc)                             # sampled every 1 ms
    assert rk4.t.shape == ref.t.shape == (1001,)
    np.testing.assert_allclose(rk4.t, ref.t, atol=1e-12)
    assert abs(rk4.J - ref.J) / ref.J < 1e-4
    np.testing.assert_allclose(rk4.delta, ref.delta, atol=1e-6 * np.abs(ref.delta).max() + 1e-9)
    # Spec: coupled J = 29378 within 0.5 % (measured 29377.64).
    assert rk4.J == pytest.approx(29378.0, rel=5e-3)
    assert ref.J == pytest.approx(29378.0, rel=5e-3)
    # The decoupled model does not see the inertial coupling: its J differs a lot.
    assert paper_response(arm, qc).J == pytest.approx(17182.0, rel=3e-3)
    # End effector of the deflected arm from forward kinematics of phi = theta + delta.
    np.testing.assert_allclose(rk4.end_effector_actual, end_effector(arm, rk4.theta + rk4.delta),
                               rtol=1e-14)


def test_rk4_converges_at_fourth_order():
    arm = default_arm()
    s, g = rest_state([0, 0, 0]), rest_state([1.5, -1.0, 2.0])
    x0 = x0_via_points(s, g, 1.0)
    traj = via_point_trajectory(s, g, x0 + np.random.default_rng(3).normal(scale=[0.05, 0.15, 1.0],
                                                                             size=x0.shape), 1.0)
    ref = simulate_reference(arm, traj, dt=1e-2)
    end = ref.delta[-1]
    err = {}
    for dt in (4e-4, 2e-4):
        r = simulate(arm, traj, dt=dt, record_every=int(round(1e-2 / dt)))
        np.testing.assert_allclose(r.t, ref.t, atol=1e-12)
        err[dt] = np.abs(r.delta[-1] - end).max()
    order = math.log2(err[4e-4] / err[2e-4])
    assert 3.5 < order < 4.5, (err, order)


def test_stateful_simulator_matches_simulate():
    arm = default_arm()
    qc = qc_trajectory(rest_state([0, 0, 0]), rest_state([1.5, -1.0, 2.0]), 1.0)
    r = simulate(arm, qc, dt=SIM_STEP, t_after=0.2)
    sim = CoupledSimulator(arm, dt=SIM_STEP)
    sim.step(50)                                                   # idle, holding zero
    np.testing.assert_array_equal(sim.phi, 0.0)
    sim.set_trajectory(qc)                                         # starts now, t = 5 ms
    assert sim.motion_active
    sim.step(12000)
    assert not sim.motion_active
    np.testing.assert_allclose(sim.phi, r.phi[-1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sim.phi_rate, r.delta_rate[-1] + r.omega[-1], rtol=1e-10, atol=1e-12)
    # After the motion (commanded at rest at the goal) the coupled energy is conserved.
    after = r.t > 1.0 + 1e-12
    E = coupled_energy(arm, r.phi[after], r.delta_rate[after], r.theta[after])
    assert np.ptp(E) / E[0] < 1e-4
    with pytest.raises(ValueError):
        sim.set_trajectory(qc_trajectory(rest_state([0, 0]), rest_state([1, 1]), 1.0))
    with pytest.raises(ValueError):
        CoupledSimulator(arm, dt=0.0)


@pytest.mark.parametrize("n", [2, 4])
def test_other_arm_sizes_coupled(n):
    arm = ARMS[n]
    qc = qc_trajectory(rest_state(np.zeros(n)), rest_state(GOALS[n]), 1.0)
    r = simulate(arm, qc, dt=SIM_STEP, t_after=0.5, record_every=10)
    assert r.t.shape == (1501,)
    for a in (r.theta, r.omega, r.delta, r.delta_rate):
        assert a.shape == (1501, n)
    assert r.V.shape == (1501,) and r.end_effector_deflection.shape == (1501,)
    ref = simulate_reference(arm, qc)
    assert abs(r.J - ref.J) / ref.J < 1e-4
    m = r.metrics()
    assert len(m["peak_deflection"]) == n and m["residual_amplitude"] > 0
    after = r.t > 1.0 + 1e-12
    E = coupled_energy(arm, r.phi[after], r.delta_rate[after], r.theta[after])
    assert np.ptp(E) / E[0] < 1e-4
    assert coupled_energy(arm, r.phi, r.delta_rate + r.omega, r.theta).shape == (1501,)


def test_coupled_objective_batch_matches_simulate():
    """Batched J on the coupled model: one RK4 implementation, so at
    the simulator step it equals simulate(...).J, and at its 2 ms default it is within 1e-3."""
    from flexarm_planner.physics.coupled import coupled_objective_batch as batch
    from flexarm_planner.planning.qc import via_point_coefficients

    arm = default_arm()
    s, g = rest_state([0, 0, 0]), rest_state([1.5, -1.0, 2.0])
    x0 = x0_via_points(s, g, 1.0)
    via = x0 + np.random.default_rng(7).normal(scale=[0.05, 0.15, 1.0], size=(4,) + x0.shape)
    via[0] = x0
    times, coeffs = via_point_coefficients(s, g, via, 1.0)
    J_sim = np.array([simulate(arm, via_point_trajectory(s, g, v, 1.0), dt=SIM_STEP).J
                      for v in via])
    np.testing.assert_allclose(batch(arm, times, coeffs, dt=SIM_STEP), J_sim, rtol=1e-12)
    np.testing.assert_allclose(batch(arm, times, coeffs), J_sim, rtol=1e-3)
    assert J_sim[0] == pytest.approx(29378.0, rel=5e-3)


# ---------------------------------------------------------------- the damped true arm
def _damped(arm, zeta):
    import dataclasses
    return dataclasses.replace(arm, damping_ratios=(zeta,) * arm.n)


@pytest.mark.parametrize("n", [2, 3])
def test_damped_rk4_matches_dop853(n):
    arm = _damped(ARMS[n], 0.03)
    traj = qc_trajectory(rest_state([0.0] * n), rest_state(GOALS[n]), 1.0)
    fast = simulate(arm, traj, dt=SIM_STEP, t_after=0.5, record_every=10)
    ref = simulate_reference(arm, traj, dt=1e-3, t_after=0.5)
    scale = np.abs(ref.delta).max()
    np.testing.assert_allclose(fast.delta, ref.delta, atol=1e-7 * scale)
    # and the damping did something: less residual deflection than the undamped arm's
    undamped = simulate(ARMS[n], traj, dt=SIM_STEP, t_after=0.5, record_every=10)
    late = fast.t > 1.2
    assert np.abs(fast.delta[late]).max() < 0.9 * np.abs(undamped.delta[late]).max()


def test_zero_damping_steps_as_the_undamped_simulator_bit_for_bit():
    from flexarm_planner.physics.kernels import damped_rk4_advance, rk4_advance
    arm = default_arm()
    traj = qc_trajectory(rest_state([0.0] * 3), rest_state(GOALS[3]), 1.0)
    states = []
    for damped in (False, True):
        phi, phid = np.zeros(3), np.zeros(3)
        if damped:
            damped_rk4_advance(traj.knot_times, traj.coefficients, 0.0, SIM_STEP, 5000, phi,
                               phid, arm.arrays(), np.zeros(3))
        else:
            rk4_advance(traj.knot_times, traj.coefficients, 0.0, SIM_STEP, 5000, phi, phid,
                        arm.arrays())
        states.append(np.concatenate([phi, phid]))
    np.testing.assert_array_equal(states[0], states[1])


def test_damping_ratio_gives_the_logarithmic_decrement_of_one_spring():
    # one link: m lg^2 delta'' + c delta' + k delta = 0, free vibration from a deflection;
    # successive peaks shrink by exp(-2 pi zeta / sqrt(1 - zeta^2)).
    zeta = 0.05
    arm = ArmParameters(lengths=(1.0,), masses=(2.0,), centroids=(0.5,), area_moments=None,
                        stiffness_override=(800.0,), damping_ratios=(zeta,),
                        joint_names=("a",), joint_lower_limits=(-1.0,), joint_upper_limits=(1.0,))
    sim = CoupledSimulator(arm, dt=1e-5)
    sim.phi[:] = 0.01
    trace = []
    for _ in range(40000):  # 0.4 s, ~ 2.5 periods of 6.4 Hz
        sim.step(1)
        trace.append(sim.phi[0])
    x = np.array(trace)
    peaks = [x[i] for i in range(1, len(x) - 1) if x[i - 1] < x[i] > x[i + 1]]
    ratio = peaks[1] / peaks[0]
    assert ratio == pytest.approx(math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta ** 2)),
                                  rel=1e-4)


@pytest.mark.parametrize("duration", [0.5927257629873064, 1.2345])
def test_a_recorded_simulation_measures_j_at_the_motions_end(duration):
    """J and V_end (eq. 53) are taken at the motion's end whatever the recording interval:
    recording every 10th of 5927 steps once left the last 7 steps out, and on this fast move
    the quintic's coupled J came out 14 % low (1 % at 1.2345 s)."""
    q = qc_trajectory(rest_state([2.3, 1.77, 2.24]), rest_state([0.76, 1.75, 0.12]), duration)
    arm = default_arm()
    every = simulate(arm, q, dt=1e-4, record_every=10)
    assert np.min(np.abs(every.t - duration)) < 1e-12  # the motion's end is a recorded sample
    assert every.J == pytest.approx(simulate(arm, q, dt=1e-4).J, rel=1e-4)
