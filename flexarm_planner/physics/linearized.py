"""The coupled model linearised about the commanded motion (beyond the paper): how much of the
coupled model's vibration a linear deflection model keeps, term by term.

With phi = theta + delta in the coupled model M(phi) phi'' + c(phi, phi') = -K delta
(:mod:`.coupled`) and tau(theta, omega, alpha) = M(theta) alpha + c(theta, omega) the rigid
inverse dynamics (:func:`~flexarm_planner.physics.dynamics.inverse_dynamics`), to first order in
delta:

    M(theta) delta'' + G_omega delta' + (K + G_theta) delta = -tau(theta, theta', theta'')

with G_theta = d tau / d theta and G_omega = d tau / d omega along the commanded motion
(forward differences, as :func:`~flexarm_planner.physics.kernels.gauss_newton_kernel` takes
them).  ``terms`` picks how much of it is kept:

* ``"paper"``: the diagonal of M, no G: the paper's decoupled model (eq. 28), here integrated
  by RK4 instead of its fast stepper (a check of this module against
  :func:`~flexarm_planner.physics.vibration.objective_batch`);
* ``"mass"``: the whole mass matrix, no G (the inertial coupling between the links);
* ``"full"``: all of it (the velocity- and configuration-dependent coupling as well).

J is the coupled objective's (eq. 43-45, 53 with M_ii of the commanded configuration, as
:func:`~flexarm_planner.physics.coupled.coupled_objective_batch`).  Classical RK4 at ``dt``
over precomputed matrices: a reference for measurements (benchmarks/coupled_surrogates.py),
far too slow for a planner's inner loop.  No ROS imports.
"""
from __future__ import annotations

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import inverse_dynamics, mass_matrix
from flexarm_planner.physics.trajectory import Trajectory

__all__ = ["LINEAR_TERMS", "linearized_objective"]

#: the choices of ``terms``
LINEAR_TERMS = ("paper", "mass", "full")

_EPS = 1e-6  # forward-difference step of G_theta, G_omega (rad, rad/s)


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
