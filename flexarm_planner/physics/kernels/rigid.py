"""The rigid chain (paper eq. 15-27, see :mod:`flexarm_planner.physics.dynamics`): mass matrix
and inverse dynamics, joint and centroid positions, and the motor-limit peaks of trajectories."""
from __future__ import annotations

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.quintic import segment_state


@njit(cache=True, nogil=True)
def rigid_kernel(theta, omega, alpha, arm, M, tau, work):
    """One configuration of the rigid chain (see :mod:`flexarm_planner.physics.dynamics` for the
    equations): writes the mass matrix M (n, n) and the inverse dynamics tau = M(theta) alpha +
    c(theta, omega) (n,), N m.  With alpha = 0, tau is the velocity-product term c.  ``work``
    is (6, n) scratch (callers in hot loops allocate it once)."""
    rigid_arrays(theta, omega, alpha, arm.l, arm.m, arm.lg, M, tau, work)


@njit(cache=True, nogil=True)
def rigid_arrays(theta, omega, alpha, l, m, lg, M, tau, work):
    """:func:`rigid_kernel` on the three arrays of the arm it reads (l, m, lg).  The per-step
    loops of the other modules unpack ArmArrays once and call this: every read of a field of
    the tuple inside a loop costs a reference count increment and decrement, which slowed the
    planner's scoring markedly (benchmarks/plan_profile.py times the scoring call)."""
    n = theta.shape[0]
    ox = work[0]  # joint origins O_i
    oy = work[1]
    rx = work[2]  # centroids r_i
    ry = work[3]
    ax = work[4]  # centroid accelerations r_i''
    ay = work[5]
    a = 0.0
    ad = 0.0
    add = 0.0
    px = 0.0
    py = 0.0
    pax = 0.0  # acceleration of the current joint origin
    pay = 0.0
    for i in range(n):
        a += theta[i]
        ad += omega[i]
        add += alpha[i]
        c = np.cos(a)
        s = np.sin(a)
        ox[i] = px
        oy[i] = py
        rx[i] = px + lg[i] * c
        ry[i] = py + lg[i] * s
        # d2/dt2 of L e(a) = L (a'' e_perp - a'^2 e), e_perp = (-s, c)
        gx = -add * s - ad * ad * c
        gy = add * c - ad * ad * s
        ax[i] = pax + lg[i] * gx
        ay[i] = pay + lg[i] * gy
        px += l[i] * c
        py += l[i] * s
        pax += l[i] * gx
        pay += l[i] * gy
    for i in range(n):
        t = 0.0
        for j in range(i, n):
            t += m[j] * ((rx[j] - ox[i]) * ay[j] - (ry[j] - oy[i]) * ax[j])
        tau[i] = t
        for j in range(i, n):
            s2 = 0.0
            for k in range(j, n):  # k >= max(i, j) = j
                s2 += m[k] * ((rx[k] - ox[i]) * (rx[k] - ox[j]) + (ry[k] - oy[i]) * (ry[k] - oy[j]))
            M[i, j] = s2
            M[j, i] = s2


@njit(cache=True, nogil=True)
def mass_diagonal(theta, l, m, lg, out, work):
    """The diagonal M_ii (n,) of :func:`rigid_arrays`' mass matrix at theta into out, bit for
    bit as it computes them, for O(n^2) of its O(n^3): the coupled model's J needs no more of
    the commanded configuration's matrix (eq. 45).  ``work`` is (6, n) scratch (rows 0-3 used)."""
    n = theta.shape[0]
    ox = work[0]
    oy = work[1]
    rx = work[2]
    ry = work[3]
    a = 0.0
    px = 0.0
    py = 0.0
    for i in range(n):
        a += theta[i]
        c = np.cos(a)
        s = np.sin(a)
        ox[i] = px
        oy[i] = py
        rx[i] = px + lg[i] * c
        ry[i] = py + lg[i] * s
        px += l[i] * c
        py += l[i] * s
    for i in range(n):
        s2 = 0.0
        for k in range(i, n):
            s2 += m[k] * ((rx[k] - ox[i]) * (rx[k] - ox[i]) + (ry[k] - oy[i]) * (ry[k] - oy[i]))
        out[i] = s2


@njit(cache=True, nogil=True)
def rigid_batch_kernel(theta, omega, alpha, arm, M, tau):
    """:func:`rigid_kernel` for B configurations: theta, omega, alpha, tau (B, n), M (B, n, n)."""
    work = np.empty((6, theta.shape[1]))
    for b in range(theta.shape[0]):
        rigid_kernel(theta[b], omega[b], alpha[b], arm, M[b], tau[b], work)


@njit(cache=True, nogil=True)
def joint_positions_kernel(theta, arm, joints, centroids):
    """Joint origins O_1..O_n and the tip into joints (n+1, 2), the link centroids into
    centroids (n, 2), m, for the relative joint angles theta (n,)."""
    l, lg = arm.l, arm.lg
    n = theta.shape[0]
    a = 0.0
    px = 0.0
    py = 0.0
    for i in range(n):
        a += theta[i]
        c = np.cos(a)
        s = np.sin(a)
        joints[i, 0] = px
        joints[i, 1] = py
        centroids[i, 0] = px + lg[i] * c
        centroids[i, 1] = py + lg[i] * s
        px += l[i] * c
        py += l[i] * s
    joints[n, 0] = px
    joints[n, 1] = py


@njit(cache=True, nogil=True)
def positions_batch_kernel(theta, arm, joints, centroids):
    """:func:`joint_positions_kernel` for B configurations: theta (B, n), joints
    (B, n+1, 2), centroids (B, n, 2)."""
    for b in range(theta.shape[0]):
        joint_positions_kernel(theta[b], arm, joints[b], centroids[b])


@njit(cache=True, nogil=True)
def motion_peaks_kernel(knot_times, coeffs, samples, arm, peaks, peak_times):
    """Motor-limit check (:mod:`flexarm_planner.physics.limits`): peaks[b, q, j] (B, 3, n) = max
    |quantity q of joint j| of trajectory b (coeffs (B, K, n, 6) over knot_times (K+1,)) at
    ``samples`` equally spaced local times of every segment, both ends included; q = velocity
    (rad/s), acceleration (rad/s^2), rigid inverse-dynamics torque (:func:`rigid_kernel`, N m);
    peak_times (B, 3, n) the time from the first knot of each peak, s."""
    B, K, n = coeffs.shape[0], coeffs.shape[1], coeffs.shape[2]
    theta = np.empty(n)
    omega = np.empty(n)
    alpha = np.empty(n)
    tau = np.empty(n)
    M = np.empty((n, n))
    work = np.empty((6, n))
    for b in range(B):
        for q in range(3):
            for j in range(n):
                peaks[b, q, j] = 0.0
                peak_times[b, q, j] = 0.0
        for k in range(K):
            h = knot_times[k + 1] - knot_times[k]
            for s in range(samples):
                t = h * s / (samples - 1)
                for j in range(n):
                    theta[j], omega[j], alpha[j] = segment_state(coeffs[b, k, j], t)
                rigid_kernel(theta, omega, alpha, arm, M, tau, work)
                when = knot_times[k] - knot_times[0] + t
                for j in range(n):
                    for q in range(3):
                        v = abs(omega[j]) if q == 0 else (abs(alpha[j]) if q == 1 else abs(tau[j]))
                        if v > peaks[b, q, j]:
                            peaks[b, q, j] = v
                            peak_times[b, q, j] = when
