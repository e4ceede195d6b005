"""Input shapers (ZV, ZVD, EI): the industry's standard answer to residual vibration.

A peer baseline for the evaluation (issue 7), not part of the paper's method.

An input shaper is a sequence of impulses (A_k, t_k) with sum A_k = 1; convolving a command
with it cancels the residual vibration of a mode of frequency w (and damping zeta):

* ZV  (zero vibration):             A = [1, K] / (1 + K),               t = [0, T_d/2]
* ZVD (zero vibration + derivative): A = [1, 2K, K^2] / (1 + K)^2,      t = [0, T_d/2, T_d]

* EI  (extra-insensitive, tolerance V): A = [1 + V, 2 (1 - V), 1 + V] / 4, t = [0, T_d/2, T_d]
  (undamped, zeta = 0; damped: see :func:`ei_shaper`)

with K = exp(-zeta pi / sqrt(1 - zeta^2)), w_d = w sqrt(1 - zeta^2), T_d = 2 pi / w_d.
ZVD is also insensitive (to first order) to an error in w, at the price of twice the delay.
The residual vibration of a shaper on a mode (w, zeta), relative to an unshaped impulse given
at the time t_N of the last one (Singer & Seering 1990, :func:`residual_vibration`), is

    V(w) = exp(-zeta w t_N) |sum_k A_k exp(zeta w t_k) exp(i w_d t_k)|        (t_N the last t_k)

ZV and ZVD make V(w) = 0 at the design frequency; EI (Singhose, Seering & Singer 1994) instead
allows V(w) = V there (default 5 %), with dV/dw = 0, and places two zeros of V(w) either side,
which widens the band where V(w) <= V for the same delay as ZVD (undamped, V = 5 %: ZV
0.968-1.032, ZVD 0.856-1.144, EI 0.800-1.200 times the design frequency).

:func:`shaped_quintic` shapes the quintic (QC) baseline per joint: the quintic of joint j is
compressed to T_qc_j = T - L_j (L_j the length of that joint's shaper) and convolved with the
shaper, theta_j(t) = sum_k A_k q_j(t - t_k), so the shaped motion still ends at rest at T.
A sum of time-shifted quintics is piecewise quintic with breakpoints at every t_k and
t_k + T_qc_j, so the shaped command is represented *exactly* as a :class:`Trajectory` with
knots at the union of the breakpoints (positions, velocities and accelerations taken from the
sum); the compiled vibration model and simulator evaluate it like any other plan.

Frequency of joint j (:func:`first_mode_frequencies`): the paper model's decoupled frequency
w_j = sqrt(k_j / M_jj(theta)) (spec, Theorem 1: M_jj delta_j'' + k_j delta_j = -tau_j) at one
configuration.  The shaper is a time-invariant filter while M_jj changes along the move, so one
configuration must be chosen; :func:`shaped_quintic` uses the midpoint (start + goal) / 2 of
the move (where the arm is fastest and the forcing largest), and takes ``freqs`` to override.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Sequence

import numpy as np

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.request import as_state
from flexarm_planner.physics.trajectory import Trajectory

__all__ = ["Shaper", "zv_shaper", "zvd_shaper", "ei_shaper", "EI_VTOL", "residual_vibration",
           "make_shaper", "SHAPERS",
           "first_mode_frequencies", "shaped_quintic", "convolve", "DESIGNS", "shaped_knots", "ShaperTooLongError"]


class ShaperTooLongError(PlanningRequestError):
    """The shaper of some joint is at least as long as the requested motion."""


@dataclasses.dataclass(frozen=True)
class Shaper:
    """An impulse sequence: amplitudes (sum 1) at times (first 0, increasing), s."""

    amplitudes: np.ndarray
    times: np.ndarray
    kind: str = ""

    @property
    def length(self) -> float:
        """Delay the shaper adds (time of the last impulse), s."""
        return float(self.times[-1])

    def apply(self, f, t: np.ndarray) -> np.ndarray:
        """sum_k A_k f(t - t_k) for a function f of time (vectorised over t)."""
        t = np.asarray(t, dtype=float)
        return sum(a * np.asarray(f(t - tk)) for a, tk in zip(self.amplitudes, self.times))


def _damped(w: float, zeta: float) -> tuple[float, float]:
    if not (math.isfinite(w) and w > 0):
        raise ValueError(f"shaper frequency must be positive and finite, got {w} rad/s")
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"shaper damping ratio must be in [0, 1), got {zeta}")
    s = math.sqrt(1.0 - zeta * zeta)
    return w * s, math.exp(-zeta * math.pi / s)


def zv_shaper(w: float, zeta: float = 0.0) -> Shaper:
    """ZV shaper for a mode of natural frequency ``w`` (rad/s) and damping ratio ``zeta``."""
    wd, K = _damped(w, zeta)
    a = np.array([1.0, K]) / (1.0 + K)
    return Shaper(a, np.array([0.0, math.pi / wd]), "zv")


def zvd_shaper(w: float, zeta: float = 0.0) -> Shaper:
    """ZVD shaper for a mode of natural frequency ``w`` (rad/s) and damping ratio ``zeta``."""
    wd, K = _damped(w, zeta)
    a = np.array([1.0, 2.0 * K, K * K]) / (1.0 + K) ** 2
    return Shaper(a, np.array([0.0, math.pi / wd, 2.0 * math.pi / wd]), "zvd")


#: Default vibration tolerance V of the EI shaper (5 %, Singhose, Seering & Singer 1994).
EI_VTOL = 0.05


def _ei_residuals(x: np.ndarray, zeta: float, v_tol: float) -> list[float]:
    """The six EI conditions at design frequency 1 rad/s; x = (A1, A3, t2, t3, w_lo, w_hi)."""
    a1, a3, t2, t3, w_lo, w_hi = x
    A = np.array([a1, 1.0 - a1 - a3, a3])
    t = np.array([0.0, t2, t3])
    # V(w) = |sum_k A_k exp(w c_k)| with c_k = -zeta (t_N - t_k) + i sqrt(1 - zeta^2) t_k
    c = -zeta * (t3 - t) + 1j * math.sqrt(1.0 - zeta * zeta) * t
    e = A * np.exp(c)
    r, dr = e.sum(), (c * e).sum()
    r_lo, r_hi = (A * np.exp(w_lo * c)).sum(), (A * np.exp(w_hi * c)).sum()
    return [abs(r) - v_tol, (r.conjugate() * dr).real / abs(r),
            r_lo.real, r_lo.imag, r_hi.real, r_hi.imag]


@functools.lru_cache(maxsize=64)
def _ei_unit(zeta: float, v_tol: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Damped EI amplitudes and times for a design frequency of 1 rad/s (times scale as 1/w)."""
    from scipy.optimize import fsolve

    phi = math.acos(-(1.0 - v_tol) / (1.0 + v_tol))  # undamped zeros at w = phi/pi, 2 - phi/pi
    x = np.array([(1 + v_tol) / 4, (1 + v_tol) / 4, math.pi, 2 * math.pi,
                  phi / math.pi, 2.0 - phi / math.pi])
    # continuation in zeta from the undamped closed form, steps of at most 0.02
    for z in np.linspace(0.0, zeta, max(1, math.ceil(zeta / 0.02)) + 1)[1:]:
        x = fsolve(_ei_residuals, x, args=(float(z), v_tol), xtol=1e-13)
    a1, a3, t2, t3 = x[:4]
    A = (a1, 1.0 - a1 - a3, a3)
    if (max(abs(f) for f in _ei_residuals(x, zeta, v_tol)) > 1e-9 or min(A) <= 0.0
            or not 0.0 < t2 < t3):
        raise ValueError(f"EI shaper: no solution found for zeta = {zeta}, V = {v_tol}")
    return A, (0.0, float(t2), float(t3))


