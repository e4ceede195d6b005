"""The coupled model phi'' = M(phi)^-1 (-c(phi, phi') - K (phi - theta)): classical RK4 (the
simulator's stepper, with and without spring damping, recorded or not) and its J."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.linalg import cholesky_solve
from flexarm_planner.physics.kernels.quintic import trajectory_state
from flexarm_planner.physics.kernels.rigid import mass_diagonal, rigid_arrays


class Rk4Scratch(NamedTuple):
    """The scratch of the coupled model's RK4 steps for n joints (:func:`rk4_scratch`)."""

    #: the mass matrix M(phi) (n, n), factorised in place
    M: np.ndarray
    #: the velocity-product term c(phi, phi') (n,)
    c: np.ndarray
    #: (n,) all zero: the acceleration for which the rigid dynamics give c
    zeros: np.ndarray
    #: the rigid dynamics' scratch (6, n)
    work: np.ndarray
    #: the commanded state at a stage's time (n,); after a step, at its end
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    #: the stages' rates of phi' and phi (4, n)
    kv: np.ndarray
    kp: np.ndarray
    #: a stage's state (phi, phi') (n,)
    yp: np.ndarray
    yv: np.ndarray
    #: a stage's phi'' (n,), before it is copied into kv
    x: np.ndarray


@njit(cache=True, nogil=True, inline="always")
def rk4_scratch(n):
    """A :class:`Rk4Scratch` for n joints."""
    return Rk4Scratch(np.empty((n, n)), np.empty(n), np.zeros(n), np.empty((6, n)), np.empty(n),
                      np.empty(n), np.empty(n), np.empty((4, n)), np.empty((4, n)), np.empty(n),
                      np.empty(n), np.empty(n))


# The RK4 step is inlined into each loop, reads the arm's and the scratch's fields once a
# step, and writes a stage's rate through x, not through a row view of kv: making views,
# reading the fields once a stage (an inlined helper for the rate) and calling a compiled
# function with the arrays each step (a reference count increment and decrement per array)
# were a large share of the coupled check's time (benchmarks/bench_physics.py, part 4;
# docs/physics.md).

@njit(cache=True, nogil=True, inline="always")
def _rk4_stages(knot_times, coeffs, t, h, phi, phid, arm, s):
    # one classical RK4 step of the coupled model from t to t + h, (phi, phid) in place along
    # knot_times, coeffs; s: the Rk4Scratch, whose pos, vel, acc are the commanded state at t
    # on entry (a loop of steps has it from the step before), at t + h on return.  Each
    # stage's rate: phi'' = M(phi)^-1 (-c(phi, phi') - K (phi - theta)) at the stage's state
    # (written out here, not a helper: see above)
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    M, c, zeros, work = s.M, s.c, s.zeros, s.work
    pos, vel, acc, kv, kp, yp, yv, x = s.pos, s.vel, s.acc, s.kv, s.kp, s.yp, s.yv, s.x
    n = phi.shape[0]
    for stage in range(4):
        if stage == 0:
            for i in range(n):
                yp[i] = phi[i]
                yv[i] = phid[i]
        else:
            if stage == 1:
                trajectory_state(knot_times, coeffs, t + 0.5 * h, pos, vel, acc)
            elif stage == 3:
                trajectory_state(knot_times, coeffs, t + h, pos, vel, acc)
            a = 0.5 * h if stage < 3 else h
            for i in range(n):
                yp[i] = phi[i] + a * kp[stage - 1, i]
                yv[i] = phid[i] + a * kv[stage - 1, i]
        rigid_arrays(yp, yv, zeros, l, m, lg, M, c, work)
        for i in range(n):
            x[i] = -c[i] - k[i] * (yp[i] - pos[i])
        cholesky_solve(M, x)
        for i in range(n):
            kp[stage, i] = yv[i]
            kv[stage, i] = x[i]
    for i in range(n):
        phi[i] += h / 6.0 * (kp[0, i] + 2.0 * kp[1, i] + 2.0 * kp[2, i] + kp[3, i])
        phid[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])


@njit(cache=True, nogil=True)
def rk4_advance(knot_times, coeffs, t0, h, steps, phi, phid, arm):
    """Advance (phi, phid) (n,) in place by ``steps`` RK4 steps of h from t0 along
    knot_times (K+1,), coeffs (K, n, 6); records nothing (the real-time simulator)."""
    s = rk4_scratch(phi.shape[0])
    pos, vel, acc = s.pos, s.vel, s.acc
    for i in range(steps):
        t = t0 + i * h
        trajectory_state(knot_times, coeffs, t, pos, vel, acc)
        _rk4_stages(knot_times, coeffs, t, h, phi, phid, arm, s)


