"""Independent reference solutions, for the tests and the benchmarks: none of it runs online.

Nothing in the planner, the trainer, the evaluation or the nodes imports this module; it
exists so that the fast compiled solvers they do use (:mod:`.vibration`'s stepper,
:mod:`.coupled`'s RK4, the refinement's exact linear steps) can be checked against code that
shares none of their approximations.  Each solver is slow on purpose:

* :func:`reference_response` / :func:`exact_objective`: the paper's decoupled model (Theorem 1,
  eq. 2, 28) by adaptive DOP853 (scipy) at tight tolerances, with the integral of V as an extra
  state, so that J (eq. 53) carries no quadrature error;
* :func:`theorem2_response`: the paper's own piecewise analytic solution (Theorem 2,
  eq. 29-42): mass frozen at the step start, forcing fitted by a degree-5 polynomial per step,
  closed-form particular solution;
* :func:`simulate_reference`: the coupled model M(phi) phi'' + c(phi, phi') = -K (phi - theta(t))
  (:mod:`.coupled`) by adaptive DOP853, damping included;
* :func:`coupled_energy`: the coupled model's mechanical energy, conserved in free vibration
  (the check of a stepper's drift);
* :func:`linearized_objective`: J of the coupled model linearised about the commanded motion,
  term by term (below), by classical RK4 over precomputed matrices: the reference of the
  compiled exact linear steps (:func:`~flexarm_planner.physics.kernels.linear_objective_kernel`)
  and of how much of the coupled model's vibration a linear deflection model keeps
  (benchmarks/coupled_surrogates.py).

The linearised model: with phi = theta + delta in the coupled model and tau(theta, omega,
alpha) = M(theta) alpha + c(theta, omega) the rigid inverse dynamics
(:func:`~flexarm_planner.physics.dynamics.inverse_dynamics`), to first order in delta:

    M(theta) delta'' + G_omega delta' + (K + G_theta) delta = -tau(theta, theta', theta'')

with G_theta = d tau / d theta and G_omega = d tau / d omega along the commanded motion
(forward differences, as :func:`~flexarm_planner.physics.kernels.gauss_newton_kernel` takes
them).  ``terms`` picks how much of it is kept:

* ``"paper"``: the diagonal of M, no G: the paper's decoupled model (eq. 28), here integrated
  by RK4 instead of its fast stepper (a check of this function against
  :func:`~flexarm_planner.physics.vibration.objective_batch`);
* ``"mass"``: the whole mass matrix, no G (the inertial coupling between the links);
* ``"full"``: all of it (the velocity- and configuration-dependent coupling as well).

Its J is the coupled objective's (eq. 43-45, 53 with M_ii of the commanded configuration, as
:func:`~flexarm_planner.physics.coupled.coupled_objective_batch`).

No ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.integrate import solve_ivp

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import (bias_forces, damping_coefficients,
                                              inverse_dynamics, mass_matrix)
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.physics.vibration import VibrationResponse, n_steps

__all__ = ["reference_response", "exact_objective", "theorem2_response", "simulate_reference",
           "coupled_energy", "LINEAR_TERMS", "linearized_objective"]

#: the choices of :func:`linearized_objective`'s ``terms``
LINEAR_TERMS = ("paper", "mass", "full")

_EPS = 1e-6  # forward-difference step of G_theta, G_omega (rad, rad/s)


# ---------------------------------------------------------------------------- the paper's model

def reference_response(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-3,
                       rtol: float = 1e-11, atol: float = 1e-13) -> VibrationResponse:
    """High-accuracy integration (scipy DOP853, dense output sampled every dt) of the
    paper's model, with the integral of V integrated as an extra state so J does not
    depend on the sampling."""
    n = trajectory.n_joints
    k = arm.stiffness
    t0, tf = trajectory.knot_times[0], trajectory.knot_times[-1]

    def rhs(t, y):
        th, om, al = trajectory.at_time(t)
        mdiag = np.diagonal(mass_matrix(arm, th))
        tau = inverse_dynamics(arm, th, om, al)
        d, v = y[:n], y[n:2 * n]
        dd = (-tau - k * d) / mdiag
        V = 0.5 * np.sum(k * d**2) + 0.5 * np.sum(mdiag * v**2)
        return np.concatenate([v, dd, [V]])

    steps = n_steps(tf - t0, dt)
    t_eval = t0 + (tf - t0) * np.arange(steps + 1) / steps
    sol = solve_ivp(rhs, (t0, tf), np.zeros(2 * n + 1), method="DOP853", rtol=rtol, atol=atol,
                    t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    th, om, _ = trajectory.at_time(sol.t)
    resp = VibrationResponse.from_states("reference", arm, sol.t, th, om, sol.y[:n].T,
                                         sol.y[n:2 * n].T, t_end=tf)
    # the exact integral, for J without quadrature error
    return dataclasses.replace(resp, integral_V=float(sol.y[-1, -1]))


def exact_objective(resp: VibrationResponse) -> float:
    """J of a :func:`reference_response` using the integrated (not sampled) integral of V."""
    if resp.integral_V is None:
        raise ValueError("exact_objective needs a response with an integrated V "
                         "(reference_response)")
    return float(resp.V_end + resp.integral_V / (resp.t_end - resp.t[0]))


def _particular(p: np.ndarray, r: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Particular solution of mass y'' + k y = p for degree-5 p (eq. 29-30).

    p: (..., 6) coefficients in local time; r = mass / k.  y = (p - r p'' + r^2 p'''') / k."""
    d2 = np.zeros_like(p)
    d2[..., :4] = p[..., 2:] * np.array([2.0, 6.0, 12.0, 20.0])
    d4 = np.zeros_like(p)
    d4[..., :2] = d2[..., 2:4] * np.array([2.0, 6.0])
    return (p - r[..., None] * d2 + (r**2)[..., None] * d4) / k[..., None]