def ei_shaper(w: float, zeta: float = 0.0, v_tol: float = EI_VTOL) -> Shaper:
    """EI (extra-insensitive) shaper for a mode of natural frequency ``w`` (rad/s), damping
    ratio ``zeta`` and vibration tolerance ``v_tol`` (0 < V < 1, default 5 %).

    Three impulses (Singhose, Seering & Singer, "Residual vibration reduction using vector
    diagrams to generate shaping inputs", ASME J. Mech. Design 116, 1994), t_1 = 0 and
    sum A_k = 1, chosen so that the residual vibration V(w') of :func:`residual_vibration`
    (mode w', same zeta) has

    * V(w) = V and dV/dw'(w) = 0 at the design frequency (a local maximum of height V), and
    * V(w_lo) = V(w_hi) = 0 at two frequencies w_lo < w < w_hi.

    zeta = 0 (the paper's undamped arm, the case that matters here): the closed form
    A = [(1 + V)/4, (1 - V)/2, (1 + V)/4] at t = [0, T/2, T], T = 2 pi / w, one period; then
    V(w') = |(1 + V)/2 cos(pi w'/w) + (1 - V)/2| and V(w') <= V for
    |w'/w - 1| <= 1 - arccos((3V - 1)/(1 + V)) / pi (+-20.0 % at V = 5 %; ZVD: +-14.4 %).

    zeta > 0: the same six conditions solved exactly (``scipy.optimize.fsolve``, continuation
    in zeta from the closed form; unknowns A_1, A_3, t_2, t_3, w_lo, w_hi, done once per
    (zeta, V) at w = 1 and scaled, t ~ 1/w).  The amplitudes agree with Singhose's published
    curve fits (A_1 = 0.24968 + 0.24961 V + 0.80008 zeta + ..., Singhose, Derezinski & Singer,
    J. Guid. Control Dyn. 19, 1996) to about 1e-3 for zeta <= 0.2 at V = 5 %; t_3 is slightly
    under T_d (0.998 T_d at zeta = 0.05).  Raises ValueError where no solution is found
    (zeta above about 0.5 at V = 5 %).
    """
    wd, _ = _damped(w, zeta)
    if not (math.isfinite(v_tol) and 0.0 < v_tol < 1.0):
        raise ValueError(f"EI vibration tolerance must be in (0, 1), got {v_tol}")
    if zeta == 0.0:
        v = float(v_tol)
        return Shaper(np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0, (1.0 + v) / 4.0]),
                      np.array([0.0, math.pi / wd, 2.0 * math.pi / wd]), "ei")
    A, t = _ei_unit(float(zeta), float(v_tol))
    return Shaper(np.array(A), np.array(t) / w, "ei")


