"""Quintics (paper eq. 49-50): their coefficients from knots, their state at a time, samples,
X0's via-points (eq. 51-52) and the joint-limit check."""
from __future__ import annotations

import numpy as np
from numba import njit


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
    # call, so a long trajectory costs the simulator's step about what a short one does,
    # where a linear scan's cost grew with the knot count (benchmarks/bench_sim_input.py)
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


#: Sampled positions within this distance, rad, of a joint limit have the extremum between
#: them located exactly (see :func:`excursion_kernel`).
EXTREMUM_WINDOW = 0.1
#: Bisection steps on the velocity's sign change: the interval shrinks 2^-40 times, far below
#: any position error that matters (an extremum is flat: error ~ interval^2).
EXTREMUM_BISECTIONS = 40


@njit(cache=True, nogil=True, inline="always")
def _position(c, t):
    return c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))


@njit(cache=True, nogil=True, inline="always")
def _velocity(c, t):
    return c[1] + t * (2 * c[2] + t * (3 * c[3] + t * (4 * c[4] + t * 5 * c[5])))


@njit(cache=True, nogil=True)
def excursion_kernel(coeffs, tau, arm, out):
    """Joint-limit check: out[b] (B,) = max(0, largest position excursion, rad, beyond
    [arm.lower, arm.upper] of trajectory b (coeffs (B, K, n, 6))), exact: every segment is
    sampled at the local times tau (S,), both ends included, and wherever two consecutive
    samples lie within :data:`EXTREMUM_WINDOW` of a limit and the velocity changes sign
    between them, the extremum between them is located by bisection on the velocity and
    checked too, so a quintic that bulges over a limit between samples is caught."""
    lower, upper = arm.lower, arm.upper
    for b in range(coeffs.shape[0]):
        worst = 0.0
        for k in range(coeffs.shape[1]):
            for j in range(coeffs.shape[2]):
                c = coeffs[b, k, j]
                lo, hi = lower[j] + EXTREMUM_WINDOW, upper[j] - EXTREMUM_WINDOW
                p_prev = 0.0
                for i in range(tau.shape[0]):
                    t = tau[i]
                    p = _position(c, t)
                    worst = max(worst, p - upper[j], lower[j] - p)
                    if i > 0 and (max(p, p_prev) > hi or min(p, p_prev) < lo):
                        a, z = tau[i - 1], t
                        va, vz = _velocity(c, a), _velocity(c, z)
                        if va == 0.0:  # at rest (a start at its limit): the sign just after
                            a = a + 1e-6 * (z - a)
                            va = _velocity(c, a)
                        if va != 0.0 and (va > 0.0) != (vz > 0.0):  # (vz 0: at rest)
                            for _ in range(EXTREMUM_BISECTIONS):
                                m = 0.5 * (a + z)
                                vm = _velocity(c, m)
                                if (vm > 0.0) == (va > 0.0):
                                    a, va = m, vm
                                else:
                                    z = m
                            pe = _position(c, 0.5 * (a + z))
                            worst = max(worst, pe - upper[j], lower[j] - pe)
                    p_prev = p
        out[b] = worst
