"""One planning API over the three methods: ``qc``, ``pso`` and ``bpnn``.

    planner = Planner(arm, model="models/default.npz")
    result = planner.plan(start, goal, duration=1.0, method="bpnn")
    result.trajectory.at_time(0.5); result.objective; result.objective_qc; result.warnings

Requests are checked by :func:`validate_request`, a pure function with one
precise message per failure (raised as :class:`PlanningRequestError`).

Out-of-domain policy for ``bpnn``: a request outside the model's training
domain is never answered with a silent extrapolation.  The planner falls back
to a short PSO search seeded with the network's prediction (settings
``fallback_pso``) and says so in ``warnings``.

Whatever the method, the plan is never worse than QC under the model and never
leaves the joint limits: a correction (via-points - X0) that fails either is
scaled towards X0 (by 0.5, then 0.25) and only then replaced by the QC
trajectory, each time with a warning.  For ``bpnn`` the network's correction,
three quarters and half of it and the corrections of the nearest database exemplars
are always scored (one compiled call with QC) and the best is answered, no warning.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
from numba import njit

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.planning.bpnn import BpnnModel, motion_scale
from flexarm_planner.planning.pso import LIMIT_CHECK_SAMPLES, PsoSettings, _excursion_kernel, pso_search
from flexarm_planner.planning.qc import qc_trajectory, x0_via_points
from flexarm_planner.physics.trajectory import Trajectory, _quintic_kernel, via_point_times
from flexarm_planner.physics.vibration import _EMPTY2, _EMPTY3, _paper_kernel, n_steps

__all__ = ["METHODS", "PlanningRequestError", "PlanResult", "Planner", "validate_request",
           "as_state"]

METHODS = ("qc", "pso", "bpnn")

#: Shortest and longest motion the planner accepts, s.
MIN_DURATION = 0.05
MAX_DURATION = 60.0


class PlanningRequestError(ValueError):
    """A request the planner refuses; the message says what is wrong."""


def as_state(value: Sequence[float] | np.ndarray, n: int, name: str) -> np.ndarray:
    """(n,) positions (at rest) or (n, 3) (theta, omega, alpha) -> (n, 3) float array."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningRequestError(f"{name}: expected numbers, got {value!r}") from None
    if a.shape == (n,):
        state = np.zeros((n, 3))
        state[:, 0] = a
        return state
    if a.shape != (n, 3):
        raise PlanningRequestError(
            f"{name}: expected {n} joint positions (or {n} x (position, velocity, acceleration)), "
            f"got shape {a.shape}")
    return a


@functools.lru_cache(maxsize=64)
def _duration_constants(duration: float, n_via: int, dt: float
                        ) -> tuple[np.ndarray, float, int, np.ndarray]:
    """Knot times (N+2,), objective step h and step count, and the joint-limit check's local
    sample times (LIMIT_CHECK_SAMPLES,) of a plan of ``duration`` s: the same values as
    ``via_point_times``, ``batch_arguments`` and ``limit_violation`` use."""
    times = np.ascontiguousarray(via_point_times(0.0, duration, n_via))
    steps = n_steps(times[-1] - times[0], dt)
    tau = np.linspace(0.0, duration / (n_via + 1), LIMIT_CHECK_SAMPLES)
    for a in (times, tau):
        a.setflags(write=False)
    return times, (times[-1] - times[0]) / steps, steps, tau