def _poly_val(c: np.ndarray, x: float) -> np.ndarray:
    return np.polynomial.polynomial.polyval(x, np.moveaxis(c, -1, 0))


def _poly_der(c: np.ndarray) -> np.ndarray:
    return c[..., 1:] * np.arange(1, c.shape[-1])


def theorem2_response(arm: ArmParameters, trajectory: Trajectory,
                      dt: float = 1e-3) -> VibrationResponse:
    """The paper's piecewise analytic solution (Theorem 2, eq. 29-42).

    On each of the m = duration/dt steps: f_is = M_ii frozen at the step start,
    the forcing -tau_i replaced by the degree-5 polynomial interpolating it at 6
    Chebyshev-Lobatto points of the step, and the closed-form solution
    delta = C1 cos(sqrt(A) s) + C2 sin(sqrt(A) s) + particular, A = k_i / f_is,
    with delta and delta' carried across steps."""
    duration = trajectory.duration
    steps = n_steps(duration, dt)
    h = duration / steps
    n = trajectory.n_joints
    k = arm.stiffness
    t_nodes = trajectory.knot_times[0] + h * np.arange(steps + 1)
    # Interpolation nodes inside each step, local time x in [0, h].
    x = 0.5 * h * (1.0 - np.cos(np.pi * np.arange(6) / 5))
    t_fit = t_nodes[:-1, None] + x[None, :]                      # (steps, 6)
    th, om, al = trajectory.at_time(t_fit)
    forcing = -inverse_dynamics(arm, th, om, al)                  # (steps, 6, n)
    V6 = np.vander(x, 6, increasing=True)                         # (6, 6)
    poly = np.linalg.solve(V6, forcing.reshape(steps, 6, n).transpose(1, 0, 2).reshape(6, -1))
    poly = poly.reshape(6, steps, n).transpose(1, 2, 0)           # (steps, n, 6)
    th_nodes, om_nodes, _ = trajectory.at_time(t_nodes)
    mass = np.diagonal(mass_matrix(arm, th_nodes[:-1]), axis1=-2, axis2=-1)  # (steps, n) frozen
    yp = _particular(poly, mass / k, np.broadcast_to(k, mass.shape))
    yp0, yph = _poly_val(yp, 0.0), _poly_val(yp, h)
    dyp = _poly_der(yp)
    dyp0, dyph = _poly_val(dyp, 0.0), _poly_val(dyp, h)
    w = np.sqrt(k / mass)
    c, s = np.cos(w * h), np.sin(w * h)
    d = np.zeros((steps + 1, n))
    v = np.zeros((steps + 1, n))
    for i in range(steps):
        C1 = d[i] - yp0[i]
        C2 = (v[i] - dyp0[i]) / w[i]
        d[i + 1] = C1 * c[i] + C2 * s[i] + yph[i]
        v[i + 1] = w[i] * (C2 * c[i] - C1 * s[i]) + dyph[i]
    return VibrationResponse.from_states("theorem2", arm, t_nodes, th_nodes, om_nodes, d, v,
                                         t_end=trajectory.knot_times[-1])


# ---------------------------------------------------------------------------- coupled model

