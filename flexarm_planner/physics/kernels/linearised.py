"""The coupled model linearised about the commanded motion (terms ``full`` of
:func:`flexarm_planner.physics.reference.linearized_objective`): exact steps of the frozen
linear system (matrix exponential), its J, and the tangents of the via-point values through
the same maps (the blended Gauss-Newton system's linearised part)."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.linalg import (cholesky_solve, expm, matmul,
                                                    solve_general)
from flexarm_planner.physics.kernels.quintic import trajectory_state
from flexarm_planner.physics.kernels.rigid import rigid_arrays
from flexarm_planner.physics.kernels.tangents import forcing_tangent


class LinearStage(NamedTuple):
    """The linearised model at one time of the commanded motion (:func:`_linear_stage`)."""

    #: the mass matrix M (n, n)
    M: np.ndarray
    #: M^-1 (n, n)
    Minv: np.ndarray
    #: K + G_theta (n, n)
    Kx: np.ndarray
    #: G_omega (n, n)
    Cx: np.ndarray
    #: the forcing columns (n, 1 + P): -tau, then its tangents (:func:`_linear_forcing`)
    F: np.ndarray


class LinearScratch(NamedTuple):
    """The scratch of :func:`_linear_stage_at` for n joints."""

    #: the commanded state (n,) and the rigid torque there (n,)
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    tau: np.ndarray
    #: the mass matrix (n, n) and torque (n,) of a perturbed state
    Mp: np.ndarray
    tp: np.ndarray
    #: M's Cholesky factor (n, n) and a column of M^-1 (n,)
    chol: np.ndarray
    e: np.ndarray
    #: the rigid dynamics' scratch (6, n)
    work: np.ndarray
    #: G_theta (n, n)
    G: np.ndarray


@njit(cache=True, nogil=True)
def _linear_stage(knot_times, coeffs, t, arm, k, out, sc):
    """The linearised coupled model
    (:func:`~flexarm_planner.physics.reference.linearized_objective`, terms ``full``) at time t of
    the commanded motion (knot_times (K+1,), coeffs (K, n, 6)): into ``out`` (a
    :class:`LinearStage`) M (n, n), Minv = M^-1, Kx = K + G_theta, Cx = G_omega (forward
    differences, step 1e-6); into ``sc`` (a :class:`LinearScratch`) pos, vel, acc and tau (n,).
    The springs K are diag(k) (n,), N m/rad (the arm's own, or zeros for G_theta alone)."""
    l, m, lg = arm.l, arm.m, arm.lg
    M, Minv, Kx, Cx = out.M, out.Minv, out.Kx, out.Cx
    pos, vel, acc, tau, Mp, tp, chol, e, work = (sc.pos, sc.vel, sc.acc, sc.tau, sc.Mp, sc.tp,
                                                 sc.chol, sc.e, sc.work)
    n = pos.shape[0]
    trajectory_state(knot_times, coeffs, t, pos, vel, acc)
    rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
    eps = 1e-6
    for j in range(n):
        pos[j] += eps
        rigid_arrays(pos, vel, acc, l, m, lg, Mp, tp, work)
        pos[j] -= eps
        for i in range(n):
            Kx[i, j] = (tp[i] - tau[i]) / eps + (k[i] if i == j else 0.0)
        vel[j] += eps
        rigid_arrays(pos, vel, acc, l, m, lg, Mp, tp, work)
        vel[j] -= eps
        for i in range(n):
            Cx[i, j] = (tp[i] - tau[i]) / eps
    for j in range(n):  # Minv column by column (n Cholesky solves of the SPD mass matrix)
        for i in range(n):
            e[i] = 1.0 if i == j else 0.0
            for q in range(n):
                chol[i, q] = M[i, q]
        cholesky_solve(chol, e)
        for i in range(n):
            Minv[i, j] = e[i]


@njit(cache=True, nogil=True)
def _linear_forcing(tau, M, Kx, Cx, k, t, hs, K, ucoef, G, F):
    """Column 0 of F (n, 1 + P) = -tau; column 1 + p = -dtau/dp, the forcing's tangent with
    respect to via-point value p (:func:`forcing_tangent`, G_theta = Kx - K, written into the
    scratch G (n, n))."""
    n = tau.shape[0]
    for i in range(n):
        F[i, 0] = -tau[i]
        for j in range(n):
            G[i, j] = Kx[i, j] - (k[i] if i == j else 0.0)
    sg = min(int(t / hs), K - 1)
    tangent = F[:, 1:]
    forcing_tangent(G, Cx, M, sg, t - sg * hs, ucoef, tangent)
    for i in range(n):
        for p in range(tangent.shape[1]):
            tangent[i, p] = -tangent[i, p]


@njit(cache=True, nogil=True)
def _linear_stage_at(knot_times, coeffs, t0, t, arm, k, hs, K, ucoef, P, out, sc):
    """:func:`_linear_stage` at t0 + t (springs k (n,)) and the forcing columns out.F (n, 1 +
    P) there (the P tangents of the unit quintics ``ucoef`` on K segments of hs)."""
    _linear_stage(knot_times, coeffs, t0 + t, arm, k, out, sc)
    tau, F = sc.tau, out.F
    if P > 0:
        _linear_forcing(tau, out.M, out.Kx, out.Cx, k, t, hs, K, ucoef, sc.G, F)
    else:
        for i in range(tau.shape[0]):
            F[i, 0] = -tau[i]


@njit(cache=True, nogil=True)
def _linear_step_maps(M, Kx, Cx, h, Phi, Pm, Qm, sc):
    """The exact step over h of x' = A x + [0; u(s)], x = (delta, delta'), with the matrices
    frozen (M, Kx = K + G_theta, Cx = G_omega (n, n): the step's means) and u linear in s from
    u0 to u1: x(h) = Phi x(0) + Pm u0 + Qm (u1 - u0) / h, Phi (2n, 2n) = exp(A h), Pm = A^-1
    (Phi - I) E, Qm = A^-1 (Pm - h E) (2n, n), E = [0; I], A = [[0, I], [-B, -C]], B = M^-1 Kx,
    C = M^-1 Cx.  exp is taken of the balanced D A D^-1, D = diag(sigma I, I), sigma^2 = max
    B_ii (the stiffest mode's scale), so that its norm is of the order omega_max h.  Returns
    False when Kx or M is singular.  sc: the scratch tuple of :func:`linear_run`."""
    n = M.shape[0]
    Bm, Cm, Mc, Kc, X, E2, T1, T2 = sc
    W = T2[:n]  # [B | C] = M^-1 [Kx | Cx], one elimination
    for i in range(n):
        for j in range(n):
            W[i, j] = Kx[i, j]
            W[i, n + j] = Cx[i, j]
            Mc[i, j] = M[i, j]
    if not solve_general(Mc, W):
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
    expm(X, E2, T1)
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
    if not solve_general(Kc, Mc):  # Mc := B^-1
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
def linear_run(knot_times, coeffs, ucoef, hs, h, steps, stride, arm, k, A, b):
    """The linearised model over ``steps`` exact steps of h from delta = 0 along coeffs (K, n,
    6): per step, the matrices are the mean of those at its ends and the forcing u = M^-1 F
    is linear between its ends' values (:func:`_linear_step_maps`: exact for a frozen model,
    so the step need not resolve the stiff modes; its error against RK4 at a fine step grows
    with the step's length: benchmarks/coupled_surrogates.py).  With ``ucoef`` (the unit
    quintics, :func:`seed_quintics`; an empty array: none) also the tangents of the P
    via-point values through the same maps, and the Gauss-Newton rows of V (every ``stride``
    steps with weight stride h / T, and V(tf) with weight 1) added into A (P, P upper) and b.
    The springs are k (n,), N m/rad (the arm's ``arm.k``, or a band arm's).  Returns J (eq. 53
    with V of eq. 43-45, M_ii of the commanded configuration, trapezoid); NaN when the
    linearised stiffness or the mass is singular."""
    K, n = coeffs.shape[0], coeffs.shape[1]
    P = b.shape[0] if ucoef.shape[0] > 0 else 0
    C = 1 + P
    T = steps * h
    scratch = LinearScratch(np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                            np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty(n),
                            np.empty((6, n)), np.empty((n, n)))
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
    # the model at the step's start (the first step's only) and at its end
    start = LinearStage(Ms[0], Mi, Kxs[0], Cxs[0], F)
    end = LinearStage(Ms[1], Mi, Kxs[1], Cxs[1], F)
    _linear_stage_at(knot_times, coeffs, t0, 0.0, arm, k, hs, K, ucoef, P, start, scratch)
    matmul(Mi, F, Us[0])
    Vsum = 0.0
    integral = 0.0
    for s in range(steps):
        _linear_stage_at(knot_times, coeffs, t0, (s + 1) * h, arm, k, hs, K, ucoef, P, end,
                         scratch)
        matmul(Mi, F, Us[1])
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
    """J (B,) of the linearised coupled model
    (:func:`~flexarm_planner.physics.reference.linearized_objective`, terms ``full``) for the B
    trajectories coeffs (B, K, n, 6) over knot_times (K+1,): ``steps`` exact steps of h with
    frozen matrices from delta = 0 (:func:`linear_run`; tested against RK4 at 0.2 ms of
    ``linearized_objective``)."""
    none = np.empty((0, 1, 1, 6))
    A = np.empty((1, 1))
    b = np.empty(0)
    for q in range(coeffs.shape[0]):
        J[q] = linear_run(knot_times, coeffs[q], none, 1.0, h, steps, 1, arm, arm.k, A, b)


@njit(cache=True, nogil=True)
def _linear_objectives(knot_times, coeffs, h, steps, arm, k_arms, q, J):
    """J[f, q] for every f of the linearised coupled model of the trajectory coeffs (K, n, 6) on
    the arms ``arm`` with the springs k_arms (F, n): :func:`linear_run` without tangents for
    each, bit for bit, the commanded motion's matrices (M, M^-1, G_theta, G_omega, the forcing)
    computed once for all F; per arm only K + G_theta, the step's maps and the state."""
    F, n = k_arms.shape
    T = steps * h
    zero = np.zeros(n)
    scratch = LinearScratch(np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                            np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty(n),
                            np.empty((6, n)), np.empty((n, n)))
    # the step's start (0) and end (1): M, G_theta (Kx of zero springs), G_omega; M^-1 and
    # the forcing only at the end
    Ms = np.empty((2, n, n))
    Gs = np.empty((2, n, n))
    Cxs = np.empty((2, n, n))
    Mi = np.empty((n, n))
    Fc = np.empty((n, 1))
    Us = np.empty((2, n, 1))
    Mm = np.empty((n, n))
    Km = np.empty((n, n))
    Cm = np.empty((n, n))
    Phi = np.empty((2 * n, 2 * n))
    Pm = np.empty((2 * n, n))
    Qm = np.empty((2 * n, n))
    sc = (np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)),
          np.empty((2 * n, 2 * n)), np.empty((2 * n, 2 * n)), np.empty((2 * n, 2 * n)),
          np.empty((2 * n, 2 * n)))
    X = np.zeros((F, 2 * n))
    Xn = np.empty(2 * n)
    du = np.empty(n)
    Vsum = np.zeros(F)
    integral = np.zeros(F)
    alive = np.ones(F, dtype=np.bool_)
    t0 = knot_times[0]
    start = LinearStage(Ms[0], Mi, Gs[0], Cxs[0], Fc)
    end = LinearStage(Ms[1], Mi, Gs[1], Cxs[1], Fc)
    _linear_stage(knot_times, coeffs, t0, arm, zero, start, scratch)
    for i in range(n):
        Fc[i, 0] = -scratch.tau[i]
    matmul(Mi, Fc, Us[0])
    for s in range(steps):
        _linear_stage(knot_times, coeffs, t0 + (s + 1) * h, arm, zero, end, scratch)
        for i in range(n):
            Fc[i, 0] = -scratch.tau[i]
        matmul(Mi, Fc, Us[1])
        for i in range(n):
            for j in range(n):
                Mm[i, j] = 0.5 * (Ms[0, i, j] + Ms[1, i, j])
                Cm[i, j] = 0.5 * (Cxs[0, i, j] + Cxs[1, i, j])
            du[i] = (Us[1, i, 0] - Us[0, i, 0]) / h
        for f in range(F):
            if not alive[f]:
                continue
            kf = k_arms[f]
            for i in range(n):  # K + G_theta at both ends, then their mean, as linear_run
                for j in range(n):
                    d = kf[i] if i == j else 0.0
                    Km[i, j] = 0.5 * ((Gs[0, i, j] + d) + (Gs[1, i, j] + d))
            if not _linear_step_maps(Mm, Km, Cm, h, Phi, Pm, Qm, sc):
                alive[f] = False
                continue
            Xf = X[f]
            for i in range(2 * n):
                acc = 0.0
                for q2 in range(2 * n):
                    acc += Phi[i, q2] * Xf[q2]
                for q2 in range(n):
                    acc += Pm[i, q2] * Us[0, q2, 0] + Qm[i, q2] * du[q2]
                Xn[i] = acc
            Vnew = 0.0
            for i in range(2 * n):
                Xf[i] = Xn[i]
            for i in range(n):
                Vnew += 0.5 * kf[i] * Xf[i] * Xf[i] + 0.5 * Ms[1, i, i] * Xf[n + i] ** 2
            integral[f] += 0.5 * h * (Vsum[f] + Vnew)
            Vsum[f] = Vnew
        for i in range(n):
            for j in range(n):
                Ms[0, i, j] = Ms[1, i, j]
                Gs[0, i, j] = Gs[1, i, j]
                Cxs[0, i, j] = Cxs[1, i, j]
            Us[0, i, 0] = Us[1, i, 0]
    for f in range(F):
        J[f, q] = Vsum[f] + integral[f] / T if alive[f] else np.nan


@njit(cache=True, nogil=True)
def linear_objective_stiffness_kernel(knot_times, coeffs, h, steps, arm, k_arms, J):
    """J (F, B) of the linearised coupled model (as :func:`linear_objective_kernel`) of the B
    trajectories coeffs (B, K, n, 6) over knot_times (K+1,) on F arms that are ``arm`` with the
    spring stiffnesses k_arms (F, n), N m/rad: what :func:`linear_objective_kernel` of each
    such arm gives, bit for bit, with the commanded motion's matrices computed once for all F
    (a robustness band's arms at one payload)."""
    for q in range(coeffs.shape[0]):
        _linear_objectives(knot_times, coeffs[q], h, steps, arm, k_arms, q, J)
