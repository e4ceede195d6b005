"""The paper's vibration model (Theorem 1, J of eq. 53): the exact step per joint, J of
batches of trajectories, the recorded response, and the online planner's scoring call."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.quintic import (excursion_kernel, quintic_kernel,
                                                     trajectory_state)
from flexarm_planner.physics.kernels.rigid import rigid_arrays


@njit(cache=True, nogil=True, inline="always")
def exact_step(d, v, mass, k, f0, f1, h):
    """Exact solution over one step h of mass d'' + k d = -f with f linear from f0 to f1:
    (d, d') at the end from (d, v) at the start."""
    w = math.sqrt(k / mass)
    slope = (f1 - f0) / h
    u0 = d + f0 / k
    du0 = v + slope / k
    c = math.cos(w * h)
    s = math.sin(w * h)
    d_new = u0 * c + du0 / w * s - f1 / k
    v_new = -u0 * w * s + du0 * c - slope / k
    return d_new, v_new


@njit(cache=True, nogil=True)
def _paper_start(M, tau, Mprev, fprev, d, v):
    """The rest deflection (delta = delta' = 0) and the mass and forcing of the first step."""
    for i in range(d.shape[0]):
        d[i] = 0.0
        v[i] = 0.0
        Mprev[i] = M[i, i]
        fprev[i] = tau[i]


@njit(cache=True, nogil=True, inline="always")
def _joint_step(h, k, mass_end, f_end, mass_start, f_start, d, v):
    """One joint's step h of the paper's model (Theorem 1) from (d, v), given its M_ii and
    tau_i at the step's start and end: the mass frozen at the mean of the two (second order in
    h), the forcing linear over the step.  Returns (d, v) at the step's end and the joint's
    term of V there (eq. 43-45)."""
    mass = 0.5 * (mass_start + mass_end)  # midpoint freeze: second order in h
    dn, vn = exact_step(d, v, mass, k, f_start, f_end, h)
    return dn, vn, 0.5 * k * dn * dn + 0.5 * mass_end * vn * vn


@njit(cache=True, nogil=True)
def _paper_step(h, k, M, tau, Mprev, fprev, d, v):
    """One step h of the paper's model (Theorem 1) per joint, (d, v) in place, given the mass
    matrix M and torque tau at the step's end and Mprev, fprev at its start (then updated)
    (:func:`_joint_step`).  Returns V at the step's end (eq. 43-45)."""
    Vnew = 0.0
    for i in range(d.shape[0]):
        dn, vn, Vi = _joint_step(h, k[i], M[i, i], tau[i], Mprev[i], fprev[i], d[i], v[i])
        d[i] = dn
        v[i] = vn
        Mprev[i] = M[i, i]
        fprev[i] = tau[i]
        Vnew += Vi
    return Vnew


@njit(cache=True, nogil=True)
def paper_objective_kernel(knot_times, coeffs, t0, h, steps, arm, J):
    """J (eq. 53) of the paper's model into J (B,) for the B trajectories coeffs (B, K, n, 6)
    over ``steps`` steps of h from t0 (trapezoid rule on V)."""
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    B = coeffs.shape[0]
    n = coeffs.shape[2]
    pos = np.empty(n)
    vel = np.empty(n)
    acc = np.empty(n)
    M = np.empty((n, n))
    tau = np.empty(n)
    Mprev = np.empty(n)
    fprev = np.empty(n)
    d = np.empty(n)
    v = np.empty(n)
    work = np.empty((6, n))
    T = steps * h
    for b in range(B):
        trajectory_state(knot_times, coeffs[b], t0, pos, vel, acc)
        rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
        _paper_start(M, tau, Mprev, fprev, d, v)
        V = 0.0
        integral = 0.0
        for s in range(steps):
            # the per-step helpers are separate compiled calls, not inlined: numba's
            # inline="always" made this loop slower (benchmarks/bench_physics.py, item 1)
            trajectory_state(knot_times, coeffs[b], t0 + (s + 1) * h, pos, vel, acc)
            rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
            Vnew = _paper_step(h, k, M, tau, Mprev, fprev, d, v)
            integral += 0.5 * h * (V + Vnew)
            V = Vnew
        J[b] = V + integral / T


@njit(cache=True, nogil=True)
def paper_objective_stiffness_kernel(knot_times, coeffs, t0, h, steps, arm, k_arms, J):
    """:func:`paper_objective_kernel`'s J, bit for bit, into J (F, B) for the B trajectories
    coeffs (B, K, n, 6) on F arms that are ``arm`` with other spring stiffnesses, k_arms (F, n)
    N m/rad (a robustness band's arms at one payload).  The commanded state, mass matrix and
    torques of a step do not depend on the springs: they are computed once for all F arms."""
    l, m, lg = arm.l, arm.m, arm.lg
    B = coeffs.shape[0]
    n = coeffs.shape[2]
    F = k_arms.shape[0]
    pos = np.empty(n)
    vel = np.empty(n)
    acc = np.empty(n)
    M = np.empty((n, n))
    tau = np.empty(n)
    Mprev = np.empty(n)
    fprev = np.empty(n)
    d = np.empty((F, n))
    v = np.empty((F, n))
    V = np.empty(F)
    integral = np.empty(F)
    work = np.empty((6, n))
    T = steps * h
    for b in range(B):
        cb = coeffs[b]
        trajectory_state(knot_times, cb, t0, pos, vel, acc)
        rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
        for i in range(n):
            Mprev[i] = M[i, i]
            fprev[i] = tau[i]
        for f in range(F):
            V[f] = 0.0
            integral[f] = 0.0
            for i in range(n):
                d[f, i] = 0.0
                v[f, i] = 0.0
        for s in range(steps):
            trajectory_state(knot_times, cb, t0 + (s + 1) * h, pos, vel, acc)
            rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
            for f in range(F):
                Vnew = 0.0
                for i in range(n):
                    dn, vn, Vi = _joint_step(h, k_arms[f, i], M[i, i], tau[i], Mprev[i],
                                             fprev[i], d[f, i], v[f, i])
                    d[f, i] = dn
                    v[f, i] = vn
                    Vnew += Vi
                integral[f] += 0.5 * h * (V[f] + Vnew)
                V[f] = Vnew
            for i in range(n):
                Mprev[i] = M[i, i]
                fprev[i] = tau[i]
        for f in range(F):
            J[f, b] = V[f] + integral[f] / T


@njit(cache=True, nogil=True)
def paper_record_kernel(knot_times, coeffs, t0, h, steps, arm, hist_t, hist_theta, hist_omega,
                        hist_d, hist_v):
    """The paper's model along one trajectory coeffs (K, n, 6) for ``steps`` steps of h from
    t0, recording every step: hist_t (S+1,), commanded theta and omega, deflection delta and
    its rate, each (S+1, n), S = steps."""
    n = coeffs.shape[1]
    pos, vel, acc = np.empty(n), np.empty(n), np.empty(n)
    M = np.empty((n, n))
    tau, Mprev, fprev, d, v = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    work = np.empty((6, n))
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    trajectory_state(knot_times, coeffs, t0, pos, vel, acc)
    rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
    _paper_start(M, tau, Mprev, fprev, d, v)
    hist_t[0] = t0
    for i in range(n):
        hist_theta[0, i] = pos[i]
        hist_omega[0, i] = vel[i]
        hist_d[0, i] = 0.0
        hist_v[0, i] = 0.0
    for s in range(steps):
        t = t0 + (s + 1) * h
        trajectory_state(knot_times, coeffs, t, pos, vel, acc)
        rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
        _paper_step(h, k, M, tau, Mprev, fprev, d, v)
        hist_t[s + 1] = t
        for i in range(n):
            hist_theta[s + 1, i] = pos[i]
            hist_omega[s + 1, i] = vel[i]
            hist_d[s + 1, i] = d[i]
            hist_v[s + 1, i] = v[i]


@njit(cache=True, nogil=True)
def score_kernel(start, goal, x0, via_sets, times, h, steps, tau, arm, out):
    """The online planner's scoring in one call, into ``out``
    (:class:`~flexarm_planner.physics.kernel_types.ScoreBuffers`): J (C+1,) (eq. 53, paper's
    model, ``steps`` steps of h) of X0 (entry 0) and of the C via-point sets via_sets (C, N, n,
    3) between start and goal (n, 3); the joint-limit excursion (C+1,) of each at the local
    times tau; and their knots (C+1, N+2, n, 3) and quintic coefficients (C+1, N+1, n, 6; eq.
    49-50) over the knot times ``times`` (N+2,).  (Any via-point set can stand in entry 0's
    place: the refinement scores its C+1 steps without QC.)"""
    J, excursion, knots, coeffs = out.J, out.excursion, out.knots, out.coeffs
    C, N = via_sets.shape[0], x0.shape[0]
    for b in range(C + 1):
        knots[b, 0] = start
        knots[b, N + 1] = goal
        for v in range(N):
            knots[b, v + 1] = x0[v] if b == 0 else via_sets[b - 1, v]
    seg = np.empty(N + 1)
    for s in range(N + 1):
        seg[s] = times[s + 1] - times[s]  # np.diff(times), as Trajectory computes it
    quintic_kernel(seg, knots, coeffs)
    paper_objective_kernel(times, coeffs, times[0], h, steps, arm, J)
    excursion_kernel(coeffs, tau, arm, excursion)
