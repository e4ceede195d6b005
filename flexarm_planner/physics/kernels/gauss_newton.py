"""The online refinement: damped Gauss-Newton (Levenberg-Marquardt) steps on the via-points,
on the paper model's J and on the blended cost with the linearised coupled model
(:mod:`.linearised`), and the damped solve of a summed system (a robustness band's)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexarm_planner.physics.kernels.linalg import cholesky_solve
from flexarm_planner.physics.kernels.linearised import linear_run
from flexarm_planner.physics.kernels.paper import exact_step
from flexarm_planner.physics.kernels.quintic import segment_state
from flexarm_planner.physics.kernels.rigid import rigid_arrays
from flexarm_planner.physics.kernels.tangents import forcing_tangent, seed_quintics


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
def _paper_normal_equations(start, goal, via, duration, per_segment, arm, stride, A, b):
    """A (P, P, upper triangle) and b (P,) of :func:`gauss_newton_kernel`'s system, added:
    :func:`_paper_normal_equations_stiffnesses` for the arm's own springs alone."""
    P = b.shape[0]
    k_arm = np.empty((1, arm.k.shape[0]))
    k_arm[0] = arm.k
    _paper_normal_equations_stiffnesses(start, goal, via, duration, per_segment, arm, k_arm,
                                        stride, A.reshape((1, P, P)), b.reshape((1, P)))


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
    if not cholesky_solve(A, x):  # no motion, or a numerical breakdown: no step
        x[:] = 0.0


@njit(cache=True, nogil=True)
def lm_solve_kernel(A, b, damping, out):
    """The damped Gauss-Newton (Levenberg-Marquardt) step of a system A (P, P, upper
    triangle; overwritten), b (P,): writes the solution of (A + damping diag A) x = -b into
    ``out`` (N, n, 3), 0 where it breaks down (:func:`_lm_solve`)."""
    _lm_solve(A, b, damping, out)


@njit(cache=True, nogil=True)
def blended_gauss_newton_kernel(start, goal, via, duration, per_segment, arm, damping, stride,
                                cost, out, J_linear_seed):
    """One damped Gauss-Newton step, as :func:`gauss_newton_kernel`, on the blended cost
    w J/J_qc (paper model) + (1 - w) J_lin/J_lin,qc (the linearised coupled model,
    :func:`~flexarm_planner.physics.reference.linearized_objective`; ``cost``: a
    :class:`~flexarm_planner.physics.kernel_types.BlendedCost`, w its ``paper_weight``): the
    system of :func:`blended_normal_equations_kernel`, solved.  Writes the step into ``out``
    (N, n, 3) and the seed's own J of the linearised model into ``J_linear_seed`` (1,) (NaN
    for ``paper_weight`` 1, where the model is not run)."""
    P = via.shape[0] * via.shape[1] * 3
    A = np.zeros((P, P))
    b = np.zeros(P)
    blended_normal_equations_kernel(start, goal, via, duration, per_segment, arm, stride, cost,
                                    A, b, J_linear_seed)
    _lm_solve(A, b, damping, out)


