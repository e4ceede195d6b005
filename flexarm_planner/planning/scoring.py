"""Scoring a request's candidates for one planner: the knot times and objective step of a
duration (:func:`duration_constants`), J (paper model), the joint-limit check and the quintic
coefficients of many via-point sets in one compiled call (:meth:`Scoring.score`), the motor-limit
check in rank order (:meth:`Scoring.first_within_limits`), and the allowed planning time's
reserve for the selection (:data:`SELECTION_RESERVE`, :func:`nearly_out_of_time`).

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.kernel_types import ScoreBuffers
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.precompiled import paper_objective_stiffness_kernel, score_kernel
from flexarm_planner.physics.trajectory import limit_check_times, via_point_times
from flexarm_planner.physics.vibration import n_steps, objective_step
from flexarm_planner.planning.request import PlanRequest
from flexarm_planner.planning.settings import PlannerSettings

__all__ = ["SELECTION_RESERVE", "Scoring", "duration_constants", "nearly_out_of_time"]

#: Seconds a search leaves of the allowed planning time for the selection step (scoring the
#: result and QC, building the trajectory; its cost: benchmarks/bench_deadline.py, docs/history.md).
SELECTION_RESERVE = 1e-3


@functools.lru_cache(maxsize=64)
def duration_constants(duration: float, n_via: int, dt: float
                       ) -> tuple[np.ndarray, float, int, np.ndarray]:
    """Knot times (N+2,), objective step h and step count, and the joint-limit check's local
    sample times (LIMIT_CHECK_SAMPLES,) of a plan of ``duration`` s: the same values as
    ``via_point_times``, ``batch_arguments`` and ``limit_violation`` use."""
    times = np.ascontiguousarray(via_point_times(0.0, duration, n_via))
    steps = n_steps(times[-1] - times[0], dt)
    tau = limit_check_times(duration, n_via + 1)
    for a in (times, tau):
        a.setflags(write=False)
    return times, (times[-1] - times[0]) / steps, steps, tau


def nearly_out_of_time(req: PlanRequest, t0: float) -> bool:
    """Whether the allowed planning time of ``req`` (planning began at ``t0``,
    perf_counter s) would run out before another refinement step or coupled check and the
    selection: less than 2 x :data:`SELECTION_RESERVE` left.  False without a limit."""
    return (req.allowed_planning_time is not None and time.perf_counter() - t0
            > req.allowed_planning_time - 2 * SELECTION_RESERVE)


@dataclasses.dataclass(frozen=True)
class Scoring:
    """Scores candidates for one arm (the planner's, with the payload it carries) at the
    objective step of one planner's settings (``dt``, ``resolution_duration``)."""

    arm: ArmParameters
    settings: PlannerSettings

    def dt(self, req: PlanRequest) -> float:
        """The step at which this planner scores ``req``'s trajectories."""
        return objective_step(req.duration, self.settings.dt, self.settings.resolution_duration)

    def times(self, req: PlanRequest) -> np.ndarray:
        """The knot times (N+2,) of ``req``'s plans (:func:`duration_constants`)."""
        return duration_constants(req.duration, req.x0.shape[0], self.dt(req))[0]

    def score(self, req: PlanRequest, via_sets: np.ndarray, with_qc: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """J (paper model) of QC (entry 0, via X0) and of each via-point set (C, N, n, 3);
        whether each set stays inside the joint limits, (C,); and the knots (C+1, N+2, n, 3)
        and quintic coefficients (C+1, N+1, n, 6) of the C+1 trajectories.  ``with_qc=False``:
        the sets alone (C >= 1), every array with C entries (the refinement knows QC's J).

        One compiled call (:func:`~flexarm_planner.physics.kernels.score_kernel`) doing what
        ``via_point_coefficients``, ``objective_batch`` and ``limit_violation`` do, bit for bit: an online plan is a
        handful of such small steps, and right after other work (a simulation) every
        separate numpy call costs several times its warm time."""
        sets = np.ascontiguousarray(via_sets, dtype=float)
        x0, sets = (req.x0, sets) if with_qc else (np.ascontiguousarray(sets[0]), sets[1:])
        times, h, steps, tau = duration_constants(req.duration, x0.shape[0], self.dt(req))
        C, (N, n) = len(sets), x0.shape[:2]
        J, excursion = np.empty(C + 1), np.empty(C + 1)
        knots, coeffs = np.empty((C + 1, N + 2, n, 3)), np.empty((C + 1, N + 1, n, 6))
        score_kernel(req.start, req.goal, x0, sets, times, h, steps, tau, self.arm.arrays(),
                     ScoreBuffers(J, excursion, knots, coeffs))
        inside = excursion == 0.0
        return J, inside[1:] if with_qc else inside, knots, coeffs

    def objective_stiffnesses(self, req: PlanRequest, coeffs: np.ndarray, k_arms: np.ndarray
                              ) -> np.ndarray:
        """J (F, B) (paper model, at this scoring's step for ``req``) of the trajectories
        coeffs (B, N+1, n, 6) on F arms that are this scoring's arm with the spring stiffnesses
        k_arms (F, n), N m/rad: what :meth:`score` of each such arm gives, bit for bit, with
        the commanded dynamics computed once for all F
        (:func:`~flexarm_planner.physics.kernels.paper_objective_stiffness_kernel`)."""
        times, h, steps, _ = duration_constants(req.duration, req.x0.shape[0], self.dt(req))
        coeffs = np.ascontiguousarray(coeffs, dtype=float)
        J = np.empty((len(k_arms), len(coeffs)))
        paper_objective_stiffness_kernel(times, coeffs, times[0], h, steps, self.arm.arrays(),
                                         np.ascontiguousarray(k_arms, dtype=float), J)
        return J

    def first_within_limits(self, ok: np.ndarray, rank: np.ndarray, times: np.ndarray,
                            coeffs: np.ndarray) -> int | None:
        """The index of the lowest ``rank`` (C,) among the candidates ``ok`` (C,) whose
        trajectory (coeffs[i]) keeps the motor limits
        (:func:`~flexarm_planner.physics.limits.limit_ratio` <= 1), checked one by one in rank
        order, ties by index (the dense check costs about as much as scoring: only the best
        candidates that keep the joint limits are checked); None if none does."""
        for i in np.flatnonzero(ok)[np.argsort(rank[ok], kind="stable")]:
            if limit_ratio(self.arm, times, coeffs[i:i + 1])[0] <= 1.0:
                return int(i)
        return None
