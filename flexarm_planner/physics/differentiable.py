"""Differentiable, batched torch versions of the two vibration models (beyond the paper).

The trainer of the general network (:mod:`flexarm_planner.trainer.amortized`) minimises the
objective J of the network's own plans over fresh random requests; this module gives J, and
the motor-limit peaks, as torch functions of the via-points so that autograd yields the
gradient.  The equations are the ones of the compiled kernels, written for a batch of B
requests each with its own duration:

* :func:`quintic_coefficients`: eq. 49-50, as :func:`~flexarm_planner.physics.kernels.quintic_kernel`;
* :func:`sample_motion`: the commanded state on a grid of S equal steps per motion (S a
  multiple of the segment count, so every knot is a grid point);
* :func:`rigid`: mass matrix and inverse dynamics tau = M theta'' + c, as
  :func:`~flexarm_planner.physics.kernels.rigid_kernel`;
* :func:`paper_objective`: the paper's model with the fast stepper of
  :func:`~flexarm_planner.physics.kernels.paper_objective_kernel` (exact step, mass frozen at
  the step's mean, forcing linear).  A step is an affine map of (delta, delta') per joint, so
  the whole motion is an inclusive scan of affine maps (log2 S vectorised levels instead of S
  sequential steps: this is what makes the objective cheap in torch);
* :func:`coupled_objective`: the coupled model, classical RK4, as
  :func:`~flexarm_planner.physics.kernels.coupled_objective_kernel` (sequential in time);
* :func:`linearized_objective`: the coupled model linearised about the commanded motion
  (:func:`.reference.linearized_objective`), exact steps with the matrices frozen per step, as
  :func:`~flexarm_planner.physics.kernels.linear_objective_kernel` (an inclusive scan of
  affine maps of (delta, delta') again).

Both agree with the compiled kernels at the same step to rounding (tests in
test/physics/test_differentiable.py, also the gradient against finite differences).
Shapes: B requests, N via-points, n joints, S steps; float64 throughout.

A payload per request: :meth:`TorchArm.with_payloads` gives a *batched* arm, masses and
centroids (B, n), one arm per request (the tip payload lumped with the last link as
:attr:`ArmParameters.effective_masses` lumps it, :func:`~flexarm_planner.physics.arm.lumped_tip`);
every function here takes it in place of the arm, request b of the batch seeing arm b.
Imported by the trainer and the tests only (torch is heavy); no ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from flexarm_planner.physics.arm import ArmParameters, lumped_tip

__all__ = ["TorchArm", "quintic_coefficients", "sample_motion", "rigid", "paper_objective",
           "coupled_objective", "linearized_objective", "motion_peaks", "Motion"]


@dataclasses.dataclass(frozen=True)
class TorchArm:
    """The arm's arrays as float64 tensors (n,): l (m), m (kg, the payload lumped in), lg (m),
    k (N m/rad), joint limits (rad) and motor limits (3, n) (velocity, acceleration, torque;
    inf = none).  A batched arm (:meth:`with_payloads`) has m and lg of shape (B, n), one row
    per request; the rest stays (n,) (a payload changes neither the springs nor the limits)."""

    l: torch.Tensor
    m: torch.Tensor
    lg: torch.Tensor
    k: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    motion_limits: torch.Tensor  # (3, n)

    @classmethod
    def from_arm(cls, arm: ArmParameters) -> "TorchArm":
        a = arm.arrays()
        return cls(*(torch.tensor(np.array(x, dtype=float)) for x in
                     (a.l, a.m, a.lg, a.k, a.lower, a.upper, arm.motion_limits)))

    @property
    def n(self) -> int:
        return int(self.l.shape[0])

    @property
    def batched(self) -> bool:
        """Whether m and lg are per request, (B, n) (:meth:`with_payloads`)."""
        return self.m.ndim > 1

    def with_payloads(self, payloads: torch.Tensor | np.ndarray) -> "TorchArm":
        """This arm carrying ``payloads`` (B,) kg at the tip besides its own payload, one per
        request: a batched arm, m and lg (B, n), the last link's lumped with the payload by
        :func:`~flexarm_planner.physics.arm.lumped_tip` (as ``dataclasses.replace(arm,
        payload=arm.payload + p)`` lumps it).  Raises ValueError for an arm already batched or
        payloads not of shape (B,)."""
        if self.batched:
            raise ValueError("with_payloads: this arm is batched already (one arm per request); "
                             "call it on the nominal arm")
        p = torch.as_tensor(payloads, dtype=self.m.dtype)
        if p.ndim != 1:
            raise ValueError(f"with_payloads: payloads must be of shape (B,), got {tuple(p.shape)}")
        m_tip, lg_tip = lumped_tip(self.m[-1], self.lg[-1], self.l[-1], p)
        rows = (p.shape[0], self.n - 1)
        return dataclasses.replace(
            self, m=torch.cat([self.m[:-1].expand(rows), m_tip[:, None]], dim=1),
            lg=torch.cat([self.lg[:-1].expand(rows), lg_tip[:, None]], dim=1))


def _per_request(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """An arm's array ``x`` (n,) as it is, or a batched arm's (B, n) shaped (B, 1, .., 1, n)
    to broadcast against the joint arrays ``like`` (B, ..., n) of its B requests."""
    if x.ndim == 1:
        return x
    if like.ndim < 2 or like.shape[0] != x.shape[0]:
        raise ValueError(f"a batched arm of {x.shape[0]} requests against joint arrays of "
                         f"shape {tuple(like.shape)}: their first dimension must be the "
                         "requests'")
    return x.reshape((x.shape[0],) + (1,) * (like.ndim - 2) + (x.shape[1],))


def quintic_coefficients(h: torch.Tensor, knots: torch.Tensor) -> torch.Tensor:
    """Quintics joining consecutive knots (eq. 49-50): h (B,) the (common) segment duration of
    each request, knots (B, K+1, n, 3) -> coefficients (B, K, n, 6) in local time."""
    h = h.to(knots.dtype)  # a float32 h would cost 1e-6 of every coefficient
    p0, v0, a0 = knots[:, :-1, :, 0], knots[:, :-1, :, 1], knots[:, :-1, :, 2]
    p1, v1, a1 = knots[:, 1:, :, 0], knots[:, 1:, :, 1], knots[:, 1:, :, 2]
    hk = h[:, None, None]
    dp = p1 - p0
    c3 = (20 * dp - (8 * v1 + 12 * v0) * hk - (3 * a0 - a1) * hk**2) / (2 * hk**3)
    c4 = (-30 * dp + (14 * v1 + 16 * v0) * hk + (3 * a0 - 2 * a1) * hk**2) / (2 * hk**4)
    c5 = (12 * dp - 6 * (v1 + v0) * hk - (a0 - a1) * hk**2) / (2 * hk**5)
    return torch.stack([p0, v0, 0.5 * a0, c3, c4, c5], dim=-1)


@dataclasses.dataclass(frozen=True)
class Motion:
    """The commanded motion on the grid t_s = s T / S, s = 0..S: theta, omega, alpha (B, S+1, n);
    step h (B,) s; duration T (B,) s."""

    theta: torch.Tensor
    omega: torch.Tensor
    alpha: torch.Tensor
    h: torch.Tensor
    duration: torch.Tensor


def sample_motion(coeffs: torch.Tensor, duration: torch.Tensor, steps: int,
                  substeps: int = 1) -> Motion:
    """Sample the piecewise quintics coeffs (B, K, n, 6) (K equal segments over ``duration``
    (B,) s) at ``steps * substeps`` equal steps (a multiple of K): the grid of
    :class:`Motion` (with ``substeps`` = 2 also the RK4 half steps)."""
    B, K, n, _ = coeffs.shape
    duration = duration.to(coeffs.dtype)
    total = int(steps) * int(substeps)
    if total % K:
        raise ValueError(f"the step count {total} is not a multiple of the {K} segments")
    per = total // K
    idx = np.arange(total + 1)
    seg = np.minimum(idx // per, K - 1)  # the last grid point ends the last segment
    local = (idx - seg * per).astype(float)  # in units of the grid step
    hgrid = duration / total  # (B,)
    tau = torch.as_tensor(local, dtype=coeffs.dtype)[None, :] * hgrid[:, None]  # (B, G)
    c = coeffs[:, torch.as_tensor(seg)]  # (B, G, n, 6)
    t = tau[:, :, None]
    p = c[..., 0] + t * (c[..., 1] + t * (c[..., 2] + t * (c[..., 3] + t * (c[..., 4] + t * c[..., 5]))))
    v = c[..., 1] + t * (2 * c[..., 2] + t * (3 * c[..., 3] + t * (4 * c[..., 4] + t * 5 * c[..., 5])))
    a = 2 * c[..., 2] + t * (6 * c[..., 3] + t * (12 * c[..., 4] + t * 20 * c[..., 5]))
    return Motion(p, v, a, duration / steps, duration)


def rigid(arm: TorchArm, theta: torch.Tensor, omega: torch.Tensor, alpha: torch.Tensor,
          full_mass: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Mass matrix M (..., n, n) (or its diagonal (..., n) with ``full_mass`` False) and
    tau = M alpha + c (..., n) for joint arrays (..., n): the equations of
    :func:`~flexarm_planner.physics.kernels.rigid_kernel` (see :mod:`.dynamics`).  With a
    batched arm (B requests) the joint arrays are (B, ..., n), row b of arm b."""
    n = arm.n
    m, lg = _per_request(arm.m, theta), _per_request(arm.lg, theta)
    a = torch.cumsum(theta, dim=-1)
    ad = torch.cumsum(omega, dim=-1)
    add = torch.cumsum(alpha, dim=-1)
    c, s = torch.cos(a), torch.sin(a)
    gx = -add * s - ad * ad * c  # d2/dt2 of the unit vector e(a): a'' e_perp - a'^2 e
    gy = add * c - ad * ad * s
    lx, ly = arm.l * c, arm.l * s
    # joint origins O_i: sums of the previous links
    ox = torch.cumsum(lx, dim=-1) - lx
    oy = torch.cumsum(ly, dim=-1) - ly
    pax = torch.cumsum(arm.l * gx, dim=-1) - arm.l * gx
    pay = torch.cumsum(arm.l * gy, dim=-1) - arm.l * gy
    rx, ry = ox + lg * c, oy + lg * s
    ax, ay = pax + lg * gx, pay + lg * gy
    taus, diag, rows = [], [], []
    for i in range(n):
        dx = rx[..., i:] - ox[..., i:i + 1]
        dy = ry[..., i:] - oy[..., i:i + 1]
        taus.append(torch.sum(m[..., i:] * (dx * ay[..., i:] - dy * ax[..., i:]), dim=-1))
        if full_mass:
            row = []
            for j in range(n):
                k0 = max(i, j)
                ex = rx[..., k0:] - ox[..., i:i + 1]
                ey = ry[..., k0:] - oy[..., i:i + 1]
                fx = rx[..., k0:] - ox[..., j:j + 1]
                fy = ry[..., k0:] - oy[..., j:j + 1]
                row.append(torch.sum(m[..., k0:] * (ex * fx + ey * fy), dim=-1))
            rows.append(torch.stack(row, dim=-1))
        else:
            diag.append(torch.sum(m[..., i:] * (dx * dx + dy * dy), dim=-1))
    tau = torch.stack(taus, dim=-1)
    M = torch.stack(rows, dim=-2) if full_mass else torch.stack(diag, dim=-1)
    return M, tau