@njit(cache=True, nogil=True)
def blended_normal_equations_kernel(start, goal, via, duration, per_segment, arm, stride, cost,
                                    A, b, J_linear_seed):
    """The Gauss-Newton system of the blended cost w J/J_qc (paper model) + (1 - w) J_lin/J_lin,qc
    (the linearised coupled model, :func:`~flexarm_planner.physics.reference.linearized_objective`;
    ``cost``: a :class:`~flexarm_planner.physics.kernel_types.BlendedCost`, w = its
    ``paper_weight``, J_qc = ``J_paper_qc``, J_lin,qc = ``J_linear_qc``) about the via-points
    ``via`` (N, n, 3), added into A (P, P, upper triangle; zeros for one arm's system alone) and b
    (P,): the paper part's system as :func:`gauss_newton_kernel`'s, the linearised part's from
    :func:`linear_run` (``linear_per_segment`` exact steps per segment) with the tangents of all P
    via-point values propagated through the same maps (its matrices those of the seed: the
    approximation of the step), rows every ``linear_stride`` steps. Writes the seed's own J of the
    linearised model (the same run, as :func:`linear_objective_kernel` gives it) into
    ``J_linear_seed`` (1,) (NaN for ``paper_weight`` 1, where the model is not run). A robustness
    band's step sums the systems of its arms (:mod:`flexarm_planner.planning.robust`) and solves
    them with :func:`lm_solve_kernel`."""
    paper_weight, J_paper_qc = cost.paper_weight, cost.J_paper_qc
    linear_per_segment, linear_stride = cost.linear_per_segment, cost.linear_stride
    J_linear_qc = cost.J_linear_qc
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
        coeffs, ucoef = seed_quintics(start, goal, via, duration)
        K = N + 1
        steps = linear_per_segment * K
        knot_times = np.empty(K + 1)
        for s in range(K + 1):
            knot_times[s] = duration * s / K
        J_linear_seed[0] = linear_run(knot_times, coeffs[0], ucoef, duration / K,
                                      duration / steps, steps, linear_stride, arm, arm.k, Al,
                                      bl)
        wl = (1.0 - paper_weight) / J_linear_qc
        for i in range(P):
            b[i] += wl * bl[i]
            for j in range(i, P):
                A[i, j] += wl * Al[i, j]


@njit(cache=True, nogil=True)
def _paper_normal_equations_stiffnesses(start, goal, via, duration, per_segment, arm, k_arms,
                                        stride, A, b):
    """A[f] (P, P, upper triangle) and b[f] (P,) of the paper model's Gauss-Newton system
    (:func:`gauss_newton_kernel`) for each of F arms that are ``arm`` with the springs k_arms
    (F, n), added: the commanded motion, its rigid dynamics and the forcing's tangents computed
    once for all F, the deflections and their tangents per arm, so that each arm's system is
    what it alone would give (F = 1: :func:`_paper_normal_equations`)."""
    N, n = via.shape[0], via.shape[1]
    F = k_arms.shape[0]
    P = N * n * 3
    l, m, lg = arm.l, arm.m, arm.lg
    K = N + 1
    coeffs, ucoef = seed_quintics(start, goal, via, duration)
    steps = per_segment * K
    h = duration / steps
    d = np.zeros((F, n))
    dv = np.zeros((F, n))
    Dd = np.zeros((F, n, P))
    Dv = np.zeros((F, n, P))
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
        rigid_arrays(pos, vel, acc, l, m, lg, M, tau, work)
        for j in range(n):
            pos[j] += eps
            rigid_arrays(pos, vel, acc, l, m, lg, Mp, tp, work)
            pos[j] -= eps
            for i in range(n):
                Gth[i, j] = (tp[i] - tau[i]) / eps
            vel[j] += eps
            rigid_arrays(pos, vel, acc, l, m, lg, Mp, tp, work)
            vel[j] -= eps
            for i in range(n):
                Gom[i, j] = (tp[i] - tau[i]) / eps
        forcing_tangent(Gth, Gom, M, sg, loc, ucoef, Dtau)
        if s == 0:
            for i in range(n):
                Mprev[i] = M[i, i]
                fprev[i] = tau[i]
                for p in range(P):
                    Dprev[i, p] = Dtau[i, p]
            continue
        # rows of this step: V_s weighs h / T in the mean (half at the end) plus 1 at the end
        if s == steps:
            wgt = 0.5 * h / duration * stride + 1.0
        elif s % stride == 0:
            wgt = h / duration * stride
        else:
            wgt = 0.0  # no rows at this step
        for f in range(F):
            kf = k_arms[f]
            Ddf, Dvf = Dd[f], Dv[f]
            for i in range(n):
                mass = 0.5 * (Mprev[i] + M[i, i])
                ki = kf[i]
                dn, vn = exact_step(d[f, i], dv[f, i], mass, ki, fprev[i], tau[i], h)
                d[f, i] = dn
                dv[f, i] = vn
                w = math.sqrt(ki / mass)
                cw = math.cos(w * h)
                sw = math.sin(w * h)
                for p in range(P):
                    df0 = Dprev[i, p]
                    df1 = Dtau[i, p]
                    dsl = (df1 - df0) / h
                    a0 = Ddf[i, p]
                    a1 = Dvf[i, p]
                    Ddf[i, p] = (cw * a0 + sw / w * a1 + cw * df0 / ki + sw / w * dsl / ki
                                 - df1 / ki)
                    Dvf[i, p] = (-w * sw * a0 + cw * a1 - w * sw * df0 / ki + cw * dsl / ki
                                 - dsl / ki)
            if wgt == 0.0:
                continue
            Af, bf = A[f], b[f]
            for i in range(n):
                for q in range(2):
                    if q == 0:
                        r, fw, row = d[f, i], 0.5 * wgt * kf[i], Ddf[i]
                    else:
                        r, fw, row = dv[f, i], 0.5 * wgt * M[i, i], Dvf[i]
                    for p in range(P):
                        gd[p] = fw * row[p]
                        bf[p] += gd[p] * r
                    for p in range(P):
                        gp = gd[p]
                        for p2 in range(p, P):
                            Af[p, p2] += gp * row[p2]
        for i in range(n):
            Mprev[i] = M[i, i]
            fprev[i] = tau[i]
            for p in range(P):
                Dprev[i, p] = Dtau[i, p]


