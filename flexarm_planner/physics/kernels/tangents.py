"""What both Gauss-Newton systems (:mod:`.gauss_newton`, :mod:`.linearised`) share: the seed
trajectory's quintics, the unit quintics a via-point value moves its joint by, and the
forcing's tangent with respect to the via-point values."""
from __future__ import annotations

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.quintic import quintic_kernel, segment_state


@njit(cache=True, nogil=True)
def seed_quintics(start, goal, via, duration):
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
def forcing_tangent(Gth, Gom, M, sg, loc, ucoef, out):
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
