"""Coupled flexible-link dynamics: the simulator's ground truth (beyond the paper).

    M(phi) phi'' + c(phi, phi') = -K (phi - theta(t))

theta(t) is the commanded trajectory (an ideal position servo drives the
motor side), phi the actual link angles, K = diag(k_i).  Unlike the paper's
model the inertial coupling between joints is kept.

* :func:`rk4_run`: fixed-step classical RK4 (compiled), the stepper of
  :class:`flexarm_sim.simulator.CoupledSimulator` (the real-time simulator node).
* :func:`simulate`: a whole trajectory (plus optional settling time) at the
  fixed step, as a :class:`~flexarm_planner.physics.vibration.VibrationResponse`.
* :func:`simulate_reference`: adaptive DOP853 at tight tolerances, for checks.

Mass matrix and bias forces come from :func:`flexarm_planner.physics.dynamics.rigid_kernel`.
No ROS imports.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import bias_forces, mass_matrix, rigid_kernel
from flexarm_planner.physics.trajectory import Trajectory, trajectory_state
from flexarm_planner.physics.vibration import VibrationResponse, batch_arguments, n_steps

__all__ = ["rk4_run", "simulate", "simulate_reference", "coupled_energy"]


@njit(cache=True, nogil=True)
def _acceleration(phi, phid, theta, l, m, lg, k, M, c, zeros, work, out):
    """phi'' = M(phi)^-1 (-c(phi, phi') - K (phi - theta)), Cholesky solve (M is SPD)."""
    n = phi.shape[0]
    rigid_kernel(phi, phid, zeros, l, m, lg, M, c, work)
    for i in range(n):
        out[i] = -c[i] - k[i] * (phi[i] - theta[i])
    # In-place Cholesky M = L L^T (lower triangle of M overwritten).
    for j in range(n):
        s = M[j, j]
        for p in range(j):
            s -= M[j, p] * M[j, p]
        M[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for p in range(j):
                s -= M[i, p] * M[j, p]
            M[i, j] = s / M[j, j]
    for i in range(n):
        s = out[i]
        for p in range(i):
            s -= M[i, p] * out[p]
        out[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for p in range(i + 1, n):
            s -= M[p, i] * out[p]
        out[i] = s / M[i, i]


@njit(cache=True, nogil=True)
def _rk4_step(knot_times, coeffs, t, h, phi, phid, l, m, lg, k, M, c, zeros, work, pos, vel,
              acc, kv, kp, yp, yv):
    """One classical RK4 step of the coupled model from t to t + h, (phi, phid) in place.

    Scratch: M (n, n), c, zeros, pos, vel, acc, yp, yv (n,), work (6, n), kv and kp (4, n).
    On return pos, vel, acc hold the commanded state at t + h."""
    n = phi.shape[0]
    trajectory_state(knot_times, coeffs, t, pos, vel, acc)
    for i in range(n):
        kp[0, i] = phid[i]
    _acceleration(phi, phid, pos, l, m, lg, k, M, c, zeros, work, kv[0])
    trajectory_state(knot_times, coeffs, t + 0.5 * h, pos, vel, acc)
    for stage in range(1, 4):
        a = 0.5 * h if stage < 3 else h
        if stage == 3:
            trajectory_state(knot_times, coeffs, t + h, pos, vel, acc)
        for i in range(n):
            yp[i] = phi[i] + a * kp[stage - 1, i]
            yv[i] = phid[i] + a * kv[stage - 1, i]
            kp[stage, i] = yv[i]
        _acceleration(yp, yv, pos, l, m, lg, k, M, c, zeros, work, kv[stage])
    for i in range(n):
        phi[i] += h / 6.0 * (kp[0, i] + 2.0 * kp[1, i] + 2.0 * kp[2, i] + kp[3, i])
        phid[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])


@njit(cache=True, nogil=True)
def rk4_run(knot_times, coeffs, t0, h, steps, phi, phid, l, m, lg, k,
             out_t, out_theta, out_omega, out_phi, out_phid, record_every):
    """Advance (phi, phid) in place by ``steps`` RK4 steps of size h from t0.

    Every ``record_every`` steps (and at the start) the state is written to the
    out_* arrays (if they have rows).  Returns the number of rows written."""
    n = phi.shape[0]
    M = np.empty((n, n))
    c = np.empty(n)
    zeros = np.zeros(n)
    work = np.empty((6, n))
    pos = np.empty(n)
    vel = np.empty(n)
    acc = np.empty(n)
    kv = np.empty((4, n))
    kp = np.empty((4, n))
    yp = np.empty(n)
    yv = np.empty(n)
    rows = out_t.shape[0]
    r = 0
    if rows > 0 and record_every > 0:
        trajectory_state(knot_times, coeffs, t0, pos, vel, acc)
        out_t[0] = t0
        for i in range(n):
            out_theta[0, i] = pos[i]
            out_omega[0, i] = vel[i]
            out_phi[0, i] = phi[i]
            out_phid[0, i] = phid[i]
        r = 1
    for s in range(steps):
        t = t0 + s * h
        _rk4_step(knot_times, coeffs, t, h, phi, phid, l, m, lg, k, M, c, zeros, work, pos, vel,
                  acc, kv, kp, yp, yv)
        if record_every > 0 and (s + 1) % record_every == 0 and r < rows:
            out_t[r] = t + h
            for i in range(n):
                out_theta[r, i] = pos[i]
                out_omega[r, i] = vel[i]
                out_phi[r, i] = phi[i]
                out_phid[r, i] = phid[i]
            r += 1
    return r


def simulate(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-4,
             t_after: float = 0.0, record_every: int = 1) -> VibrationResponse:
    """Simulate ``trajectory`` on the coupled model from delta = 0 (phi = theta(0),
    phi' = omega(0)) for its duration plus ``t_after`` seconds of holding the goal."""
    steps_motion = n_steps(trajectory.duration, dt)
    h = trajectory.duration / steps_motion
    steps = steps_motion + int(round(t_after / h))
    n = trajectory.n_joints
    th0, om0, _ = trajectory.at_time(0.0)
    phi, phid = th0.copy(), om0.copy()
    rows = steps // record_every + 1
    out_t = np.empty(rows)
    out = [np.empty((rows, n)) for _ in range(4)]
    l, m, lg, k = arm.arrays()
    r = rk4_run(trajectory.knot_times, trajectory.coefficients, trajectory.knot_times[0], h, steps,
                 phi, phid, l, m, lg, k, out_t, *out, record_every)
    th, om, ph, phd = (a[:r] for a in out)
    return VibrationResponse.from_states("coupled", arm, out_t[:r], th, om, ph - th, phd - om,
                                         t_end=trajectory.knot_times[-1])


def simulate_reference(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-3,
                       t_after: float = 0.0, rtol: float = 1e-11,
                       atol: float = 1e-12) -> VibrationResponse:
    """Adaptive DOP853 integration of the coupled model (reference for the RK4 stepper)."""
    from scipy.integrate import solve_ivp

    n = trajectory.n_joints
    k = arm.stiffness
    t0 = trajectory.knot_times[0]
    tf = trajectory.knot_times[-1] + t_after

    def rhs(t, y):
        phi, phid = y[:n], y[n:]
        th, _, _ = trajectory.at_time(t)
        M = mass_matrix(arm, phi)
        c = bias_forces(arm, phi, phid)
        return np.concatenate([phid, np.linalg.solve(M, -c - k * (phi - th))])

    th0, om0, _ = trajectory.at_time(0.0)
    steps = n_steps(tf - t0, dt)
    t_eval = t0 + (tf - t0) * np.arange(steps + 1) / steps
    sol = solve_ivp(rhs, (t0, tf), np.concatenate([th0, om0]), method="DOP853", rtol=rtol,
                    atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    th, om, _ = trajectory.at_time(sol.t)
    return VibrationResponse.from_states("coupled_reference", arm, sol.t, th, om,
                                         sol.y[:n].T - th, sol.y[n:].T - om,
                                         t_end=trajectory.knot_times[-1])


def coupled_energy(arm: ArmParameters, phi: np.ndarray, phi_rate: np.ndarray,
                   theta: np.ndarray) -> np.ndarray:
    """Total mechanical energy 1/2 phi'^T M(phi) phi' + 1/2 sum k (phi - theta)^2, (...).

    Conserved when the commanded arm is at rest (free vibration)."""
    M = mass_matrix(arm, phi)
    pr = np.asarray(phi_rate, float)
    kin = 0.5 * np.einsum("...i,...ij,...j->...", pr, M, pr)
    return kin + 0.5 * np.sum(arm.stiffness * (np.asarray(phi, float) - theta) ** 2, axis=-1)


@njit(cache=True, nogil=True)
def _coupled_objective_kernel(knot_times, coeffs, h, steps, l, m, lg, k, J):
    """J of the coupled model (same V formula as the paper's model, eq. 43-45, 53) for B
    trajectories coeffs (B, K, n, 6), RK4 with step h, from delta = 0."""
    B = coeffs.shape[0]
    n = coeffs.shape[2]
    M = np.empty((n, n))
    Mc = np.empty((n, n))
    c = np.empty(n)
    zeros = np.zeros(n)
    work = np.empty((6, n))
    pos = np.empty(n); vel = np.empty(n); acc = np.empty(n)
    phi = np.empty(n); phid = np.empty(n)
    kv = np.empty((4, n))
    kp = np.empty((4, n))
    yp = np.empty(n)
    yv = np.empty(n)
    t0 = knot_times[0]
    T = steps * h
    for b in range(B):
        cb = coeffs[b]
        trajectory_state(knot_times, cb, t0, pos, vel, acc)
        for i in range(n):
            phi[i] = pos[i]
            phid[i] = vel[i]
        V = 0.0
        integral = 0.0
        for s in range(steps):
            _rk4_step(knot_times, cb, t0 + s * h, h, phi, phid, l, m, lg, k, M, c, zeros, work,
                      pos, vel, acc, kv, kp, yp, yv)
            # V at t + h with M_ii of the commanded configuration (same formula as the paper's)
            rigid_kernel(pos, vel, acc, l, m, lg, Mc, c, work)
            Vnew = 0.0
            for i in range(n):
                d = phi[i] - pos[i]
                dv = phid[i] - vel[i]
                Vnew += 0.5 * k[i] * d * d + 0.5 * Mc[i, i] * dv * dv
            integral += 0.5 * h * (V + Vnew)
            V = Vnew
        J[b] = V + integral / T


def coupled_objective_batch(arm: ArmParameters, knot_times: np.ndarray, coeffs: np.ndarray,
                            dt: float = 2e-3) -> np.ndarray:
    """J measured on the coupled model for a batch of trajectories (B, K, n, 6), shape (B,).

    RK4 at ``dt`` (2 ms default: the motion barely excites the stiff 529 rad/s mode; J agrees
    with the 0.1 ms simulation to about 4e-5 at 2 ms and 7e-4 at 4 ms, the PSO polish's
    step; see test_coupled)."""
    knot_times, coeffs, h, steps, J = batch_arguments(knot_times, coeffs, dt)
    l, m, lg, k = arm.arrays()
    _coupled_objective_kernel(knot_times, coeffs, h, steps, l, m, lg, k, J)
    return J