def _scan_affine(a11, a12, a21, a22, b1, b2):
    """Inclusive scan of the affine maps z -> A_s z + b_s along dim 1 (s = 0..S-1), each
    component (B, S, n): the composition of maps 0..s for every s (Hillis-Steele doubling)."""
    S = a11.shape[1]
    off = 1
    while off < S:
        # compose map s with map s - off (applied first): A_s A_{s-off}, A_s b_{s-off} + b_s
        p11, p12, p21, p22, q1, q2 = (x[:, :-off] for x in (a11, a12, a21, a22, b1, b2))
        c11, c12, c21, c22, d1, d2 = (x[:, off:] for x in (a11, a12, a21, a22, b1, b2))
        n11 = c11 * p11 + c12 * p21
        n12 = c11 * p12 + c12 * p22
        n21 = c21 * p11 + c22 * p21
        n22 = c21 * p12 + c22 * p22
        m1 = c11 * q1 + c12 * q2 + d1
        m2 = c21 * q1 + c22 * q2 + d2
        a11, a12, a21, a22, b1, b2 = (torch.cat([x[:, :off], y], dim=1) for x, y in
                                      ((a11, n11), (a12, n12), (a21, n21), (a22, n22),
                                       (b1, m1), (b2, m2)))
        off *= 2
    return b1, b2  # the state from delta = delta' = 0: the accumulated offsets