def residual_vibration(shaper: Shaper, w, zeta: float = 0.0) -> np.ndarray:
    """Residual vibration of ``shaper`` on a mode (``w`` rad/s, array or scalar, damping
    ``zeta``) (Singer & Seering, "Preshaping command inputs to reduce system vibration", ASME J.
    Dyn. Syst. Meas. Control 112, 1990):
    V(w) = exp(-zeta w t_N) |sum_k A_k exp(zeta w t_k) exp(i w sqrt(1 - zeta^2) t_k)|,
    the amplitude of the residual oscillation after the last impulse (t_N) relative to that of
    an unshaped unit impulse (or step) given at t_N; undamped, simply shaped / unshaped."""
    w = np.asarray(w, dtype=float)[..., None]
    t = shaper.times
    c = -zeta * (t[-1] - t) + 1j * math.sqrt(1.0 - zeta * zeta) * t
    return np.abs(np.sum(shaper.amplitudes * np.exp(w * c), axis=-1))


SHAPERS = {"zv": zv_shaper, "zvd": zvd_shaper, "ei": ei_shaper}


def convolve(a: Shaper, b: Shaper) -> Shaper:
    """The shaper equivalent to applying ``a`` then ``b`` (cancels both design modes).

    Impulses at equal times (within 1e-12 s) are merged."""
    amps = np.outer(a.amplitudes, b.amplitudes).ravel()
    times = np.add.outer(a.times, b.times).ravel()
    order = np.argsort(times, kind="stable")
    amps, times = amps[order], times[order]
    out_t, out_a = [times[0]], [amps[0]]
    for t, x in zip(times[1:], amps[1:]):
        if t - out_t[-1] <= 1e-12:
            out_a[-1] += x
        else:
            out_t.append(t)
            out_a.append(x)
    kind = a.kind if a.kind == b.kind else f"{a.kind}*{b.kind}"
    return Shaper(np.array(out_a), np.array(out_t), kind)


def make_shaper(kind: str, w: float, zeta: float = 0.0) -> Shaper:
    try:
        return SHAPERS[kind](w, zeta)
    except KeyError:
        raise ValueError(f"unknown shaper {kind!r}; choose one of {', '.join(SHAPERS)}") from None


def first_mode_frequencies(arm: ArmParameters, theta: Sequence[float] | np.ndarray) -> np.ndarray:
    """Decoupled first-mode frequency of each joint, w_j = sqrt(k_j / M_jj(theta)), rad/s, (n,)."""
    M = mass_matrix(arm, np.asarray(theta, dtype=float))
    return np.sqrt(arm.stiffness / np.diagonal(M))


def _rest_positions(value, n: int, name: str) -> np.ndarray:
    """The positions (n,) of a rest state given as :func:`as_state` reads it."""
    state = as_state(value, n, name)
    if np.any(state[:, 1:] != 0.0):
        raise PlanningRequestError(f"{name}: shaped quintics are rest-to-rest; velocity and "
                                   "acceleration must be zero")
    return state[:, 0]