@njit(cache=True, nogil=True)
def _score_kernel(start, goal, x0, via_sets, times, h, steps, l, m, lg, k, tau, lower, upper,
                  J, excursion, knots, coeffs, empty2, empty3):
    """J (C+1,) of X0 and of the C via-point sets (C, N, n, 3) between start and goal (n, 3),
    and the joint-limit excursion (C,) of each set: knots (C+1, N+2, n, 3), quintic
    coefficients (C+1, N+1, n, 6; eq. 49-50), the paper's model (eq. 53) and the limit check
    in one compiled call."""
    C, N = via_sets.shape[0], x0.shape[0]
    for b in range(C + 1):
        knots[b, 0] = start
        knots[b, N + 1] = goal
        for v in range(N):
            knots[b, v + 1] = x0[v] if b == 0 else via_sets[b - 1, v]
    seg = np.empty(N + 1)
    for s in range(N + 1):
        seg[s] = times[s + 1] - times[s]  # np.diff(times), as Trajectory computes it
    _quintic_kernel(seg, knots, coeffs)
    _paper_kernel(times, coeffs, times[0], h, steps, l, m, lg, k, J, False,
                  empty2, empty3, empty3, empty3, empty3)
    if C > 0:
        _excursion_kernel(coeffs[1:], tau, lower, upper, excursion)


