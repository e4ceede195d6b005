"""The compiled kernels of the physics and the planner's scoring, in one place.

Every loop that runs per time step, per swarm particle or per online request is here, compiled
with numba (``cache=True``: compiled once per machine, then loaded; ``nogil``: callable from
threads in parallel).  The numpy-facing API around them lives in :mod:`.trajectory`,
:mod:`.dynamics`, :mod:`.vibration` and :mod:`.coupled`; this module is public inside the
package, and its signatures are the contract:

* arrays are float64 and C-contiguous; outputs are written in place into arrays the caller
  allocates (the shapes are in each docstring); nothing is returned unless stated;
* the arm is one :class:`ArmArrays` (``ArmParameters.arrays()``), a NamedTuple that numba
  passes as one argument;
* shapes: n joints, K segments (K + 1 knots), B trajectories, S steps; quintic coefficients
  (..., K, n, 6) in local time tau = t - t_k, p(tau) = sum_j c_j tau^j (paper eq. 49-50);
  states (theta, omega, alpha) in rad, rad/s, rad/s^2; times in s.

No ROS imports; imports nothing of the project but :class:`ArmArrays`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexarm_planner.physics.arm import ArmArrays

__all__ = [
    "quintic_kernel", "segment_state", "trajectory_state", "sample_kernel", "x0_kernel",
    "excursion_kernel",
    "rigid_kernel", "rigid_batch_kernel", "joint_positions_kernel", "positions_batch_kernel",
    "exact_step", "paper_objective_kernel", "paper_record_kernel",
    "coupled_acceleration", "rk4_step", "rk4_advance", "rk4_record", "coupled_objective_kernel",
    "score_kernel", "motion_peaks_kernel", "nearest_rows_kernel",
]


# ---------------------------------------------------------------------------- quintics

@njit(cache=True, nogil=True)
def quintic_kernel(h, knots, out):
    """Quintics joining consecutive knots (eq. 49-50 solved in closed form).

    h (K,) segment durations; knots (B, K+1, n, 3); out (B, K, n, 6): out[b, k, j] are the
    coefficients of the quintic from knots[b, k, j] to knots[b, k + 1, j] over h[k]."""
    for b in range(knots.shape[0]):
        for k in range(h.shape[0]):
            hk = h[k]
            for j in range(knots.shape[2]):
                p0, v0, a0 = knots[b, k, j, 0], knots[b, k, j, 1], knots[b, k, j, 2]
                p1, v1, a1 = knots[b, k + 1, j, 0], knots[b, k + 1, j, 1], knots[b, k + 1, j, 2]
                dp = p1 - p0
                c = out[b, k, j]
                c[0] = p0
                c[1] = v0
                c[2] = 0.5 * a0
                c[3] = (20 * dp - (8 * v1 + 12 * v0) * hk - (3 * a0 - a1) * hk**2) / (2 * hk**3)
                c[4] = (-30 * dp + (14 * v1 + 16 * v0) * hk + (3 * a0 - 2 * a1) * hk**2) / (2 * hk**4)
                c[5] = (12 * dp - 6 * (v1 + v0) * hk - (a0 - a1) * hk**2) / (2 * hk**5)


@njit(cache=True, nogil=True, inline="always")
def segment_state(c, tau):
    """(position, velocity, acceleration) of one quintic c (6,) at local time tau."""
    p = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
    v = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
    a = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
    return p, v, a


@njit(cache=True, nogil=True)
def trajectory_state(knot_times, coeffs, t, pos, vel, acc):
    """Commanded state at time t of the piecewise quintic knot_times (K+1,), coeffs (K, n, 6),
    written into pos, vel, acc (n,).  Before the first knot the start state is held; after
    the last the final position at rest (the motion is over)."""
    K = coeffs.shape[0]
    n = coeffs.shape[1]
    if t <= knot_times[0]:
        for j in range(n):
            p, v, a = segment_state(coeffs[0, j], 0.0)
            pos[j] = p
            vel[j] = v
            acc[j] = a
        return
    if t >= knot_times[K]:
        h = knot_times[K] - knot_times[K - 1]
        for j in range(n):
            p, v, a = segment_state(coeffs[K - 1, j], h)
            pos[j] = p
            vel[j] = 0.0
            acc[j] = 0.0
        return
    # the segment s with knot_times[s] <= t < knot_times[s + 1], by bisection: O(log K) per
    # call, so a long trajectory (the simulator steps 10^4 times a second) costs no more per
    # step than a short one (a linear scan made a 200,000-knot trajectory ~10^5 times slower)
    lo = 0
    hi = K - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if t >= knot_times[mid]:
            lo = mid
        else:
            hi = mid - 1
    s = lo
    tau = t - knot_times[s]
    for j in range(n):
        p, v, a = segment_state(coeffs[s, j], tau)
        pos[j] = p
        vel[j] = v
        acc[j] = a


@njit(cache=True, nogil=True)
def sample_kernel(knot_times, coeffs, times, pos, vel, acc):
    """:func:`trajectory_state` at each of the times (S,): rows of pos, vel, acc (S, n)."""
    for i in range(times.shape[0]):
        trajectory_state(knot_times, coeffs, times[i], pos[i], vel[i], acc[i])


@njit(cache=True, nogil=True)
def x0_kernel(start, goal, duration, out):
    """X0 (eq. 51-52): the state of the quintic from start to goal (n, 3) over ``duration``
    at the N via-point times duration * (v + 1) / (N + 1), into out (N, n, 3)."""
    N, n = out.shape[0], out.shape[1]
    knots = np.empty((1, 2, n, 3))
    knots[0, 0] = start
    knots[0, 1] = goal
    h = np.empty(1)
    h[0] = duration
    c = np.empty((1, 1, n, 6))
    quintic_kernel(h, knots, c)
    for v in range(N):
        tau = duration * (v + 1) / (N + 1)  # via_point_times, in the same order of operations
        for j in range(n):
            p, vel, acc = segment_state(c[0, 0, j], tau)
            out[v, j, 0] = p
            out[v, j, 1] = vel
            out[v, j, 2] = acc


@njit(cache=True, nogil=True)
def excursion_kernel(coeffs, tau, arm, out):
    """Joint-limit check: out[b] (B,) = max(0, largest position excursion, rad, beyond
    [arm.lower, arm.upper] of trajectory b (coeffs (B, K, n, 6)) at the local times tau (S,)
    of every segment)."""
    lower, upper = arm.lower, arm.upper
    for b in range(coeffs.shape[0]):
        worst = 0.0
        for k in range(coeffs.shape[1]):
            for j in range(coeffs.shape[2]):
                c = coeffs[b, k, j]
                for t in tau:
                    p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))
                    worst = max(worst, p - upper[j], lower[j] - p)
        out[b] = worst


# ---------------------------------------------------------------------------- rigid dynamics

@njit(cache=True, nogil=True)
def rigid_kernel(theta, omega, alpha, arm, M, tau, work):
    """One configuration of the rigid chain (see :mod:`.dynamics` for the equations): writes
    the mass matrix M (n, n) and the inverse dynamics tau = M(theta) alpha + c(theta, omega)
    (n,), N m.  With alpha = 0, tau is the velocity-product term c.  ``work`` is (6, n)
    scratch (callers in hot loops allocate it once)."""
    _rigid(theta, omega, alpha, arm.l, arm.m, arm.lg, M, tau, work)


@njit(cache=True, nogil=True)
def _rigid(theta, omega, alpha, l, m, lg, M, tau, work):
    # rigid_kernel on the three arrays it reads.  The per-step loops below unpack ArmArrays
    # once and call this: every read of a field of the tuple inside a loop costs a reference
    # count increment and decrement, which doubled the time of the planner's scoring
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


# ---------------------------------------------------------------------------- paper's model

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


@njit(cache=True, nogil=True)
def _paper_step(h, k, M, tau, Mprev, fprev, d, v):
    """One step h of the paper's model (Theorem 1) per joint, (d, v) in place, given the mass
    matrix M and torque tau at the step's end and Mprev, fprev at its start (then updated):
    the mass frozen at the mean of the two (second order in h), the forcing linear over the
    step.  Returns V at the step's end (eq. 43-45)."""
    Vnew = 0.0
    for i in range(d.shape[0]):
        mass = 0.5 * (Mprev[i] + M[i, i])  # midpoint freeze: second order in h
        dn, vn = exact_step(d[i], v[i], mass, k[i], fprev[i], tau[i], h)
        d[i] = dn
        v[i] = vn
        Mprev[i] = M[i, i]
        fprev[i] = tau[i]
        Vnew += 0.5 * k[i] * dn * dn + 0.5 * M[i, i] * vn * vn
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
        _rigid(pos, vel, acc, l, m, lg, M, tau, work)
        _paper_start(M, tau, Mprev, fprev, d, v)
        V = 0.0
        integral = 0.0
        for s in range(steps):
            # the per-step helpers are separate compiled calls, not inlined: numba's
            # inline="always" made this loop twice as slow
            trajectory_state(knot_times, coeffs[b], t0 + (s + 1) * h, pos, vel, acc)
            _rigid(pos, vel, acc, l, m, lg, M, tau, work)
            Vnew = _paper_step(h, k, M, tau, Mprev, fprev, d, v)
            integral += 0.5 * h * (V + Vnew)
            V = Vnew
        J[b] = V + integral / T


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
    _rigid(pos, vel, acc, l, m, lg, M, tau, work)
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
        _rigid(pos, vel, acc, l, m, lg, M, tau, work)
        _paper_step(h, k, M, tau, Mprev, fprev, d, v)
        hist_t[s + 1] = t
        for i in range(n):
            hist_theta[s + 1, i] = pos[i]
            hist_omega[s + 1, i] = vel[i]
            hist_d[s + 1, i] = d[i]
            hist_v[s + 1, i] = v[i]


