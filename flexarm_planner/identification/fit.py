"""Fit the springs (stiffness and damping ratio of each) of the coupled model to a recording.

In a hold the commanded arm stands still at theta_h and the links vibrate freely.  Linearised
about the pose (deflections are milliradians, so the neglected terms are of relative size
|delta|), the coupled model is

    M(theta_h) delta'' + C delta' + K delta = 0,     K = diag(k), C = diag(c)

Multiplying by a window psi(t) = sin^4(pi (t - t0) / w) that vanishes with its first two
derivatives at both ends and integrating by parts moves every derivative onto psi (the
modulating-function method), so no measured signal is differentiated:

    M(theta_h) int(psi'' delta) - C int(psi' delta) + K int(psi delta) = 0      (one per window)

Row i of each window involves only k_i and c_i: the equations are linear in (k, c) and
decouple spring by spring (ordinary least squares per spring, standard errors from its
residuals).  The masses, lengths and centroids are the nominal arm's: free vibration
determines the springs relative to the inertia only (scaling M and K together leaves the
equations unchanged).

The payload.  When the recording carries the joint torques tau = K delta + C delta' (what the
motors supply, ``JointState.effort``), the same windows give the inertia's absolute scale:

    M(theta_h; m_p) int(psi'' delta) + int(psi tau) = 0                 (one per window)

which involves no spring at all.  M is the mass matrix with a tip payload m_p lumped with the
last link (:meth:`ArmParameters.effective_masses`); m_p is the one unknown, fitted by a bounded
scalar least squares, its standard error from the residuals.  The springs are then fitted with
that payload.  What the fit reads and refuses is in :func:`identify`.  Pure: no ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from flexarm_planner.errors import ConfigurationError
from flexarm_planner.identification.excitation import modal_frequencies
from flexarm_planner.identification.recording import Recording
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import damping_scale, mass_matrix

__all__ = ["FitSettings", "IdentificationOutcome", "IdentificationError", "IdentificationResult",
           "identify", "free_vibration_windows"]


class IdentificationOutcome(enum.Enum):
    """Why a recording was refused, or that it was identified."""
    IDENTIFIED = "identified"
    TOO_SHORT = "too short"
    UNDERSAMPLED = "undersampled"
    SATURATED = "saturated"
    NOT_EXCITED = "mode not excited"
    UNDETERMINED = "parameter not determined"
    WRONG_ARM = "recording of another arm"


class IdentificationError(ConfigurationError):
    """A recording that cannot determine the parameters; ``outcome`` says which check failed
    and the message what is missing."""

    def __init__(self, outcome: IdentificationOutcome, message: str):
        super().__init__(message)
        self.outcome = outcome


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """What is fitted and what a recording must give.

    Attributes:
        fit_damping: fit a damping ratio per spring (else the damping is left out of the fit).
        fit_payload: fit the tip payload from the joint torques: None (default) when the
            recording carries them, True requires them (a recording without is refused),
            False keeps the nominal arm's payload.
        max_payload: the largest payload searched, in masses of the last link; a fit at this
            bound is refused.
        max_payload_error: a payload whose standard error exceeds this many masses of the
            last link is not determined (the recording is refused).
        window_periods: width of the windows, in periods of each mode of the nominal arm.
        min_free_vibration_periods: free vibration needed, in periods of the slowest mode.
        min_windows: windows needed per fitted parameter of a spring.
        max_relative_error: a stiffness whose relative standard error exceeds this is
            not determined (the recording is refused).
        min_mode_share: a mode of the nominal arm whose share of the modal energy in the holds
            is below this was not excited.
        sample_rate_margin: the sample rate must exceed this many times the fastest mode of
            an arm up to 50 % stiffer than the nominal one.
    """
    fit_damping: bool = True
    fit_payload: bool | None = None
    max_payload: float = 5.0
    max_payload_error: float = 0.01
    window_periods: float = 2.0
    min_free_vibration_periods: float = 10.0
    min_windows: int = 5
    max_relative_error: float = 0.02
    min_mode_share: float = 1e-6
    sample_rate_margin: float = 2.5


@dataclasses.dataclass(frozen=True)
class IdentificationResult:
    """The identified arm and how well the recording determined it.

    Attributes:
        arm: the nominal arm with the fitted stiffness (``stiffness``), damping ratios and
            (when fitted) payload.
        stiffness_std: (n,) standard errors of k, N m/rad.
        damping_ratio_std: (n,) standard errors of the damping ratios (None: not fitted).
        payload_std: standard error of the payload, kg (None: not fitted, the nominal arm's).
        residual: RMS of the weighted equation error relative to the RMS of its inertia term
            (0 = the linearised model explains the recording exactly).
        windows: windows used.
        free_vibration: time of free vibration in the recording, s.
    """
    arm: ArmParameters
    stiffness_std: np.ndarray
    damping_ratio_std: np.ndarray | None
    residual: float
    windows: int
    free_vibration: float
    payload_std: float | None = None


@dataclasses.dataclass(frozen=True)
class _Windows:
    pose: np.ndarray     # (W, n) theta of the hold of each window
    inertia: np.ndarray  # (W, n) int psi'' delta
    rate: np.ndarray     # (W, n) int psi' delta
    stiff: np.ndarray    # (W, n) int psi delta
    weight: np.ndarray   # (W,) 1 / ||psi''||: the equations' noise is that of int psi'' delta
    torque: np.ndarray | None = None  # (W, n) int psi tau (None: no efforts recorded)


def _holds(rec: Recording, tol: float = 1e-9) -> list[tuple[int, int]]:
    """(first, last) sample indices of the runs in which the commanded arm stands still."""
    still = np.all(np.abs(np.diff(rec.theta, axis=0)) <= tol, axis=1)
    runs, start = [], None
    for k, s in enumerate(still):
        if s and start is None:
            start = k
        elif not s and start is not None:
            runs.append((start, k))
            start = None
    if start is not None:
        runs.append((start, len(still)))
    return [(a, b) for a, b in runs if b - a >= 4]


def free_vibration_windows(rec: Recording, widths: np.ndarray) -> tuple[_Windows, float]:
    """The window integrals of every hold of ``rec`` for each width in ``widths`` (s), and
    the recording's total time of free vibration (s)."""
    rows: list[tuple] = []
    free = 0.0
    # a window over a gap in the samples (messages lost on the way) is left out
    gap = 3.0 * float(np.median(np.diff(rec.t))) if rec.t.size > 1 else np.inf
    for a, b in _holds(rec):
        raw_t, raw_d = rec.t[a:b + 1], rec.deflection[a:b + 1]
        if rec.effort is not None:  # resampled with the deflections, as two more channels
            raw_d = np.concatenate([raw_d, rec.effort[a:b + 1]], axis=1)
        free += raw_t[-1] - raw_t[0]
        # Samples that come over a network are not evenly spaced (a late timer, a lost
        # message): the hold is resampled by a cubic spline onto an even grid at half the
        # median spacing, so that the quadrature below does not depend on the spacing.
        step = 0.5 * float(np.median(np.diff(raw_t)))
        t = raw_t[0] + step * np.arange(int((raw_t[-1] - raw_t[0]) / step) + 1)
        d = CubicSpline(raw_t, raw_d, axis=0)(t)
        for w in widths:
            for j in range(int((t[-1] - t[0]) // w)):
                t0 = t[0] + j * w
                sel = (t >= t0) & (t <= t0 + w)
                inside = (raw_t >= t0) & (raw_t <= t0 + w)
                if np.count_nonzero(inside) < 8 or np.max(np.diff(raw_t[inside])) > gap:
                    continue
                s = np.pi * (t[sel] - t0) / w
                sn, cs = np.sin(s), np.cos(s)
                psi = sn ** 4
                dpsi = 4.0 * sn ** 3 * cs * (np.pi / w)
                ddpsi = (12.0 * sn ** 2 * cs ** 2 - 4.0 * sn ** 4) * (np.pi / w) ** 2
                n = rec.n_joints
                ts, ds, es = t[sel], d[sel, :n], d[sel, n:]
                rows.append((rec.theta[a], np.trapezoid(ddpsi[:, None] * ds, ts, axis=0),
                             np.trapezoid(dpsi[:, None] * ds, ts, axis=0),
                             np.trapezoid(psi[:, None] * ds, ts, axis=0),
                             1.0 / np.sqrt(np.trapezoid(ddpsi ** 2, ts)),
                             np.trapezoid(psi[:, None] * es, ts, axis=0)))
    n = rec.n_joints
    if not rows:
        empty = np.empty((0, n))
        return _Windows(empty, empty, empty, empty, np.empty(0),
                        None if rec.effort is None else empty), free
    cols = [np.array(c) for c in zip(*rows)]
    return _Windows(*cols[:5], torque=None if rec.effort is None else cols[5]), free


def _fit_payload(nominal: ArmParameters, win: _Windows,
                 settings: FitSettings) -> tuple[float, float]:
    """The tip payload (kg) that best explains the joint torques of the windows, and its
    standard error: least squares of M(theta_h; m_p) int(psi'' delta) + int(psi tau) = 0."""
    poses, inverse = np.unique(win.pose, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    # rows weighted as the stiffness fit's, by the nominal inertia: 1 / (||psi''|| M_ii)
    wgt = win.weight[:, None] / np.einsum("wii->wi", mass_matrix(nominal, poses)[inverse])

    def residual(payload: float) -> np.ndarray:
        M = mass_matrix(dataclasses.replace(nominal, payload=payload), poses)[inverse]
        return ((np.einsum("wij,wj->wi", M, win.inertia) + win.torque) * wgt).ravel()

    upper = settings.max_payload * float(nominal.masses[-1])
    best = minimize_scalar(lambda p: float(np.sum(residual(p) ** 2)), bounds=(0.0, upper),
                           method="bounded", options={"xatol": 1e-6 * upper})
    payload = float(best.x)
    if payload > 0.999 * upper:
        raise IdentificationError(
            IdentificationOutcome.UNDETERMINED,
            f"the payload fit went to its bound of {upper:.4g} kg ({settings.max_payload:g} "
            f"masses of the last link): the joint torques do not match the arm file's masses "
            f"(check its masses, or that effort is the joint torque in N m)")
    r = residual(payload)
    h = 1e-4 * float(nominal.masses[-1])
    jac = (residual(payload + h) - r) / h
    s2 = float(r @ r) / max(r.size - 1, 1)
    std = float(np.sqrt(s2 / max(float(jac @ jac), 1e-300)))
    return payload, std


def _design(arm: ArmParameters, win: _Windows, fit_damping: bool):
    """Per spring i: regressors X_i (W, p), right-hand side y_i (W,), both weighted."""
    poses, inverse = np.unique(win.pose, axis=0, return_inverse=True)
    M = mass_matrix(arm, poses)[inverse.ravel()]            # (W, n, n)
    inertia = np.einsum("wij,wj->wi", M, win.inertia)       # (W, n): M int psi'' delta
    wgt = win.weight[:, None] / np.einsum("wii->wi", M)     # per row 1 / (||psi''|| M_ii)
    X = [win.stiff * wgt] + ([-win.rate * wgt] if fit_damping else [])
    return np.stack(X, axis=-1), -inertia * wgt, inertia * wgt   # (W, n, p), (W, n), (W, n)


def _solve(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares per spring: params (n, p) and the total residual sum of squares."""
    n = y.shape[1]
    params = np.empty((n, X.shape[2]))
    rss = 0.0
    for i in range(n):
        sol, *_ = np.linalg.lstsq(X[:, i], y[:, i], rcond=None)
        params[i] = sol
        rss += float(np.sum((X[:, i] @ sol - y[:, i]) ** 2))
    return params, rss


def _check_sampling(nominal: ArmParameters, rec: Recording, settings: FitSettings) -> None:
    stiffer = nominal.scaled(stiffness_factor=1.5)
    poses = rec.theta[::max(1, len(rec.t) // 50)]  # 50 poses along the recording
    fastest = max(modal_frequencies(stiffer, th)[-1] for th in poses)
    need = settings.sample_rate_margin * fastest
    if rec.sample_rate < need:
        raise IdentificationError(
            IdentificationOutcome.UNDERSAMPLED,
            f"the recording is sampled at {rec.sample_rate:.0f} Hz, too slow for the arm's "
            f"fastest mode (up to {fastest:.0f} Hz): record at {need:.0f} Hz or more (the "
            f"simulator's publish_rate)")
    for i in range(rec.n_joints):
        d = np.abs(rec.deflection[:, i])
        peak = d.max()
        at_peak = d >= peak * (1.0 - 1e-12)
        if peak > 0 and np.any(at_peak[:-2] & at_peak[1:-1] & at_peak[2:]):
            raise IdentificationError(
                IdentificationOutcome.SATURATED,
                f"the deflection of joint {i + 1} is saturated: it stays at its peak "
                f"{peak:.6g} rad for consecutive samples (a clipped sensor); lower the "
                f"excitation amplitude or widen the sensor's range")


def _check_modes(nominal: ArmParameters, rec: Recording, settings: FitSettings) -> None:
    energy = np.zeros(nominal.n)
    for a, b in _holds(rec):
        M = mass_matrix(nominal, rec.theta[a])
        w2, phi = np.linalg.eig(np.linalg.solve(M, np.diag(nominal.stiffness)))
        order = np.argsort(w2.real)
        w2, phi = w2.real[order], phi.real[:, order]
        q = np.linalg.solve(phi, rec.deflection[a:b + 1].T)          # (n, samples)
        modal_mass = np.einsum("ij,ik,kj->j", phi, M, phi)
        energy += 0.5 * w2 * modal_mass * np.mean(q ** 2, axis=1)
    share = energy / max(energy.sum(), 1e-300)
    f = modal_frequencies(nominal, rec.theta[0])
    for j in np.nonzero(share < settings.min_mode_share)[0]:
        raise IdentificationError(
            IdentificationOutcome.NOT_EXCITED,
            f"mode {j + 1} of the arm (about {f[j]:.3g} Hz) is not excited: it carries "
            f"{share[j]:.1e} of the vibration energy in the holds; use an excitation with "
            f"shorter moves of every joint (flexarm identify's default)")


def identify(nominal: ArmParameters, recording: Recording,
             settings: FitSettings = FitSettings()) -> IdentificationResult:
    """Fit the springs of ``nominal`` (and, per ``settings``, damping ratios) to ``recording``.

    The nominal arm gives everything that is not fitted (lengths, masses, centroids, limits)
    and the starting scale of the checks (its modes).  The recording's holds (samples in which
    the commanded arm stands still) are what is fitted.

    Raises:
        IdentificationError: the recording is for another arm (WRONG_ARM), sampled too slowly
            for the fastest mode (UNDERSAMPLED), clipped (SATURATED), has too little free
            vibration (TOO_SHORT), leaves a mode unexcited (NOT_EXCITED), or determines a
            parameter only loosely (UNDETERMINED); the message says what is missing.
    """
    if recording.n_joints != nominal.n:
        raise IdentificationError(IdentificationOutcome.WRONG_ARM,
                                  f"the recording has {recording.n_joints} joints, the arm "
                                  f"{nominal.n}")
    _check_sampling(nominal, recording, settings)
    f = modal_frequencies(nominal, recording.theta[0])
    widths = settings.window_periods / f
    win, free = free_vibration_windows(recording, widths)
    p_spring = 2 if settings.fit_damping else 1
    need_time = settings.min_free_vibration_periods / f[0]
    need_windows = settings.min_windows * p_spring
    if free < need_time or win.weight.size < need_windows:
        raise IdentificationError(
            IdentificationOutcome.TOO_SHORT,
            f"the recording holds {free:.2f} s of free vibration in {win.weight.size} windows; "
            f"at least {need_time:.2f} s ({settings.min_free_vibration_periods:g} periods of "
            f"the slowest mode, {f[0]:.3g} Hz) and {need_windows} windows are needed: record "
            f"the whole excitation, holds included")
    _check_modes(nominal, recording, settings)

    payload_std = None
    fit_payload = (recording.effort is not None if settings.fit_payload is None
                   else settings.fit_payload)
    if fit_payload:
        if win.torque is None:
            raise IdentificationError(
                IdentificationOutcome.UNDETERMINED,
                "the payload cannot be fitted: the recording has no joint torques (the "
                "arm's JointState.effort); record them, or keep the arm file's payload")
        payload, payload_std = _fit_payload(nominal, win, settings)
        limit = settings.max_payload_error * float(nominal.masses[-1])
        if payload_std > limit:
            raise IdentificationError(
                IdentificationOutcome.UNDETERMINED,
                f"the payload is not determined: standard error {payload_std:.3g} kg (at "
                f"most {limit:.3g} kg, {settings.max_payload_error:g} of the last link's "
                f"mass); record longer holds or a larger excitation")
        nominal = dataclasses.replace(nominal, payload=payload)

    X, y, inertia = _design(nominal, win, settings.fit_damping)
    params, rss = _solve(X, y)
    k = params[:, 0]
    c = params[:, 1] if settings.fit_damping else np.zeros(nominal.n)
    W, n = y.shape
    k_std, c_std = np.empty(n), np.empty(n)
    for i in range(n):  # ordinary least squares per spring: s^2 (X^T X)^-1
        r = X[:, i] @ params[i] - y[:, i]
        s2 = float(r @ r) / max(W - p_spring, 1)
        std = np.sqrt(np.maximum(np.diag(s2 * np.linalg.pinv(X[:, i].T @ X[:, i])), 0.0))
        k_std[i] = std[0]
        c_std[i] = std[1] if settings.fit_damping else 0.0
    if np.any(k <= 0):
        i = int(np.argmin(k))
        raise IdentificationError(IdentificationOutcome.UNDETERMINED,
                                  f"the fit gives spring {i + 1} a non-positive stiffness "
                                  f"({k[i]:.4g} N m/rad): the recording does not determine it")
    fitted = dataclasses.replace(nominal, stiffness_override=tuple(float(v) for v in k),
                                 damping_ratios=None)
    zeta = zeta_std = None
    if settings.fit_damping:
        unit = damping_scale(fitted)  # c = zeta * unit
        zeta = np.clip(c / unit, 0.0, 0.999)
        zeta_std = c_std / unit
        fitted = dataclasses.replace(fitted, damping_ratios=tuple(float(z) for z in zeta))
    rel = k_std / k
    for i in np.nonzero(rel > settings.max_relative_error)[0]:
        raise IdentificationError(
            IdentificationOutcome.UNDETERMINED,
            f"the stiffness of spring {i + 1} is not determined: relative standard error "
            f"{100 * rel[i]:.1f} % (at most {100 * settings.max_relative_error:g} %); excite "
            f"joint {i + 1} more (a larger amplitude) or record longer holds")
    residual = float(np.sqrt(rss / max(np.sum(inertia ** 2), 1e-300)))
    return IdentificationResult(fitted, k_std, zeta_std, residual,
                                int(win.weight.size), float(free), payload_std)