@njit(cache=True, nogil=True)
def rk4_record(knot_times, coeffs, t0, h, steps, phi, phid, arm, out, record_every):
    """:func:`rk4_advance`, writing the state at t0 and every ``record_every`` (>= 1) steps
    into ``out`` (:class:`~flexarm_planner.physics.kernel_types.CoupledHistory`): times t (R,),
    commanded theta and omega, actual phi and phi' (R, n), at most R rows.  Returns the number
    of rows written."""
    n = phi.shape[0]
    sc = rk4_scratch(n)
    pos, vel, acc = sc.pos, sc.vel, sc.acc
    out_t, out_theta, out_omega, out_phi, out_phid = out.t, out.theta, out.omega, out.phi, \
        out.phid
    rows = out_t.shape[0]
    r = 0
    if rows > 0:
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
        trajectory_state(knot_times, coeffs, t, pos, vel, acc)
        _rk4_stages(knot_times, coeffs, t, h, phi, phid, arm, sc)
        if (s + 1) % record_every == 0 and r < rows:
            out_t[r] = t + h
            for i in range(n):
                out_theta[r, i] = pos[i]
                out_omega[r, i] = vel[i]
                out_phi[r, i] = phi[i]
                out_phid[r, i] = phid[i]
            r += 1
    return r


@njit(cache=True, nogil=True)
def _damped_acceleration(phi, phid, theta, omega, arm, damping, scratch, out):
    # phi'' = M^-1 (-c - K (phi - theta) - C (phi' - theta')), C = diag(damping): the coupled
    # model with structural damping of each spring (the simulator's true arm only)
    M, c, zeros, work = scratch.M, scratch.c, scratch.zeros, scratch.work
    rigid_arrays(phi, phid, zeros, arm.l, arm.m, arm.lg, M, c, work)
    k = arm.k
    for i in range(phi.shape[0]):
        out[i] = -c[i] - k[i] * (phi[i] - theta[i]) - damping[i] * (phid[i] - omega[i])
    cholesky_solve(M, out)


@njit(cache=True, nogil=True)
def _damped_rk4_step(knot_times, coeffs, t, h, phi, phid, arm, damping, scratch):
    # _rk4_stages' classical RK4 on _damped_acceleration; scratch: an Rk4Scratch
    pos, vel, acc, kv, kp, yp, yv = (scratch.pos, scratch.vel, scratch.acc, scratch.kv,
                                     scratch.kp, scratch.yp, scratch.yv)
    n = phi.shape[0]
    trajectory_state(knot_times, coeffs, t, pos, vel, acc)
    for i in range(n):
        kp[0, i] = phid[i]
    _damped_acceleration(phi, phid, pos, vel, arm, damping, scratch, kv[0])
    trajectory_state(knot_times, coeffs, t + 0.5 * h, pos, vel, acc)
    for stage in range(1, 4):
        a = 0.5 * h if stage < 3 else h
        if stage == 3:
            trajectory_state(knot_times, coeffs, t + h, pos, vel, acc)
        for i in range(n):
            yp[i] = phi[i] + a * kp[stage - 1, i]
            yv[i] = phid[i] + a * kv[stage - 1, i]
            kp[stage, i] = yv[i]
        _damped_acceleration(yp, yv, pos, vel, arm, damping, scratch, kv[stage])
    for i in range(n):
        phi[i] += h / 6.0 * (kp[0, i] + 2.0 * kp[1, i] + 2.0 * kp[2, i] + kp[3, i])
        phid[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])


@njit(cache=True, nogil=True)
def damped_rk4_advance(knot_times, coeffs, t0, h, steps, phi, phid, arm, damping):
    """:func:`rk4_advance` of the coupled model with a damping torque
    -c_i (phi_i' - theta_i') on each spring, damping (n,) N m s/rad (ArmParameters.
    dynamics.damping_coefficients); damping 0 gives rk4_advance's states bit for bit."""
    scratch = rk4_scratch(phi.shape[0])
    for s in range(steps):
        _damped_rk4_step(knot_times, coeffs, t0 + s * h, h, phi, phid, arm, damping, scratch)


@njit(cache=True, nogil=True)
def coupled_objective_kernel(knot_times, coeffs, h, steps, arm, J):
    """J of the coupled model (the paper's V formula, eq. 43-45, and J, eq. 53, with M_ii of
    the commanded configuration) into J (B,) for the B trajectories coeffs (B, K, n, 6), RK4
    with step h for ``steps`` steps from delta = 0 at knot_times[0]."""
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    n = coeffs.shape[2]
    sc = rk4_scratch(n)
    work, pos, vel, acc = sc.work, sc.pos, sc.vel, sc.acc
    Mc = np.empty(n)
    phi = np.empty(n)
    phid = np.empty(n)
    t0 = knot_times[0]
    T = steps * h
    for b in range(coeffs.shape[0]):
        cb = coeffs[b]
        trajectory_state(knot_times, cb, t0, pos, vel, acc)
        for i in range(n):
            phi[i] = pos[i]
            phid[i] = vel[i]
        V = 0.0
        integral = 0.0
        for s in range(steps):
            # (pos, vel, acc: the commanded state at t0 + s h, from the step before)
            _rk4_stages(knot_times, cb, t0 + s * h, h, phi, phid, arm, sc)
            # V at t + h with M_ii of the commanded configuration (same formula as the paper's)
            mass_diagonal(pos, l, m, lg, Mc, work)
            Vnew = 0.0
            for i in range(n):
                d = phi[i] - pos[i]
                dv = phid[i] - vel[i]
                Vnew += 0.5 * k[i] * d * d + 0.5 * Mc[i] * dv * dv
            integral += 0.5 * h * (V + Vnew)
            V = Vnew
        J[b] = V + integral / T