# ---------------------------------------------------------------------------- coupled model

@njit(cache=True, nogil=True)
def coupled_acceleration(phi, phid, theta, arm, M, c, zeros, work, out):
    """phi'' = M(phi)^-1 (-c(phi, phi') - K (phi - theta)) into out (n,), Cholesky solve (M is
    SPD).  Scratch: M (n, n), c (n,), work (6, n); zeros (n,) all zero."""
    _coupled_acceleration(phi, phid, theta, arm.l, arm.m, arm.lg, arm.k, M, c, zeros, work, out)


@njit(cache=True, nogil=True)
def _coupled_acceleration(phi, phid, theta, l, m, lg, k, M, c, zeros, work, out):
    # on the arrays: see _rigid
    n = phi.shape[0]
    _rigid(phi, phid, zeros, l, m, lg, M, c, work)
    for i in range(n):
        out[i] = -c[i] - k[i] * (phi[i] - theta[i])
    _cholesky_solve(M, out)


@njit(cache=True, nogil=True)
def _cholesky_solve(M, x):
    """Solve M z = x in place (z into x) for a symmetric positive definite M (n, n) by the
    in-place Cholesky factorisation M = L L^T (the lower triangle of M, the only part read, is
    overwritten with L).  Returns False when a pivot is not positive (M is not positive
    definite, and x is not a solution)."""
    n = x.shape[0]
    ok = True
    for j in range(n):
        s = M[j, j]
        for p in range(j):
            s -= M[j, p] * M[j, p]
        if not s > 0.0:
            ok = False
        M[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for p in range(j):
                s -= M[i, p] * M[j, p]
            M[i, j] = s / M[j, j]
    for i in range(n):
        s = x[i]
        for p in range(i):
            s -= M[i, p] * x[p]
        x[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, n):
            s -= M[p, i] * x[p]
        x[i] = s / M[i, i]
    return ok


@njit(cache=True, nogil=True)
def rk4_step(knot_times, coeffs, t, h, phi, phid, arm, M, c, zeros, work, pos, vel, acc, kv, kp,
             yp, yv):
    """One classical RK4 step of the coupled model from t to t + h, (phi, phid) (n,) in place,
    along the commanded trajectory knot_times (K+1,), coeffs (K, n, 6).

    Scratch: M (n, n), c, zeros, pos, vel, acc, yp, yv (n,), work (6, n), kv and kp (4, n).
    On return pos, vel, acc hold the commanded state at t + h."""
    _rk4_step(knot_times, coeffs, t, h, phi, phid, arm.l, arm.m, arm.lg, arm.k, M, c, zeros,
              work, pos, vel, acc, kv, kp, yp, yv)


@njit(cache=True, nogil=True)
def _rk4_step(knot_times, coeffs, t, h, phi, phid, l, m, lg, k, M, c, zeros, work, pos, vel, acc,
              kv, kp, yp, yv):
    # on the arrays: see _rigid
    n = phi.shape[0]
    trajectory_state(knot_times, coeffs, t, pos, vel, acc)
    for i in range(n):
        kp[0, i] = phid[i]
    _coupled_acceleration(phi, phid, pos, l, m, lg, k, M, c, zeros, work, kv[0])
    trajectory_state(knot_times, coeffs, t + 0.5 * h, pos, vel, acc)
    for stage in range(1, 4):
        a = 0.5 * h if stage < 3 else h
        if stage == 3:
            trajectory_state(knot_times, coeffs, t + h, pos, vel, acc)
        for i in range(n):
            yp[i] = phi[i] + a * kp[stage - 1, i]
            yv[i] = phid[i] + a * kv[stage - 1, i]
            kp[stage, i] = yv[i]
        _coupled_acceleration(yp, yv, pos, l, m, lg, k, M, c, zeros, work, kv[stage])
    for i in range(n):
        phi[i] += h / 6.0 * (kp[0, i] + 2.0 * kp[1, i] + 2.0 * kp[2, i] + kp[3, i])
        phid[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])