def paper_objective(arm: TorchArm, motion: Motion) -> torch.Tensor:
    """J (eq. 53) of the paper's model (Theorem 1, eq. 2, 28) along ``motion``, (B,): the
    fast stepper's exact steps (mass frozen at the mean of the step's end values, forcing
    -tau linear over the step) from delta = delta' = 0, V (eq. 43-45) by the trapezoid rule."""
    Mdiag, tau = rigid(arm, motion.theta, motion.omega, motion.alpha, full_mass=False)
    k = arm.k
    h = motion.h[:, None, None]
    mass = 0.5 * (Mdiag[:, :-1] + Mdiag[:, 1:])  # (B, S, n)
    f0, f1 = tau[:, :-1], tau[:, 1:]
    w = torch.sqrt(k / mass)
    c, s = torch.cos(w * h), torch.sin(w * h)
    slope = (f1 - f0) / h
    # exact_step: d' = c (d + f0/k) + s/w (v + slope/k) - f1/k;  v' = -w s (d + f0/k) + c (v + slope/k) - slope/k
    b1 = c * f0 / k + s / w * slope / k - f1 / k
    b2 = -w * s * f0 / k + c * slope / k - slope / k
    d, v = _scan_affine(c, s / w, -w * s, c, b1, b2)  # (B, S, n): the states at s = 1..S
    V = 0.5 * torch.sum(k * d * d + Mdiag[:, 1:] * v * v, dim=-1)  # (B, S)
    integral = motion.h * (torch.sum(V[:, :-1], dim=1) + 0.5 * V[:, -1])  # V(0) = 0
    return V[:, -1] + integral / motion.duration


