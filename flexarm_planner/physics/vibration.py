"""The paper's vibration model (Theorem 1), its fast solver, residual energy and J.

Per joint, along the commanded trajectory theta(t) (spec, Theorem 1):

    M_ii(theta(t)) delta_i'' + k_i delta_i = -tau_i(t),   tau = M theta'' + c   (eq. 2, 28)

with delta = phi - theta and delta(t0) = delta'(t0) = 0, solved by the fast stepper
(:func:`objective_batch` for a swarm, :func:`paper_response` for histories): the exact solution
of each step with the mass frozen at the step's mean of the end values and the forcing linear
over the step, one compiled loop over a whole swarm (used by PSO, the trainer and the planner;
kernels :func:`~flexarm_planner.physics.kernels.paper_objective_kernel` and
:func:`~flexarm_planner.physics.kernels.paper_record_kernel`).  The paper's Theorem 2 solution
and the DOP853 reference, which the stepper is checked against, live in :mod:`.reference`
(not used online).

Residual energy (eq. 43-45) and objective (eq. 53):

    V(t) = 1/2 sum_i k_i delta_i^2 + 1/2 sum_i M_ii(theta(t)) delta_i'^2
    J    = V(tf) + 1/(tf - t0) int_{t0}^{tf} V dt

No ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import end_effector, mass_matrix
from flexarm_planner.physics.precompiled import paper_objective_kernel, paper_record_kernel
from flexarm_planner.physics.trajectory import Trajectory

__all__ = [
    "VibrationResponse",
    "residual_energy",
    "objective",
    "objective_batch",
    "paper_response",
    "n_steps",
    "objective_step",
    "batch_arguments",
]


def n_steps(duration: float, dt: float) -> int:
    """Number of equal steps covering ``duration`` with a step close to ``dt``."""
    return max(1, int(round(duration / dt)))


def objective_step(duration: float, dt: float, full_resolution_duration: float | None) -> float:
    """The step at which a motion of ``duration`` s is scored: ``dt`` itself for a motion up to
    ``full_resolution_duration`` s long (None: any length), else the step that divides the
    motion into as many steps as a ``full_resolution_duration`` motion has at ``dt``
    (``n_steps(full_resolution_duration, dt)`` steps per motion), so that scoring costs the
    same for every longer motion.

    The fast stepper integrates the spring exactly and interpolates only the (smooth,
    motion-long) forcing, so a fixed number of steps per motion keeps the relative accuracy:
    with the steps of a 2 s motion at 1 ms (PSO) or at the planner's 4 ms, J of a longer
    motion stays about as close to its 1 ms value as 1 ms itself is to 0.5 ms (measured by
    benchmarks/bench_deadline.py part 5, figures in docs/history.md; bounded by
    test_vibration.py::test_capped_resolution_matches_the_1ms_objective)."""
    if full_resolution_duration is None or duration <= full_resolution_duration:
        return dt
    return duration / n_steps(full_resolution_duration, dt)


# ---------------------------------------------------------------------------- energy

def residual_energy(arm: ArmParameters, theta: np.ndarray, delta: np.ndarray,
                    delta_rate: np.ndarray) -> np.ndarray:
    """V (eq. 43-45), shape (...), for theta, delta, delta_rate of shape (..., n)."""
    Mdiag = np.diagonal(mass_matrix(arm, theta), axis1=-2, axis2=-1)
    d = np.asarray(delta, dtype=float)
    dr = np.asarray(delta_rate, dtype=float)
    return 0.5 * np.sum(arm.stiffness * d**2, axis=-1) + 0.5 * np.sum(Mdiag * dr**2, axis=-1)


def objective(t: np.ndarray, V: np.ndarray) -> float:
    """J = V(tf) + mean of V over [t0, tf] (eq. 53), trapezoid rule on the samples."""
    t = np.asarray(t, dtype=float)
    V = np.asarray(V, dtype=float)
    return float(V[-1] + np.trapezoid(V, t) / (t[-1] - t[0]))


@dataclasses.dataclass
class VibrationResponse:
    """Time histories of a motion under one vibration model, and its summary.

    Arrays: t (S,), theta/omega (S, n) commanded, delta/delta_rate (S, n),
    V (S,), end_effector_commanded/actual (S, 2), end_effector_deflection (S,).
    ``t_end`` is the end of the motion; J is computed over [t0, t_end]; samples
    after t_end (if simulated) give the residual amplitude.
    """

    model: str
    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    delta: np.ndarray
    delta_rate: np.ndarray
    V: np.ndarray
    end_effector_commanded: np.ndarray
    end_effector_actual: np.ndarray
    t_end: float
    #: integral of V over the motion when the solver integrated it exactly
    #: (:func:`~flexarm_planner.physics.reference.reference_response` only)
    integral_V: float | None = None

    @classmethod
    def from_states(cls, model: str, arm: ArmParameters, t, theta, omega, delta, delta_rate,
                    t_end: float) -> "VibrationResponse":
        theta = np.asarray(theta, dtype=float)
        delta = np.asarray(delta, dtype=float)
        return cls(model=model, t=np.asarray(t, dtype=float), theta=theta,
                   omega=np.asarray(omega, dtype=float), delta=delta,
                   delta_rate=np.asarray(delta_rate, dtype=float),
                   V=residual_energy(arm, theta, delta, delta_rate),
                   end_effector_commanded=end_effector(arm, theta),
                   end_effector_actual=end_effector(arm, theta + delta), t_end=float(t_end))

    @property
    def phi(self) -> np.ndarray:
        """Actual link angles theta + delta, (S, n)."""
        return self.theta + self.delta

    @property
    def end_effector_deflection(self) -> np.ndarray:
        return np.linalg.norm(self.end_effector_actual - self.end_effector_commanded, axis=-1)

    @property
    def _motion(self) -> np.ndarray:
        return self.t <= self.t_end + 1e-12

    @property
    def J(self) -> float:
        """Objective over the motion [t0, t_end] (eq. 53)."""
        m = self._motion
        return objective(self.t[m], self.V[m])

    @property
    def V_end(self) -> float:
        return float(self.V[self._motion][-1])

    def metrics(self) -> dict[str, float | list[float]]:
        """Energy and amplitude view of the vibration (amplitudes in rad and m)."""
        m = self._motion
        after = ~m
        eed = self.end_effector_deflection
        return {
            "J": self.J,
            "V_end": self.V_end,
            "peak_deflection": np.max(np.abs(self.delta[m]), axis=0).tolist(),
            "peak_end_effector_deflection": float(np.max(eed[m])),
            "final_end_effector_deflection": float(eed[m][-1]),
            # After the motion: the largest end-effector excursion while the arm should stand still.
            "residual_amplitude": float(np.max(eed[after])) if after.any() else float(eed[m][-1]),
            "residual_deflection": (np.max(np.abs(self.delta[after]), axis=0).tolist()
                                    if after.any() else np.abs(self.delta[m][-1]).tolist()),
        }


# ---------------------------------------------------------------------------- fast stepper

def objective_batch(arm: ArmParameters, knot_times: np.ndarray, coeffs: np.ndarray,
                    dt: float = 1e-3) -> np.ndarray:
    """J of the paper's model for a batch of trajectories sharing ``knot_times``.

    Args:
        knot_times: (K+1,), s.
        coeffs: (B, K, n, 6) quintic coefficients (:func:`quintic_coefficients`).
        dt: step, s (the paper's resolution is 1 ms).
    Returns:
        J, shape (B,).
    """
    knot_times, coeffs, h, steps, J = batch_arguments(knot_times, coeffs, dt)
    paper_objective_kernel(knot_times, coeffs, knot_times[0], h, steps, arm.arrays(), J)
    return J


def batch_arguments(knot_times: np.ndarray, coeffs: np.ndarray, dt: float
                    ) -> tuple[np.ndarray, np.ndarray, float, int, np.ndarray]:
    """Contiguous knot_times and coeffs (B, K, n, 6), the step h closest to dt that divides
    the duration, the step count, and an empty J (B,), for the batched objective kernels."""
    coeffs = np.ascontiguousarray(coeffs, dtype=float)
    knot_times = np.ascontiguousarray(knot_times, dtype=float)
    duration = knot_times[-1] - knot_times[0]
    steps = n_steps(duration, dt)
    return knot_times, coeffs, duration / steps, steps, np.empty(coeffs.shape[0])


def paper_response(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-3,
                   t_after: float = 0.0) -> VibrationResponse:
    """Histories of the paper's model along ``trajectory`` with the fast stepper.

    ``t_after`` > 0 continues past the end of the motion (commanded arm at rest)
    to show the residual vibration."""
    duration = trajectory.duration
    steps = n_steps(duration, dt)
    h = duration / steps
    total = steps + int(round(t_after / h))
    knot_times = trajectory.knot_times
    n = trajectory.n_joints
    ht = np.empty(total + 1)
    hth, hom, hd, hv = (np.empty((total + 1, n)) for _ in range(4))
    paper_record_kernel(knot_times, trajectory.coefficients, knot_times[0], h, total,
                        arm.arrays(), ht, hth, hom, hd, hv)
    return VibrationResponse.from_states("paper", arm, ht, hth, hom, hd, hv,
                                         t_end=knot_times[-1])