@njit(cache=True, nogil=True, inline="always")
def _rk4_scratch(n):
    return (np.empty((n, n)), np.empty(n), np.zeros(n), np.empty((6, n)), np.empty(n),
            np.empty(n), np.empty(n), np.empty((4, n)), np.empty((4, n)), np.empty(n),
            np.empty(n))


@njit(cache=True, nogil=True)
def rk4_advance(knot_times, coeffs, t0, h, steps, phi, phid, arm):
    """Advance (phi, phid) (n,) in place by ``steps`` RK4 steps of h from t0 along
    knot_times (K+1,), coeffs (K, n, 6); records nothing (the real-time simulator)."""
    M, c, zeros, work, pos, vel, acc, kv, kp, yp, yv = _rk4_scratch(phi.shape[0])
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    for s in range(steps):
        _rk4_step(knot_times, coeffs, t0 + s * h, h, phi, phid, l, m, lg, k, M, c, zeros, work,
                  pos, vel, acc, kv, kp, yp, yv)


@njit(cache=True, nogil=True)
def rk4_record(knot_times, coeffs, t0, h, steps, phi, phid, arm, out_t, out_theta, out_omega,
               out_phi, out_phid, record_every):
    """:func:`rk4_advance`, writing the state at t0 and every ``record_every`` (>= 1) steps:
    out_t (R,), commanded theta and omega, actual phi and phi' (R, n), at most R rows.
    Returns the number of rows written."""
    n = phi.shape[0]
    M, c, zeros, work, pos, vel, acc, kv, kp, yp, yv = _rk4_scratch(n)
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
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
        _rk4_step(knot_times, coeffs, t, h, phi, phid, l, m, lg, k, M, c, zeros, work, pos, vel,
                  acc, kv, kp, yp, yv)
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
    M, c, zeros, work = scratch[0], scratch[1], scratch[2], scratch[3]
    _rigid(phi, phid, zeros, arm.l, arm.m, arm.lg, M, c, work)
    k = arm.k
    for i in range(phi.shape[0]):
        out[i] = -c[i] - k[i] * (phi[i] - theta[i]) - damping[i] * (phid[i] - omega[i])
    _cholesky_solve(M, out)


@njit(cache=True, nogil=True)
def _damped_rk4_step(knot_times, coeffs, t, h, phi, phid, arm, damping, scratch):
    # _rk4_step's classical RK4 on _damped_acceleration; scratch is _rk4_scratch's tuple
    pos, vel, acc, kv, kp, yp, yv = scratch[4:]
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
    scratch = _rk4_scratch(phi.shape[0])
    for s in range(steps):
        _damped_rk4_step(knot_times, coeffs, t0 + s * h, h, phi, phid, arm, damping, scratch)


@njit(cache=True, nogil=True)
def coupled_objective_kernel(knot_times, coeffs, h, steps, arm, J):
    """J of the coupled model (the paper's V formula, eq. 43-45, and J, eq. 53, with M_ii of
    the commanded configuration) into J (B,) for the B trajectories coeffs (B, K, n, 6), RK4
    with step h for ``steps`` steps from delta = 0 at knot_times[0]."""
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    n = coeffs.shape[2]
    M, c, zeros, work, pos, vel, acc, kv, kp, yp, yv = _rk4_scratch(n)
    Mc = np.empty((n, n))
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
            _rk4_step(knot_times, cb, t0 + s * h, h, phi, phid, l, m, lg, k, M, c, zeros, work,
                      pos, vel, acc, kv, kp, yp, yv)
            # V at t + h with M_ii of the commanded configuration (same formula as the paper's)
            _rigid(pos, vel, acc, l, m, lg, Mc, c, work)
            Vnew = 0.0
            for i in range(n):
                d = phi[i] - pos[i]
                dv = phid[i] - vel[i]
                Vnew += 0.5 * k[i] * d * d + 0.5 * Mc[i, i] * dv * dv
            integral += 0.5 * h * (V + Vnew)
            V = Vnew
        J[b] = V + integral / T


# ---------------------------------------------------------------------------- planner scoring

@njit(cache=True, nogil=True)
def score_kernel(start, goal, x0, via_sets, times, h, steps, tau, arm, J, excursion, knots,
                 coeffs):
    """The online planner's scoring in one call: J (C+1,) (eq. 53, paper's model, ``steps``
    steps of h) of X0 (entry 0) and of the C via-point sets via_sets (C, N, n, 3) between start
    and goal (n, 3); the joint-limit excursion (C+1,) of each at the local times tau; and
    their knots (C+1, N+2, n, 3) and quintic coefficients (C+1, N+1, n, 6; eq. 49-50) over
    the knot times ``times`` (N+2,).  (Any via-point set can stand in entry 0's place: the
    refinement scores its C+1 steps without QC.)"""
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


