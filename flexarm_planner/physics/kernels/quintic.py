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