def simulate_reference(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-3,
                       t_after: float = 0.0, rtol: float = 1e-11,
                       atol: float = 1e-12) -> VibrationResponse:
    """Adaptive DOP853 integration of the coupled model (reference for the RK4 stepper),
    sampled every ``dt`` s or a little less over the motion and over the ``t_after`` s of
    holding, the motion's end one of the samples."""
    n = trajectory.n_joints
    k = arm.stiffness
    damping = damping_coefficients(arm)
    t0 = trajectory.knot_times[0]
    tf = trajectory.knot_times[-1] + t_after

    def rhs(t, y):
        phi, phid = y[:n], y[n:]
        th, om, _ = trajectory.at_time(t)
        M = mass_matrix(arm, phi)
        c = bias_forces(arm, phi, phid)
        return np.concatenate([phid, np.linalg.solve(M, -c - k * (phi - th)
                                                     - damping * (phid - om))])

    th0, om0, _ = trajectory.at_time(0.0)
    # the motion and the hold sampled apart, so that the motion's end is a sample (J, V_end)
    t_end = trajectory.knot_times[-1]
    steps = n_steps(t_end - t0, dt)
    t_eval = t0 + (t_end - t0) * np.arange(steps + 1) / steps
    if t_after > 0.0:
        hold = n_steps(t_after, dt)
        t_eval = np.concatenate([t_eval, t_end + t_after * np.arange(1, hold + 1) / hold])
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


# ---------------------------------------------------------------------------- linearised model

def linearized_objective(arm: ArmParameters, trajectory: Trajectory, terms: str = "full",
                         dt: float = 2e-4) -> float:
    """J of the linear deflection model ``terms`` (one of :data:`LINEAR_TERMS`) for
    ``trajectory`` from delta = delta' = 0, RK4 with the step nearest ``dt`` s that divides its
    duration.  Raises ValueError for unknown ``terms``, a non-positive ``dt`` or a trajectory
    for another joint count."""
    if terms not in LINEAR_TERMS:
        raise ValueError(f"terms must be one of {', '.join(LINEAR_TERMS)}, got {terms!r}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    n = arm.n
    if trajectory.n_joints != n:
        raise ValueError(f"trajectory has {trajectory.n_joints} joints, the arm {n}")
    T = trajectory.duration
    steps = max(1, int(round(T / dt)))
    h = T / steps
    t = trajectory.knot_times[0] + np.linspace(0.0, T, 2 * steps + 1)  # every half step
    theta, omega, alpha = trajectory.at_time(t)
    M = mass_matrix(arm, theta)                                        # (S, n, n)
    tau = inverse_dynamics(arm, theta, omega, alpha)                   # (S, n)
    diagonal = M[:, np.arange(n), np.arange(n)]                        # (S, n)
    stiffness = np.diag(np.asarray(arm.stiffness, dtype=float))
    if terms == "paper":
        Minv = np.zeros_like(M)
        Minv[:, np.arange(n), np.arange(n)] = 1.0 / diagonal
    else:
        Minv = np.linalg.inv(M)
    Kx = np.broadcast_to(stiffness, M.shape).copy()
    Cx = np.zeros_like(M)
    if terms == "full":
        for j in range(n):
            e = np.zeros(n)
            e[j] = _EPS
            Kx[:, :, j] += (inverse_dynamics(arm, theta + e, omega, alpha) - tau) / _EPS
            Cx[:, :, j] = (inverse_dynamics(arm, theta, omega + e, alpha) - tau) / _EPS
    # delta'' = F - B delta - C delta'
    F = -np.einsum("sij,sj->si", Minv, tau)
    B = Minv @ Kx
    C = Minv @ Cx
    k = np.asarray(arm.stiffness, dtype=float)

    def accel(i, d, v):
        return F[i] - B[i] @ d - C[i] @ v

    d = np.zeros(n)
    v = np.zeros(n)
    V, integral = 0.0, 0.0
    for s in range(steps):
        i0, i1, i2 = 2 * s, 2 * s + 1, 2 * s + 2
        a1 = accel(i0, d, v)
        d2, v2 = d + 0.5 * h * v, v + 0.5 * h * a1
        a2 = accel(i1, d2, v2)
        d3, v3 = d + 0.5 * h * v2, v + 0.5 * h * a2
        a3 = accel(i1, d3, v3)
        d4, v4 = d + h * v3, v + h * a3
        a4 = accel(i2, d4, v4)
        d = d + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        V_new = float(np.sum(0.5 * k * d * d + 0.5 * diagonal[i2] * v * v))
        integral += 0.5 * h * (V + V_new)
        V = V_new
    return V + integral / T