# ---------------------------------------------------------------------------- motor limits

@njit(cache=True, nogil=True)
def motion_peaks_kernel(knot_times, coeffs, samples, arm, peaks, peak_times):
    """Motor-limit check (:mod:`.limits`): peaks[b, q, j] (B, 3, n) = max |quantity q of joint
    j| of trajectory b (coeffs (B, K, n, 6) over knot_times (K+1,)) at ``samples`` equally
    spaced local times of every segment, both ends included; q = velocity (rad/s),
    acceleration (rad/s^2), rigid inverse-dynamics torque (:func:`rigid_kernel`, N m);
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


# ---------------------------------------------------------------------------- online refinement

@njit(cache=True, nogil=True)
def gauss_newton_kernel(start, goal, via, duration, per_segment, arm, damping, stride, out):
    """One damped Gauss-Newton (Levenberg-Marquardt) step on J (eq. 53, paper's model) with
    respect to the via-points ``via`` (N, n, 3) between ``start`` and ``goal`` (n, 3) over
    ``duration`` s (knots equally spaced, as ``via_point_times``): writes the step into
    ``out`` (N, n, 3).

    The fast stepper (``per_segment`` steps per segment) is run with the tangents of the
    deflection and its rate with respect to all P = 3 N n via-point values: the forcing's
    tangent dtau = (dtau/dtheta) dtheta + (dtau/domega) domega + M dalpha, where a via-point
    value moves its joint's trajectory by a unit quintic on the two segments beside it and
    dtau/dtheta, dtau/domega are forward differences of the rigid dynamics; the mass is held
    at its seed values (the approximation of the step).  J is a weighted sum of squares of the
    deflections and rates (V, eq. 43-45, at the step points: trapezoid weights for the mean,
    plus V(tf)), so J(via + d) ~ sum w (r + G d)^2, minimised by (A + damping diag A) d = -b,
    A = sum w G^T G, b = sum w G^T r.  The mean's rows are taken every ``stride`` steps (weight
    times stride), V(tf) at the end exactly."""
    P = via.shape[0] * via.shape[1] * 3
    A = np.zeros((P, P))
    b = np.zeros(P)
    _paper_normal_equations(start, goal, via, duration, per_segment, arm, stride, A, b)
    _lm_solve(A, b, damping, out)


@njit(cache=True, nogil=True)
def _seed_quintics(start, goal, via, duration):
    """The seed trajectory's coefficients (1, K, n, 6) over K = N + 1 equal segments and the
    unit quintics of one segment (6, 1, 1, 6): a unit end value (rows 0-2) or start value
    (rows 3-5) of position, velocity or acceleration, everything else 0."""
    N, n = via.shape[0], via.shape[1]
    K = N + 1
    hs = duration / K  # segment length
    knots = np.empty((1, N + 2, n, 3))
    knots[0, 0] = start
    knots[0, N + 1] = goal
    for v in range(N):
        knots[0, v + 1] = via[v]
    seg = np.full(K, hs)
    coeffs = np.empty((1, K, n, 6))
    quintic_kernel(seg, knots, coeffs)
    unit = np.zeros((6, 2, 1, 3))
    for c in range(3):
        unit[c, 1, 0, c] = 1.0
        unit[3 + c, 0, 0, c] = 1.0
    ucoef = np.empty((6, 1, 1, 6))
    quintic_kernel(seg[:1], unit, ucoef)
    return coeffs, ucoef


@njit(cache=True, nogil=True)
def _forcing_tangent(Gth, Gom, M, sg, loc, ucoef, out):
    """out (n, P) = dtau/dp at local time ``loc`` of segment ``sg``: via-point value p =
    (v, j, c) moves joint j by the unit quintic ``ucoef`` on segments v (its end) and v + 1 (its
    start), so dtau = G_theta dtheta + G_omega domega + M dalpha."""
    n, P = out.shape[0], out.shape[1]
    for p in range(P):
        v = p // (3 * n)
        j = (p // 3) % n
        c = p % 3
        if sg == v:
            b0, b1, b2 = segment_state(ucoef[c, 0, 0], loc)
        elif sg == v + 1:
            b0, b1, b2 = segment_state(ucoef[3 + c, 0, 0], loc)
        else:
            b0 = b1 = b2 = 0.0
        for i in range(n):
            out[i, p] = Gth[i, j] * b0 + Gom[i, j] * b1 + M[i, j] * b2


@njit(cache=True, nogil=True)
def _paper_normal_equations(start, goal, via, duration, per_segment, arm, stride, A, b):
    """A (P, P, upper triangle) and b (P,) of :func:`gauss_newton_kernel`'s system, added."""
    N, n = via.shape[0], via.shape[1]
    P = N * n * 3
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    K = N + 1
    coeffs, ucoef = _seed_quintics(start, goal, via, duration)
    steps = per_segment * K
    h = duration / steps
    d = np.zeros(n)
    dv = np.zeros(n)
    Dd = np.zeros((n, P))
    Dv = np.zeros((n, P))
    M = np.empty((n, n))
    tau = np.empty(n)
    tp = np.empty(n)
    Mp = np.empty((n, n))
    work = np.empty((6, n))
    pos = np.empty(n)
    vel = np.empty(n)
    acc = np.empty(n)
    Gth = np.empty((n, n))
    Gom = np.empty((n, n))
    Dtau = np.empty((n, P))
    Dprev = np.empty((n, P))
    Mprev = np.empty(n)
    fprev = np.empty(n)
    gd = np.empty(P)
    eps = 1e-6
    for s in range(steps + 1):
        sg = min(s // per_segment, K - 1)
        loc = (s - sg * per_segment) * h
        for j in range(n):
            p_, v_, a_ = segment_state(coeffs[0, sg, j], loc)
            pos[j] = p_
            vel[j] = v_
            acc[j] = a_
        _rigid(pos, vel, acc, l, m, lg, M, tau, work)
        for j in range(n):
            pos[j] += eps
            _rigid(pos, vel, acc, l, m, lg, Mp, tp, work)
            pos[j] -= eps
            for i in range(n):
                Gth[i, j] = (tp[i] - tau[i]) / eps
            vel[j] += eps
            _rigid(pos, vel, acc, l, m, lg, Mp, tp, work)
            vel[j] -= eps
            for i in range(n):
                Gom[i, j] = (tp[i] - tau[i]) / eps
        _forcing_tangent(Gth, Gom, M, sg, loc, ucoef, Dtau)
        if s == 0:
            for i in range(n):
                Mprev[i] = M[i, i]
                fprev[i] = tau[i]
                for p in range(P):
                    Dprev[i, p] = Dtau[i, p]
            continue
        for i in range(n):
            mass = 0.5 * (Mprev[i] + M[i, i])
            ki = k[i]
            dn, vn = exact_step(d[i], dv[i], mass, ki, fprev[i], tau[i], h)
            d[i] = dn
            dv[i] = vn
            w = math.sqrt(ki / mass)
            cw = math.cos(w * h)
            sw = math.sin(w * h)
            for p in range(P):
                df0 = Dprev[i, p]
                df1 = Dtau[i, p]
                dsl = (df1 - df0) / h
                a0 = Dd[i, p]
                a1 = Dv[i, p]
                Dd[i, p] = cw * a0 + sw / w * a1 + cw * df0 / ki + sw / w * dsl / ki - df1 / ki
                Dv[i, p] = -w * sw * a0 + cw * a1 - w * sw * df0 / ki + cw * dsl / ki - dsl / ki
                Dprev[i, p] = df1
            Mprev[i] = M[i, i]
            fprev[i] = tau[i]
        # rows of this step: V_s weighs h / T in the mean (half at the end) plus 1 at the end
        if s == steps:
            wgt = 0.5 * h / duration * stride + 1.0
        elif s % stride == 0:
            wgt = h / duration * stride
        else:
            continue
        for i in range(n):
            for q in range(2):
                if q == 0:
                    r, f, row = d[i], 0.5 * wgt * k[i], Dd[i]
                else:
                    r, f, row = dv[i], 0.5 * wgt * M[i, i], Dv[i]
                for p in range(P):
                    gd[p] = f * row[p]
                    b[p] += gd[p] * r
                for p in range(P):
                    gp = gd[p]
                    for p2 in range(p, P):
                        A[p, p2] += gp * row[p2]


@njit(cache=True, nogil=True)
def _lm_solve(A, b, damping, out):
    """out (any shape of P values) = the solution of (A + damping diag A) x = -b for A (P, P)
    given in its upper triangle (overwritten), b (P,); 0 where it breaks down."""
    P = b.shape[0]
    # (A + damping diag A) x = -b, Cholesky (A is symmetric positive semi-definite)
    x = out.reshape(P)
    ridge = 0.0
    for i in range(P):
        ridge = max(ridge, A[i, i])
        x[i] = -b[i]
        for j in range(i, P):  # the rows were summed into the upper triangle
            A[j, i] = A[i, j]
    ridge *= 1e-12  # a value without influence moves by 0, not by a division by 0
    for i in range(P):
        A[i, i] = A[i, i] * (1.0 + damping) + ridge
    if not _cholesky_solve(A, x):  # no motion, or a numerical breakdown: no step
        x[:] = 0.0


# ---------------------------------------------------------------------------- linearised coupled model

@njit(cache=True, nogil=True)
def _linear_stage(knot_times, coeffs, t, l, m, lg, k, pos, vel, acc, M, tau, Minv, Kx, Cx,
                  Mp, tp, chol, e, work):
    """The linearised coupled model (:func:`.reference.linearized_objective`, terms ``full``) at time t of the
    commanded motion (knot_times (K+1,), coeffs (K, n, 6)): pos, vel, acc, M (n, n), tau (n,),
    Minv = M^-1, Kx = K + G_theta, Cx = G_omega (forward differences, step 1e-6)."""
    n = pos.shape[0]
    trajectory_state(knot_times, coeffs, t, pos, vel, acc)
    _rigid(pos, vel, acc, l, m, lg, M, tau, work)
    eps = 1e-6
    for j in range(n):
        pos[j] += eps
        _rigid(pos, vel, acc, l, m, lg, Mp, tp, work)
        pos[j] -= eps
        for i in range(n):
            Kx[i, j] = (tp[i] - tau[i]) / eps + (k[i] if i == j else 0.0)
        vel[j] += eps
        _rigid(pos, vel, acc, l, m, lg, Mp, tp, work)
        vel[j] -= eps
        for i in range(n):
            Cx[i, j] = (tp[i] - tau[i]) / eps
    for j in range(n):  # Minv column by column (n Cholesky solves of the SPD mass matrix)
        for i in range(n):
            e[i] = 1.0 if i == j else 0.0
            for q in range(n):
                chol[i, q] = M[i, q]
        _cholesky_solve(chol, e)
        for i in range(n):
            Minv[i, j] = e[i]


@njit(cache=True, nogil=True)
def _linear_forcing(tau, M, Kx, Cx, k, t, hs, K, ucoef, G, F):
    """Column 0 of F (n, 1 + P) = -tau; column 1 + p = -dtau/dp, the forcing's tangent with
    respect to via-point value p (:func:`_forcing_tangent`, G_theta = Kx - K, written into the
    scratch G (n, n))."""
    n = tau.shape[0]
    for i in range(n):
        F[i, 0] = -tau[i]
        for j in range(n):
            G[i, j] = Kx[i, j] - (k[i] if i == j else 0.0)
    sg = min(int(t / hs), K - 1)
    tangent = F[:, 1:]
    _forcing_tangent(G, Cx, M, sg, t - sg * hs, ucoef, tangent)
    for i in range(n):
        for p in range(tangent.shape[1]):
            tangent[i, p] = -tangent[i, p]


@njit(cache=True, nogil=True)
def _linear_stage_at(knot_times, coeffs, t0, t, l, m, lg, k, hs, K, ucoef, P, M, Minv, Kx, Cx,
                     F, scratch):
    """:func:`_linear_stage` at t0 + t and the forcing columns F (n, 1 + P) there."""
    pos, vel, acc, tau, Mp, tp, chol, e, work, G = scratch
    _linear_stage(knot_times, coeffs, t0 + t, l, m, lg, k, pos, vel, acc, M, tau, Minv, Kx, Cx,
                  Mp, tp, chol, e, work)
    if P > 0:
        _linear_forcing(tau, M, Kx, Cx, k, t, hs, K, ucoef, G, F)
    else:
        for i in range(tau.shape[0]):
            F[i, 0] = -tau[i]


@njit(cache=True, nogil=True)
def _matmul(X, Y, out):
    """out = X Y for X (a, b), Y (b, c); out must not be X or Y."""
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            s = 0.0
            for q in range(X.shape[1]):
                s += X[i, q] * Y[q, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def _expm(X, out, T1):
    """out = exp(X) for X (m, m): scaling and squaring, Taylor of degree 8 on X / 2^s with
    ||X / 2^s||_1 <= 1/2 (truncation below 6e-9 relative, far below the frozen-matrix step's
    own error); T1 (m, m) is scratch."""
    m = X.shape[0]
    norm = 0.0
    for j in range(m):
        c = 0.0
        for i in range(m):
            c += abs(X[i, j])
        norm = max(norm, c)
    sq = 0
    while norm > 0.5 and sq < 60:
        norm *= 0.5
        sq += 1
    scale = 0.5 ** sq
    # Horner: exp(Y) ~ I + Y (I + Y/2 (I + Y/3 (... (I + Y/8))))
    for i in range(m):
        for j in range(m):
            out[i, j] = (1.0 if i == j else 0.0)
    for d in range(8, 0, -1):
        _matmul(X, out, T1)
        f = scale / d
        for i in range(m):
            for j in range(m):
                out[i, j] = (1.0 if i == j else 0.0) + f * T1[i, j]
    for _ in range(sq):
        _matmul(out, out, T1)
        for i in range(m):
            for j in range(m):
                out[i, j] = T1[i, j]


@njit(cache=True, nogil=True)
def _solve_general(A, X):
    """X (n, c) := A^-1 X for a general A (n, n) (overwritten) by Gaussian elimination with
    partial pivoting; returns False for a singular A."""
    n, c = X.shape[0], X.shape[1]
    for j in range(n):
        piv = j
        for i in range(j + 1, n):
            if abs(A[i, j]) > abs(A[piv, j]):
                piv = i
        if not abs(A[piv, j]) > 0.0:
            return False
        if piv != j:
            for q in range(n):
                A[j, q], A[piv, q] = A[piv, q], A[j, q]
            for q in range(c):
                X[j, q], X[piv, q] = X[piv, q], X[j, q]
        for i in range(j + 1, n):
            f = A[i, j] / A[j, j]
            for q in range(j, n):
                A[i, q] -= f * A[j, q]
            for q in range(c):
                X[i, q] -= f * X[j, q]
    for j in range(n - 1, -1, -1):
        for q in range(c):
            s = X[j, q]
            for p in range(j + 1, n):
                s -= A[j, p] * X[p, q]
            X[j, q] = s / A[j, j]
    return True


@njit(cache=True, nogil=True)
def _linear_step_maps(M, Kx, Cx, h, Phi, Pm, Qm, sc):
    """The exact step over h of x' = A x + [0; u(s)], x = (delta, delta'), with the matrices
    frozen (M, Kx = K + G_theta, Cx = G_omega (n, n): the step's means) and u linear in s from
    u0 to u1: x(h) = Phi x(0) + Pm u0 + Qm (u1 - u0) / h, Phi (2n, 2n) = exp(A h), Pm = A^-1
    (Phi - I) E, Qm = A^-1 (Pm - h E) (2n, n), E = [0; I], A = [[0, I], [-B, -C]], B = M^-1 Kx,
    C = M^-1 Cx.  exp is taken of the balanced D A D^-1, D = diag(sigma I, I), sigma^2 = max
    B_ii (the stiffest mode's scale), so that its norm is of the order omega_max h.  Returns
    False when Kx or M is singular.  sc: the scratch tuple of :func:`_linear_run`."""
    n = M.shape[0]
    Bm, Cm, Mc, Kc, X, E2, T1, T2 = sc
    W = T2[:n]  # [B | C] = M^-1 [Kx | Cx], one elimination
    for i in range(n):
        for j in range(n):
            W[i, j] = Kx[i, j]
            W[i, n + j] = Cx[i, j]
            Mc[i, j] = M[i, j]
    if not _solve_general(Mc, W):
        return False
    for i in range(n):
        for j in range(n):
            Bm[i, j] = W[i, j]
            Cm[i, j] = W[i, n + j]
    sigma2 = 0.0
    for i in range(n):
        sigma2 = max(sigma2, abs(Bm[i, i]))
    sigma = math.sqrt(sigma2) if sigma2 > 0.0 else 1.0
    for i in range(n):
        for j in range(n):
            X[i, j] = 0.0
            X[i, n + j] = (sigma * h if i == j else 0.0)
            X[n + i, j] = -Bm[i, j] / sigma * h
            X[n + i, n + j] = -Cm[i, j] * h
    _expm(X, E2, T1)
    for i in range(n):
        for j in range(n):
            Phi[i, j] = E2[i, j]
            Phi[i, n + j] = E2[i, n + j] / sigma
            Phi[n + i, j] = E2[n + i, j] * sigma
            Phi[n + i, n + j] = E2[n + i, n + j]
    # A^-1 [r_d; r_v] = [-B^-1 (r_v + C r_d); r_d] with B^-1 = Kx^-1 M, factorised once
    for i in range(n):
        for j in range(n):
            Kc[i, j] = Kx[i, j]
            Mc[i, j] = M[i, j]
    if not _solve_general(Kc, Mc):  # Mc := B^-1
        return False
    # Pm = A^-1 (Phi - I) E: r_d = Phi_dv, r_v = Phi_vv - I
    _a_inverse(Mc, Cm, Phi[:n, n:], Phi[n:, n:], 1.0, Pm, T2)
    # Qm = A^-1 (Pm - h E): r_d = Pm_d, r_v = Pm_v - h I
    _a_inverse(Mc, Cm, Pm[:n], Pm[n:], h, Qm, T2)
    return True


@njit(cache=True, nogil=True)
def _a_inverse(Binv, C, rd, rv, shift, out, T):
    """out (2n, n) = A^-1 [rd; rv - shift I] = [-B^-1 (rv - shift I + C rd); rd] for A =
    [[0, I], [-B, -C]] and rd, rv (n, n); T (>= n, >= n) is scratch."""
    n = rd.shape[0]
    for i in range(n):
        for j in range(n):
            s = rv[i, j] - (shift if i == j else 0.0)
            for q in range(n):
                s += C[i, q] * rd[q, j]
            T[i, j] = s
    for i in range(n):
        for j in range(n):
            s = 0.0
            for q in range(n):
                s -= Binv[i, q] * T[q, j]
            out[i, j] = s
            out[n + i, j] = rd[i, j]


@njit(cache=True, nogil=True)
def _linear_run(knot_times, coeffs, ucoef, hs, h, steps, stride, arm, A, b):
    """The linearised model over ``steps`` exact steps of h from delta = 0 along coeffs (K, n,
    6): per step, the matrices are the mean of those at its ends and the forcing u = M^-1 F
    is linear between its ends' values (:func:`_linear_step_maps`: exact for a frozen model,
    so the step need not resolve the stiff modes; steps of at most 10 ms keep J within 8 % of
    RK4 at 0.2 ms on bpnn plans, 5 ms within 3 %: docs/planning.md).  With ``ucoef`` (the unit
    quintics, :func:`_seed_quintics`; an empty array: none) also the tangents of the P
    via-point values through the same maps, and the Gauss-Newton rows of V (every ``stride``
    steps with weight stride h / T, and V(tf) with weight 1) added into A (P, P upper) and b.
    Returns J (eq. 53 with V of eq. 43-45, M_ii of the commanded configuration, trapezoid);
    NaN when the linearised stiffness or the mass is singular."""
    l, m, lg, k = arm.l, arm.m, arm.lg, arm.k
    K, n = coeffs.shape[0], coeffs.shape[1]
    P = b.shape[0] if ucoef.shape[0] > 0 else 0
    C = 1 + P
    T = steps * h
    pos = np.empty(n)
    vel = np.empty(n)
    acc = np.empty(n)
    tp = np.empty(n)
    e = np.empty(n)
    tau = np.empty(n)
    work = np.empty((6, n))
    Mp = np.empty((n, n))
    chol = np.empty((n, n))
    G = np.empty((n, n))
    # matrices at the step's start (0) and end (1), their means (m); M^-1 and the forcing
    # columns F only at the end (they make the forcing u = M^-1 F at once)
    Ms = np.empty((2, n, n))
    Kxs = np.empty((2, n, n))
    Cxs = np.empty((2, n, n))
    Mi = np.empty((n, n))
    F = np.empty((n, C))
    Us = np.empty((2, n, C))
    Mm = np.empty((n, n))
    Km = np.empty((n, n))
    Cm = np.empty((n, n))
    Phi = np.empty((2 * n, 2 * n))
    Pm = np.empty((2 * n, n))
    Qm = np.empty((2 * n, n))
    sc = (np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)),
          np.empty((2 * n, 2 * n)), np.empty((2 * n, 2 * n)), np.empty((2 * n, 2 * n)),
          np.empty((2 * n, 2 * n)))
    X = np.zeros((2 * n, C))
    Xn = np.empty((2 * n, C))
    du = np.empty((n, C))
    gd = np.empty(max(P, 1))
    t0 = knot_times[0]
    scratch = (pos, vel, acc, tau, Mp, tp, chol, e, work, G)
    _linear_stage_at(knot_times, coeffs, t0, 0.0, l, m, lg, k, hs, K, ucoef, P, Ms[0], Mi,
                     Kxs[0], Cxs[0], F, scratch)
    _matmul(Mi, F, Us[0])
    Vsum = 0.0
    integral = 0.0
    for s in range(steps):
        _linear_stage_at(knot_times, coeffs, t0, (s + 1) * h, l, m, lg, k, hs, K, ucoef, P,
                         Ms[1], Mi, Kxs[1], Cxs[1], F, scratch)
        _matmul(Mi, F, Us[1])
        for i in range(n):
            for j in range(n):
                Mm[i, j] = 0.5 * (Ms[0, i, j] + Ms[1, i, j])
                Km[i, j] = 0.5 * (Kxs[0, i, j] + Kxs[1, i, j])
                Cm[i, j] = 0.5 * (Cxs[0, i, j] + Cxs[1, i, j])
        if not _linear_step_maps(Mm, Km, Cm, h, Phi, Pm, Qm, sc):
            return np.nan
        # X <- Phi X + Pm u0 + Qm (u1 - u0) / h, all C columns
        for i in range(n):
            for c in range(C):
                du[i, c] = (Us[1, i, c] - Us[0, i, c]) / h
        for i in range(2 * n):  # inner loops over the C columns: contiguous
            for c in range(C):
                Xn[i, c] = 0.0
            for q in range(2 * n):
                f = Phi[i, q]
                for c in range(C):
                    Xn[i, c] += f * X[q, c]
            for q in range(n):
                f0 = Pm[i, q]
                f1 = Qm[i, q]
                for c in range(C):
                    Xn[i, c] += f0 * Us[0, q, c] + f1 * du[q, c]
        X, Xn = Xn, X
        Vnew = 0.0
        for i in range(n):
            Vnew += 0.5 * k[i] * X[i, 0] * X[i, 0] + 0.5 * Ms[1, i, i] * X[n + i, 0] ** 2
        integral += 0.5 * h * (Vsum + Vnew)
        Vsum = Vnew
        if P > 0 and ((s + 1) % stride == 0 or s == steps - 1):
            wgt = (stride * h / T if (s + 1) % stride == 0 else 0.0) + (1.0 if s == steps - 1
                                                                          else 0.0)
            for i in range(n):
                for qq in range(2):
                    row = i + qq * n
                    r = X[row, 0]
                    fw = 0.5 * wgt * (k[i] if qq == 0 else Ms[1, i, i])
                    for p in range(P):
                        gd[p] = fw * X[row, 1 + p]
                        b[p] += gd[p] * r
                    for p in range(P):
                        gp = gd[p]
                        for p2 in range(p, P):
                            A[p, p2] += gp * X[row, 1 + p2]
        # the end of this step is the start of the next
        for i in range(n):
            for j in range(n):
                Ms[0, i, j] = Ms[1, i, j]
                Kxs[0, i, j] = Kxs[1, i, j]
                Cxs[0, i, j] = Cxs[1, i, j]
            for c in range(C):
                Us[0, i, c] = Us[1, i, c]
    return Vsum + integral / T