def validate_request(arm: ArmParameters, start, goal, duration, method: str,
                     joint_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Check a planning request; return (start (n, 3), goal (n, 3), duration).

    Raises PlanningRequestError with one precise message per failure."""
    n = arm.n
    if method not in METHODS:
        raise PlanningRequestError(f"method {method!r} is unknown; choose one of {', '.join(METHODS)}")
    if joint_names is not None and len(joint_names) > 0:
        names = list(joint_names)
        if len(names) != n:
            raise PlanningRequestError(f"joint_names: expected {n} joints {list(arm.joint_names)}, "
                                       f"got {len(names)} {names}")
        if names != list(arm.joint_names):
            raise PlanningRequestError(f"joint_names: expected {list(arm.joint_names)} in this "
                                       f"order, got {names}")
    s = as_state(start, n, "start")
    g = as_state(goal, n, "goal")
    for name, st in (("start", s), ("goal", g)):
        if not np.all(np.isfinite(st)):
            j, c = (int(x[0]) for x in np.nonzero(~np.isfinite(st)))
            comp = ("position", "velocity", "acceleration")[c]
            raise PlanningRequestError(f"{name} {comp} of joint {j + 1} ({arm.joint_names[j]}) is "
                                       f"not a finite number: {st[j, c]}")
        out = (st[:, 0] < arm.lower) | (st[:, 0] > arm.upper)
        if out.any():
            j = int(np.argmax(out))
            raise PlanningRequestError(
                f"{name} position of joint {j + 1} ({arm.joint_names[j]}) = {st[j, 0]:.6g} rad is "
                f"outside the joint limits [{arm.lower[j]:.6g}, {arm.upper[j]:.6g}]")
    try:
        T = float(duration)
    except (TypeError, ValueError):
        raise PlanningRequestError(f"duration: expected a number of seconds, got {duration!r}") from None
    if not math.isfinite(T):
        raise PlanningRequestError(f"duration must be a finite number of seconds, got {duration}")
    if T <= 0:
        raise PlanningRequestError(f"duration must be positive, got {T:g} s")
    if not MIN_DURATION <= T <= MAX_DURATION:
        raise PlanningRequestError(f"duration {T:g} s is outside [{MIN_DURATION:g}, "
                                   f"{MAX_DURATION:g}] s")
    return s, g, T


@dataclasses.dataclass
class PlanResult:
    """A planned trajectory and its predicted vibration (paper model, at the planner's ``dt``)."""

    trajectory: Trajectory
    objective: float
    objective_qc: float
    method: str
    planning_time: float
    warnings: list[str]
    #: which candidate was kept: "qc", "pso", "network" (the BPNN's correction), each with a
    #: scale if scaled down ("network x0.75"), or "exemplar k" (the k-th nearest database
    #: request's correction, :meth:`BpnnModel.exemplar_via_points`)
    candidate: str = ""

    @property
    def suppression(self) -> float:
        return 1.0 - self.objective / self.objective_qc if self.objective_qc > 0 else 0.0

    def to_dict(self) -> dict:
        """The trajectory JSON plus objective, objective_qc, method, planning_time, warnings,
        candidate."""
        d = self.trajectory.to_dict()
        d.update(objective=self.objective, objective_qc=self.objective_qc, method=self.method,
                 planning_time=self.planning_time, warnings=list(self.warnings),
                 candidate=self.candidate)
        return d


class Planner:
    """Plans trajectories for one arm.

    Args:
        arm: the arm the plans are for.
        model: a BpnnModel, a path to a model file, or None (then ``bpnn`` requests are refused).
            A model for another arm raises ModelFileError.
        pso: settings of the ``pso`` method.
        fallback_pso: settings of the short PSO used for ``bpnn`` requests outside the
            model's domain (seeded with the network's output).
        exemplars: ``bpnn`` requests inside the domain also score the corrections of this
            many nearest database requests stored in the model (0: the network alone; a
            model without exemplars: the network alone).
        dt: step of the objective that scores QC and the candidates, s.  The stepper is
            exact for the linearised spring and second order in the torque; at the default
            4 ms, J is within 0.3 % (median 0.07 %) of its 0.1 ms value on 100 random goals,
            and the line search picks the same candidate as at 0.1 ms on every one of them,
            at a quarter of the 1 ms cost: the scoring is most of an online ``bpnn`` plan.
            The returned ``objective`` is this J.
    """

    def __init__(self, arm: ArmParameters, model: BpnnModel | str | Path | None = None,
                 pso: PsoSettings | None = None, fallback_pso: PsoSettings | None = None,
                 dt: float = 4e-3, exemplars: int = 2):
        if int(exemplars) < 0:
            raise ValueError(f"exemplars must be >= 0, got {exemplars}")
        self.arm = arm
        self.exemplars = int(exemplars)
        if isinstance(model, (str, Path)):
            model = BpnnModel.load(model, arm)
        elif model is not None:
            model.check_arm(arm)
        self.model = model
        self.pso = pso or PsoSettings()
        self.fallback_pso = fallback_pso or PsoSettings(particles=30, iterations=20,
                                                        polish_iterations=20)
        self.dt = dt

    def _score(self, start, goal, duration, x0: np.ndarray, via_sets: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """J (paper model) of QC (entry 0, via X0) and of each via-point set (C, N, n, 3);
        whether each set stays inside the joint limits, (C,); and the knots (C+1, N+2, n, 3)
        and quintic coefficients (C+1, N+1, n, 6) of the C+1 trajectories.

        One compiled call (:func:`_score_kernel`) doing what ``via_point_coefficients``,
        ``objective_batch`` and ``limit_violation`` do, bit for bit: an online plan is a
        handful of such small steps, and right after other work (a simulation) every
        separate numpy call costs several times its warm time."""
        times, h, steps, tau = _duration_constants(float(duration), x0.shape[0], self.dt)
        C, (N, n) = len(via_sets), x0.shape[:2]
        J, excursion = np.empty(C + 1), np.empty(C)
        knots, coeffs = np.empty((C + 1, N + 2, n, 3)), np.empty((C + 1, N + 1, n, 6))
        _score_kernel(start, goal, x0, np.ascontiguousarray(via_sets, dtype=float), times, h,
                      steps, *self.arm.arrays(), tau, self.arm.lower, self.arm.upper, J,
                      excursion, knots, coeffs, _EMPTY2, _EMPTY3)
        return J, excursion == 0.0, knots, coeffs

    def plan(self, start, goal, duration: float = 1.0, method: str = "bpnn", seed: int = 0,
             joint_names: Sequence[str] | None = None) -> PlanResult:
        """Plan from ``start`` to ``goal``: (n,) positions at rest or (n, 3) states."""
        t0 = time.perf_counter()
        start, goal, duration = validate_request(self.arm, start, goal, duration, method,
                                                 joint_names)
        names = list(self.arm.joint_names)
        warnings: list[str] = []
        used = method
        n_via = self.model.n_via if method == "bpnn" and self.model is not None else self.pso.n_via
        x0 = x0_via_points(start, goal, duration, n_via)
        if method == "qc":
            J_qc = float(self._score(start, goal, duration, x0, x0[None][:0])[0][0])
            return PlanResult(qc_trajectory(start, goal, duration, names), J_qc, J_qc, "qc",
                              time.perf_counter() - t0, warnings, "qc")
        extra = x0[None][:0]  # candidates beside the scaled correction, (E, N, n, 3)
        if method == "pso":
            via = pso_search(self.arm, start, goal, duration, self.pso, seed=seed).via_points
        else:  # bpnn
            if self.model is None:
                raise PlanningRequestError("method 'bpnn' needs a trained model; none is loaded "
                                           "(train one with `flexarm train`)")
            scale = motion_scale(start, goal, duration, n_via)
            via = self.model.via_points(start, goal, duration, x0, scale)
            reasons = self.model.domain_violations(start, goal, duration)
            if reasons:
                res = pso_search(self.arm, start, goal, duration, self.fallback_pso, seed=seed,
                                 initial=via)
                via = res.via_points
                used = "bpnn+pso"
                warnings.append("request outside the model's training domain (" + "; ".join(reasons)
                                + "): answered with a short PSO search seeded by the network "
                                f"({self.fallback_pso.particles} particles x "
                                f"{self.fallback_pso.iterations} iterations)")
            else:
                extra = self.model.exemplar_via_points(start, goal, duration, x0, self.exemplars,
                                                       scale)
        via = via.copy()
        clipped = (via[..., 0] < self.arm.lower) | (via[..., 0] > self.arm.upper)
        if clipped.any():
            via[..., 0] = np.clip(via[..., 0], self.arm.lower, self.arm.upper)
            warnings.append("via-point positions clipped to the joint limits")
        # Scale factors of the correction (via - X0), tried in rounds.  For the network, the
        # correction, 3/4 and 1/2 of it and the database exemplars are scored in the first
        # round (a line search towards X0: the correction overshoots on some requests; the
        # exemplars keep features the network smooths away; figures in docs/planning.md).  A
        # later round is a fallback, with a warning: the plan was worse than QC or left the
        # joint limits.
        rounds = ((1.0, 0.75, 0.5), (0.25,)) if used == "bpnn" else ((1.0,), (0.5, 0.25))
        source = "network" if used == "bpnn" else "pso"
        for r, factors in enumerate(rounds):
            cands = np.concatenate([np.stack([x0 + f * (via - x0) for f in factors]),
                                    extra if r == 0 else extra[:0]])
            labels = [source if f == 1.0 else f"{source} x{f:g}" for f in factors]
            labels += [f"exemplar {k + 1}" for k in range(len(cands) - len(factors))]
            Js, feasible, knots, coeffs = self._score(start, goal, duration, x0, cands)
            J_qc = float(Js[0])
            ok = feasible & (Js[1:] <= J_qc)
            if ok.any():
                i = int(np.argmin(np.where(ok, Js[1:], np.inf)))
                if r > 0:
                    warnings.append(f"{used} plan was worse than the quintic or left the joint "
                                    f"limits: its via-point correction was scaled by "
                                    f"{factors[i]:g}")
                # the scored trajectory itself (what via_point_trajectory would build, tested)
                traj = Trajectory.from_coefficients(
                    _duration_constants(float(duration), x0.shape[0], self.dt)[0],
                    knots[1 + i], coeffs[1 + i], names)
                return PlanResult(traj, float(Js[1 + i]), J_qc, used, time.perf_counter() - t0,
                                  warnings, labels[i])
        warnings.append(f"{used} plan was worse than the quintic (QC) or left the joint limits, "
                        "also with its correction scaled down: answered with the QC trajectory")
        return PlanResult(qc_trajectory(start, goal, duration, names), J_qc, J_qc, "qc",
                          time.perf_counter() - t0, warnings, "qc")
