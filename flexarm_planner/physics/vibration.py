"""The paper's vibration model (Theorem 1), its solutions, residual energy and J.

Per joint, along the commanded trajectory theta(t) (spec, Theorem 1):

    M_ii(theta(t)) delta_i'' + k_i delta_i = -tau_i(t),   tau = M theta'' + c   (eq. 2, 28)

with delta = phi - theta and delta(t0) = delta'(t0) = 0.  Three solvers:

* :func:`objective_batch` / :func:`paper_response`: the fast stepper.  Exact
  solution of each step with the mass frozen at the step's mean of the end
  values and the forcing linear over the step; one compiled loop over a whole
  swarm (used by PSO, the trainer and the planner; kernels
  :func:`~flexarm_planner.physics.kernels.paper_objective_kernel` and
  :func:`~flexarm_planner.physics.kernels.paper_record_kernel`).
* :func:`theorem2_response`: the paper's Theorem 2 (eq. 29-42): mass frozen at
  the step start, forcing replaced by a degree-5 polynomial over the step
  (interpolating fit), closed-form particular solution.
* :func:`reference_response`: adaptive high-accuracy integration (DOP853) of
  the same ODE, for verification.

Residual energy (eq. 43-45) and objective (eq. 53):

    V(t) = 1/2 sum_i k_i delta_i^2 + 1/2 sum_i M_ii(theta(t)) delta_i'^2
    J    = V(tf) + 1/(tf - t0) int_{t0}^{tf} V dt

No ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import end_effector, inverse_dynamics, mass_matrix
from flexarm_planner.physics.precompiled import paper_objective_kernel, paper_record_kernel
from flexarm_planner.physics.trajectory import Trajectory

__all__ = [
    "VibrationResponse",
    "residual_energy",
    "objective",
    "objective_batch",
    "paper_response",
    "theorem2_response",
    "reference_response",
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
    #: integral of V over the motion when the solver integrated it exactly (reference only)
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


# ---------------------------------------------------------------------------- Theorem 2

def _particular(p: np.ndarray, r: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Particular solution of mass y'' + k y = p for degree-5 p (eq. 29-30).

    p: (..., 6) coefficients in local time; r = mass / k.  y = (p - r p'' + r^2 p'''') / k."""
    d2 = np.zeros_like(p)
    d2[..., :4] = p[..., 2:] * np.array([2.0, 6.0, 12.0, 20.0])
    d4 = np.zeros_like(p)
    d4[..., :2] = d2[..., 2:4] * np.array([2.0, 6.0])
    return (p - r[..., None] * d2 + (r**2)[..., None] * d4) / k[..., None]


def _poly_val(c: np.ndarray, x: float) -> np.ndarray:
    return np.polynomial.polynomial.polyval(x, np.moveaxis(c, -1, 0))


def _poly_der(c: np.ndarray) -> np.ndarray:
    return c[..., 1:] * np.arange(1, c.shape[-1])


def theorem2_response(arm: ArmParameters, trajectory: Trajectory,
                      dt: float = 1e-3) -> VibrationResponse:
    """The paper's piecewise analytic solution (Theorem 2, eq. 29-42).

    On each of the m = duration/dt steps: f_is = M_ii frozen at the step start,
    the forcing -tau_i replaced by the degree-5 polynomial interpolating it at 6
    Chebyshev-Lobatto points of the step, and the closed-form solution
    delta = C1 cos(sqrt(A) s) + C2 sin(sqrt(A) s) + particular, A = k_i / f_is,
    with delta and delta' carried across steps."""
    duration = trajectory.duration
    steps = n_steps(duration, dt)
    h = duration / steps
    n = trajectory.n_joints
    k = arm.stiffness
    t_nodes = trajectory.knot_times[0] + h * np.arange(steps + 1)
    # Interpolation nodes inside each step, local time x in [0, h].
    x = 0.5 * h * (1.0 - np.cos(np.pi * np.arange(6) / 5))
    t_fit = t_nodes[:-1, None] + x[None, :]                      # (steps, 6)
    th, om, al = trajectory.at_time(t_fit)
    forcing = -inverse_dynamics(arm, th, om, al)                  # (steps, 6, n)
    V6 = np.vander(x, 6, increasing=True)                         # (6, 6)
    poly = np.linalg.solve(V6, forcing.reshape(steps, 6, n).transpose(1, 0, 2).reshape(6, -1))
    poly = poly.reshape(6, steps, n).transpose(1, 2, 0)           # (steps, n, 6)
    th_nodes, om_nodes, _ = trajectory.at_time(t_nodes)
    mass = np.diagonal(mass_matrix(arm, th_nodes[:-1]), axis1=-2, axis2=-1)  # (steps, n) frozen
    yp = _particular(poly, mass / k, np.broadcast_to(k, mass.shape))
    yp0, yph = _poly_val(yp, 0.0), _poly_val(yp, h)
    dyp = _poly_der(yp)
    dyp0, dyph = _poly_val(dyp, 0.0), _poly_val(dyp, h)
    w = np.sqrt(k / mass)
    c, s = np.cos(w * h), np.sin(w * h)
    d = np.zeros((steps + 1, n))
    v = np.zeros((steps + 1, n))
    for i in range(steps):
        C1 = d[i] - yp0[i]
        C2 = (v[i] - dyp0[i]) / w[i]
        d[i + 1] = C1 * c[i] + C2 * s[i] + yph[i]
        v[i + 1] = w[i] * (C2 * c[i] - C1 * s[i]) + dyph[i]
    return VibrationResponse.from_states("theorem2", arm, t_nodes, th_nodes, om_nodes, d, v,
                                         t_end=trajectory.knot_times[-1])


# ---------------------------------------------------------------------------- reference

def reference_response(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-3,
                       rtol: float = 1e-11, atol: float = 1e-13) -> VibrationResponse:
    """High-accuracy integration (scipy DOP853, dense output sampled every dt) of the
    paper's model, with the integral of V integrated as an extra state so J does not
    depend on the sampling."""
    from scipy.integrate import solve_ivp  # the reference solver only (checks, not planning)

    n = trajectory.n_joints
    k = arm.stiffness
    t0, tf = trajectory.knot_times[0], trajectory.knot_times[-1]

    def rhs(t, y):
        th, om, al = trajectory.at_time(t)
        mdiag = np.diagonal(mass_matrix(arm, th))
        tau = inverse_dynamics(arm, th, om, al)
        d, v = y[:n], y[n:2 * n]
        dd = (-tau - k * d) / mdiag
        V = 0.5 * np.sum(k * d**2) + 0.5 * np.sum(mdiag * v**2)
        return np.concatenate([v, dd, [V]])

    steps = n_steps(tf - t0, dt)
    t_eval = t0 + (tf - t0) * np.arange(steps + 1) / steps
    sol = solve_ivp(rhs, (t0, tf), np.zeros(2 * n + 1), method="DOP853", rtol=rtol, atol=atol,
                    t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    th, om, _ = trajectory.at_time(sol.t)
    resp = VibrationResponse.from_states("reference", arm, sol.t, th, om, sol.y[:n].T,
                                         sol.y[n:2 * n].T, t_end=tf)
    # the exact integral, for J without quadrature error
    return dataclasses.replace(resp, integral_V=float(sol.y[-1, -1]))


def exact_objective(resp: VibrationResponse) -> float:
    """J of a :func:`reference_response` using the integrated (not sampled) integral of V."""
    if resp.integral_V is None:
        raise ValueError("exact_objective needs a response with an integrated V "
                         "(reference_response)")
    return float(resp.V_end + resp.integral_V / (resp.t_end - resp.t[0]))