@njit(cache=True, nogil=True)
def linear_objective_kernel(knot_times, coeffs, h, steps, arm, J):
    """J (B,) of the linearised coupled model (:func:`.reference.linearized_objective`, terms ``full``) for the B
    trajectories coeffs (B, K, n, 6) over knot_times (K+1,): ``steps`` exact steps of h with
    frozen matrices from delta = 0 (:func:`_linear_run`; tested against RK4 at 0.2 ms of
    ``linearized_objective``)."""
    none = np.empty((0, 1, 1, 6))
    A = np.empty((1, 1))
    b = np.empty(0)
    for q in range(coeffs.shape[0]):
        J[q] = _linear_run(knot_times, coeffs[q], none, 1.0, h, steps, 1, arm, A, b)


@njit(cache=True, nogil=True)
def blended_gauss_newton_kernel(start, goal, via, duration, per_segment, arm, damping, stride,
                                paper_weight, J_paper_qc, linear_per_segment, linear_stride,
                                J_linear_qc, out, J_linear_seed):
    """One damped Gauss-Newton step, as :func:`gauss_newton_kernel`, on the blended cost
    w J/J_qc (paper model) + (1 - w) J_lin/J_lin,qc (the linearised coupled model,
    :func:`.reference.linearized_objective`; w = ``paper_weight``): the system of
    :func:`blended_normal_equations_kernel`, solved.  Writes the step into ``out`` (N, n, 3)
    and the seed's own J of the linearised model into ``J_linear_seed`` (1,) (NaN for
    ``paper_weight`` 1, where the model is not run)."""
    P = via.shape[0] * via.shape[1] * 3
    A = np.zeros((P, P))
    b = np.zeros(P)
    blended_normal_equations_kernel(start, goal, via, duration, per_segment, arm, stride,
                                    paper_weight, J_paper_qc, linear_per_segment, linear_stride,
                                    J_linear_qc, A, b, J_linear_seed)
    _lm_solve(A, b, damping, out)