def shaped_knots(start: np.ndarray, goal: np.ndarray, duration: float,
                 shapers: Sequence[Shaper]) -> tuple[np.ndarray, np.ndarray]:
    """Exact piecewise-quintic knots of the per-joint shaped quintic.

    Returns (knot_times (K+1,), knots (K+1, n, 3)).  Joint j: the rest-to-rest quintic from
    start_j to goal_j over T - L_j convolved with ``shapers[j]``."""
    n = len(shapers)
    T = float(duration)
    breaks = {0.0, T}
    per_joint = []
    for j, sh in enumerate(shapers):
        T_qc = T - sh.length
        if not T_qc > 0.0:
            raise ShaperTooLongError(
                f"the {sh.kind or 'input'} shaper of joint {j + 1} lasts {sh.length:.4g} s, "
                f"not shorter than the motion ({T:.4g} s): no room for the quintic; "
                "lengthen the motion or use a shorter shaper")
        per_joint.append(qc_trajectory(np.array([[start[j], 0.0, 0.0]]),
                                       np.array([[goal[j], 0.0, 0.0]]), T_qc))
        for tk in sh.times:
            breaks.add(float(tk))
            breaks.add(float(tk) + T_qc)
    times = np.array(sorted(breaks))
    # merge breakpoints closer than 1 ns (equal up to rounding)
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    times = times[keep]
    times[-1] = T
    knots = np.zeros((times.size, n, 3))
    for j, (sh, q) in enumerate(zip(shapers, per_joint)):
        for a, tk in zip(sh.amplitudes, sh.times):
            p, v, acc = q.at_time(times - tk)
            knots[:, j, 0] += a * p[:, 0]
            knots[:, j, 1] += a * v[:, 0]
            knots[:, j, 2] += a * acc[:, 0]
    # exact ends (sum of amplitudes is 1 up to rounding)
    knots[0, :, 0], knots[-1, :, 0] = start, goal
    knots[0, :, 1:] = 0.0
    knots[-1, :, 1:] = 0.0
    return times, knots


#: How the per-joint modes are shaped (see :func:`shaped_quintic`).
DESIGNS = ("per_joint", "multimode")


def shaped_quintic(start, goal, duration: float, freqs: Sequence[float] | np.ndarray | None = None,
                   kind: str = "zv", *, zeta: float | Sequence[float] = 0.0,
                   design: str = "per_joint",
                   arm: ArmParameters | None = None,
                   joint_names: Sequence[str] | None = None) -> Trajectory:
    """The QC quintic shaped per joint with a ZV, ZVD or EI shaper, ending at rest at ``duration``.

    Args:
        start, goal: (n,) positions (or (n, 3) rest states).
        freqs: (n,) design frequency per joint, rad/s.  None: the decoupled first-mode
            frequency of ``arm`` at the midpoint configuration (start + goal) / 2.
        kind: 'zv', 'zvd' or 'ei' (:data:`SHAPERS`; EI with its default tolerance
            :data:`EI_VTOL`).
        zeta: damping ratio per joint (or one for all); 0 for the paper's undamped arm.
        design: 'per_joint' (default): joint j is shaped with the shaper of its own mode w_j.
            'multimode': every joint is shaped with the convolution of all n shapers, so each
            joint's command is free of every mode frequency.  In the arm the torque on joint i
            contains the accelerations of all joints (tau = M theta'' + c), so with per-joint
            shaping the mode of joint 1 is still excited by joints 2..n, shaped for other
            frequencies; the multimode shaper is the textbook fix, at the price of a delay equal
            to the sum of the n shaper lengths.
    Raises:
        ShaperTooLongError: a joint's shaper is not shorter than ``duration``.
    """
    if freqs is None:
        if arm is None:
            raise ValueError("shaped_quintic: give freqs or arm")
        n = arm.n
    else:
        freqs = np.atleast_1d(np.asarray(freqs, dtype=float))
        n = freqs.size
    s = _rest_positions(start, n, "start")
    g = _rest_positions(goal, n, "goal")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive, got {duration}")
    if freqs is None:
        freqs = first_mode_frequencies(arm, 0.5 * (s + g))
    z = np.broadcast_to(np.asarray(zeta, dtype=float), (n,))
    shapers = [make_shaper(kind, float(w), float(zj)) for w, zj in zip(freqs, z)]
    if design == "multimode":
        common = shapers[0]
        for sh in shapers[1:]:
            common = convolve(common, sh)
        shapers = [common] * n
    elif design != "per_joint":
        raise ValueError(f"unknown shaper design {design!r}; choose one of {', '.join(DESIGNS)}")
    times, knots = shaped_knots(s, g, duration, shapers)
    names = joint_names if joint_names is not None else (
        list(arm.joint_names) if arm is not None else None)
    return Trajectory(times, knots, names)