@njit(cache=True, nogil=True)
def band_normal_equations_kernel(start, goal, via, duration, per_segment, arm, stride, cost,
                                 A, b, J_linear_seed):
    """The Gauss-Newton systems of the blended cost on F arms that are ``arm`` with the springs
    ``cost.k`` (F, n) (a robustness band's arms at one payload; ``cost``: a
    :class:`~flexarm_planner.physics.kernel_types.BandCost`), summed into A (P, P, upper
    triangle) and b (P,) in the arms' order, bit for bit as
    :func:`blended_normal_equations_kernel` of each arm in turn (with its own J_paper_qc and
    J_linear_qc) sums them: the paper parts from one run of the commanded motion
    (:func:`_paper_normal_equations_stiffnesses`), the linearised parts per arm.  Writes each
    arm's seed J of the linearised model into J_linear_seed (F,) (NaN for ``paper_weight``
    1)."""
    paper_weight = cost.paper_weight
    k_arms = cost.k
    F = k_arms.shape[0]
    N, n = via.shape[0], via.shape[1]
    P = N * n * 3
    Ap = np.zeros((F, P, P))
    bp = np.zeros((F, P))
    if paper_weight > 0.0:
        _paper_normal_equations_stiffnesses(start, goal, via, duration, per_segment, arm,
                                            k_arms, stride, Ap, bp)
    K = N + 1
    coeffs, ucoef = seed_quintics(start, goal, via, duration)
    steps = cost.linear_per_segment * K
    knot_times = np.empty(K + 1)
    for s in range(K + 1):
        knot_times[s] = duration * s / K
    Al = np.zeros((P, P))
    bl = np.zeros(P)
    for f in range(F):
        if paper_weight > 0.0:
            wp = paper_weight / cost.J_paper_qc[f]
            for i in range(P):
                b[i] += bp[f, i] * wp
                for j in range(i, P):
                    A[i, j] += Ap[f, i, j] * wp
        J_linear_seed[f] = np.nan
        if paper_weight < 1.0:
            Al[:] = 0.0
            bl[:] = 0.0
            J_linear_seed[f] = linear_run(knot_times, coeffs[0], ucoef, duration / K,
                                          duration / steps, steps, cost.linear_stride, arm,
                                          k_arms[f], Al, bl)
            wl = (1.0 - paper_weight) / cost.J_linear_qc[f]
            for i in range(P):
                b[i] += wl * bl[i]
                for j in range(i, P):
                    A[i, j] += wl * Al[i, j]