@njit(cache=True, nogil=True)
def blended_normal_equations_kernel(start, goal, via, duration, per_segment, arm, stride,
                                    paper_weight, J_paper_qc, linear_per_segment, linear_stride,
                                    J_linear_qc, A, b, J_linear_seed):
    """The Gauss-Newton system of the blended cost w J/J_qc (paper model) + (1 - w)
    J_lin/J_lin,qc (the linearised coupled model, :func:`.reference.linearized_objective`; w = ``paper_weight``)
    about the via-points ``via`` (N, n, 3), added into A (P, P, upper triangle; zeros for one
    arm's system alone) and b (P,): the paper part's system as :func:`gauss_newton_kernel`'s,
    the linearised part's from :func:`_linear_run` (``linear_per_segment`` exact steps per
    segment) with the tangents of all P via-point values propagated through the same maps
    (its matrices those of the seed: the approximation of the step), rows every
    ``linear_stride`` steps.  Writes the seed's own J of the linearised model (the same run,
    as :func:`linear_objective_kernel` gives it) into ``J_linear_seed`` (1,) (NaN for
    ``paper_weight`` 1, where the model is not run).  A robustness band's step sums the
    systems of its arms (:mod:`flexarm_planner.planning.robust`) and solves them with
    :func:`lm_solve_kernel`."""
    N, n = via.shape[0], via.shape[1]
    P = N * n * 3
    Ap = np.zeros((P, P))
    bp = np.zeros(P)
    if paper_weight > 0.0:
        _paper_normal_equations(start, goal, via, duration, per_segment, arm, stride, Ap, bp)
        for i in range(P):
            b[i] += bp[i] * (paper_weight / J_paper_qc)
            for j in range(i, P):
                A[i, j] += Ap[i, j] * (paper_weight / J_paper_qc)
    J_linear_seed[0] = np.nan
    if paper_weight < 1.0:
        Al = np.zeros((P, P))
        bl = np.zeros(P)
        coeffs, ucoef = _seed_quintics(start, goal, via, duration)
        K = N + 1
        steps = linear_per_segment * K
        knot_times = np.empty(K + 1)
        for s in range(K + 1):
            knot_times[s] = duration * s / K
        J_linear_seed[0] = _linear_run(knot_times, coeffs[0], ucoef, duration / K,
                                       duration / steps, steps, linear_stride, arm, Al, bl)
        wl = (1.0 - paper_weight) / J_linear_qc
        for i in range(P):
            b[i] += wl * bl[i]
            for j in range(i, P):
                A[i, j] += wl * Al[i, j]