def _scan_affine_matrix(Phi: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """States x_1..x_S (B, S, m) of x_{s+1} = Phi_s x_s + c_s from x_0 = 0 for Phi (B, S, m,
    m), c (B, S, m): the inclusive scan of the maps (Hillis-Steele doubling, as
    :func:`_scan_affine`)."""
    S = Phi.shape[1]
    off = 1
    while off < S:
        # map s after map s - off: Phi_s Phi_{s-off}, Phi_s c_{s-off} + c_s
        later, earlier = Phi[:, off:], Phi[:, :-off]
        c_new = (later @ c[:, :-off, :, None])[..., 0] + c[:, off:]
        Phi = torch.cat([Phi[:, :off], later @ earlier], dim=1)
        c = torch.cat([c[:, :off], c_new], dim=1)
        off *= 2
    return c


def _expm(X: torch.Tensor) -> torch.Tensor:
    """exp(X) for a batch X (..., m, m) by the kernel's algorithm
    (:func:`~flexarm_planner.physics.kernels.linalg.expm`): each matrix scaled by 2^-s to a 1-norm of
    at most 1/2, Taylor of degree 8, squared s times; cheaper than torch.linalg.matrix_exp
    with its gradient on 6 x 6 batches (figure: docs/history.md, "From code comments")."""
    norm = X.detach().abs().sum(dim=-2).amax(dim=-1)        # (...,) 1-norms
    sq = torch.clamp(torch.ceil(torch.log2(torch.clamp(norm, min=1e-300) / 0.5)), min=0.0)
    Y = X * torch.pow(0.5, sq)[..., None, None]
    eye = torch.eye(X.shape[-1], dtype=X.dtype).expand_as(X)
    E = eye
    for d in range(8, 0, -1):
        E = eye + (Y @ E) / d
    for r in range(int(sq.max().item()) if sq.numel() else 0):
        E = torch.where((sq > r)[..., None, None], E @ E, E)
    return E


def linearized_objective(arm: TorchArm, motion: Motion, eps: float = 1e-6) -> torch.Tensor:
    """J (eq. 53; V of eq. 43-45 with M_ii of the commanded configuration) of the coupled
    model linearised about ``motion``, M delta'' + G_omega delta' + (K + G_theta) delta =
    -tau (:func:`.reference.linearized_objective`, terms ``full``; G by forward differences
    of step ``eps``), (B,): per grid step the exact step of the model with its matrices
    frozen at the mean of the step's ends and the forcing u = M^-1 (-tau) linear between
    them, from delta = delta' = 0,
    the equations of :func:`~flexarm_planner.physics.kernels.linear_objective_kernel`
    (x(h) = Phi x(0) + P u0 + Q (u1 - u0) / h, Phi = exp(A h) of the balanced A, P = A^-1
    (Phi - I) E, Q = A^-1 (P - h E))."""
    th, om, al = motion.theta, motion.omega, motion.alpha  # (B, G, n)
    n = arm.n
    M, tau = rigid(arm, th, om, al)                        # (B, G, n, n), (B, G, n)
    eye = torch.eye(n, dtype=th.dtype)
    Gth, Gom = [], []
    for j in range(n):
        e = eps * eye[j]
        Gth.append((rigid(arm, th + e, om, al)[1] - tau) / eps)
        Gom.append((rigid(arm, th, om + e, al)[1] - tau) / eps)
    # [i, j] = d tau_i / d theta_j (+ k_i on the diagonal)
    Kx = torch.diag_embed(arm.k.expand_as(tau)) + torch.stack(Gth, dim=-1)
    Cx = torch.stack(Gom, dim=-1)
    u = torch.linalg.solve(M, -tau[..., None])[..., 0]    # (B, G, n)
    Mm, Km, Cm = (0.5 * (x[:, :-1] + x[:, 1:]) for x in (M, Kx, Cx))  # (B, S, n, n)
    h = motion.h[:, None, None, None]                      # (B, 1, 1, 1)
    BC = torch.linalg.solve(Mm, torch.cat([Km, Cm], dim=-1))  # [B | C] = M^-1 [Kx | Cx]
    Bm, Cc = BC[..., :n], BC[..., n:]
    # balance with sigma^2 = max B_ii (the similarity leaves exp's value unchanged)
    sigma = torch.sqrt(torch.diagonal(Bm, dim1=-2, dim2=-1).abs().amax(dim=-1)).detach()
    sg = sigma[..., None, None]
    Z = torch.zeros_like(Bm)
    I = eye.expand_as(Bm)
    X = torch.cat([torch.cat([Z, sg * h * I], dim=-1),
                   torch.cat([-Bm * h / sg, -Cc * h], dim=-1)], dim=-2)
    E = _expm(X)
    Pdd, Pdv, Pvd, Pvv = E[..., :n, :n], E[..., :n, n:] / sg, E[..., n:, :n] * sg, E[..., n:, n:]
    Phi = torch.cat([torch.cat([Pdd, Pdv], dim=-1), torch.cat([Pvd, Pvv], dim=-1)], dim=-2)

    Binv = torch.linalg.solve(Km, Mm)                      # B^-1 = Kx^-1 M, once

    def a_inverse(rd, rv):  # A^-1 [rd; rv] = [-B^-1 (rv + C rd); rd]
        return -Binv @ (rv + Cc @ rd), rd

    Pd, Pv = a_inverse(Pdv, Pvv - I)
    Qd, Qv = a_inverse(Pd, Pv - h * I)
    P = torch.cat([Pd, Pv], dim=-2)                         # (B, S, 2n, n)
    Q = torch.cat([Qd, Qv], dim=-2)
    u0, u1 = u[:, :-1, :, None], u[:, 1:, :, None]
    c = (P @ u0 + Q @ ((u1 - u0) / h))[..., 0]             # (B, S, 2n)
    x = _scan_affine_matrix(Phi, c)                        # (B, S, 2n): states at s = 1..S
    d, v = x[..., :n], x[..., n:]
    Mdiag = torch.diagonal(M[:, 1:], dim1=-2, dim2=-1)
    V = 0.5 * torch.sum(arm.k * d * d + Mdiag * v * v, dim=-1)  # (B, S)
    integral = motion.h * (torch.sum(V[:, :-1], dim=1) + 0.5 * V[:, -1])  # V(0) = 0
    return V[:, -1] + integral / motion.duration


def coupled_objective(arm: TorchArm, coeffs: torch.Tensor, duration: torch.Tensor,
                      steps: int) -> torch.Tensor:
    """J (eq. 43-45, 53, M_ii of the commanded configuration) of the coupled model
    M(phi) phi'' + c(phi, phi') = -K (phi - theta(t)) along the quintics coeffs (B, K, n, 6)
    over ``duration`` (B,) s: classical RK4 with ``steps`` equal steps from delta = 0, (B,)."""
    duration = duration.to(coeffs.dtype)
    half = sample_motion(coeffs, duration, steps, substeps=2)
    th = half.theta  # (B, 2S+1, n) commanded positions at the half steps
    k = arm.k
    h = (duration / steps)[:, None]
    zeros = torch.zeros_like(th[:, 0])

    def accel(phi, phid, theta):
        M, c = rigid(arm, phi, phid, zeros)
        return torch.linalg.solve(M, (-c - k * (phi - theta))[..., None])[..., 0]

    phi, phid = th[:, 0], half.omega[:, 0]
    Mdiag, _ = rigid(arm, th[:, ::2], half.omega[:, ::2], half.alpha[:, ::2], full_mass=False)
    Vs = []
    for s in range(steps):
        t0, tm, t1 = th[:, 2 * s], th[:, 2 * s + 1], th[:, 2 * s + 2]
        kp1, kv1 = phid, accel(phi, phid, t0)
        kp2 = phid + 0.5 * h * kv1
        kv2 = accel(phi + 0.5 * h * kp1, kp2, tm)
        kp3 = phid + 0.5 * h * kv2
        kv3 = accel(phi + 0.5 * h * kp2, kp3, tm)
        kp4 = phid + h * kv3
        kv4 = accel(phi + h * kp3, kp4, t1)
        phi = phi + h / 6.0 * (kp1 + 2.0 * kp2 + 2.0 * kp3 + kp4)
        phid = phid + h / 6.0 * (kv1 + 2.0 * kv2 + 2.0 * kv3 + kv4)
        d = phi - t1
        dv = phid - half.omega[:, 2 * s + 2]
        Vs.append(0.5 * torch.sum(k * d * d + Mdiag[:, s + 1] * dv * dv, dim=-1))
    V = torch.stack(Vs, dim=1)
    integral = (duration / steps) * (torch.sum(V[:, :-1], dim=1) + 0.5 * V[:, -1])
    return V[:, -1] + integral / duration


def motion_peaks(arm: TorchArm, motion: Motion) -> torch.Tensor:
    """Peak |velocity|, |acceleration| and |torque| (rigid inverse dynamics) per joint over the
    grid of ``motion``, (B, 3, n) (as :func:`flexarm_planner.physics.limits.motion_peaks` on
    its samples)."""
    _, tau = rigid(arm, motion.theta, motion.omega, motion.alpha, full_mass=False)
    return torch.stack([motion.omega.abs().amax(dim=1), motion.alpha.abs().amax(dim=1),
                        tau.abs().amax(dim=1)], dim=1)