@njit(cache=True, nogil=True)
def lm_solve_kernel(A, b, damping, out):
    """The damped Gauss-Newton (Levenberg-Marquardt) step of a system A (P, P, upper
    triangle; overwritten), b (P,): writes the solution of (A + damping diag A) x = -b into
    ``out`` (N, n, 3), 0 where it breaks down (:func:`_lm_solve`)."""
    _lm_solve(A, b, damping, out)


# ---------------------------------------------------------------------------- exemplars

@njit(cache=True, nogil=True)
def nearest_rows_kernel(keys, q, out):
    """Indices of the len(out) rows of ``keys`` (E, K) nearest to ``q`` (K,) (Euclidean),
    nearest first, the lower index first on ties (the planner's exemplars, one query per
    request); keys float32 or float64, q float64, out int64."""
    k = out.shape[0]
    best = np.full(k, np.inf)
    for e in range(keys.shape[0]):
        d = 0.0
        for j in range(keys.shape[1]):
            diff = keys[e, j] - q[j]
            d += diff * diff
        if d < best[k - 1]:
            i = k - 1
            while i > 0 and best[i - 1] > d:  # insertion into the sorted short list
                best[i] = best[i - 1]
                out[i] = out[i - 1]
                i -= 1
            best[i] = d
            out[i] = e
