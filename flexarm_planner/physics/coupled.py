"""Coupled flexible-link dynamics: the simulator's ground truth (beyond the paper).

    M(phi) phi'' + c(phi, phi') = -K (phi - theta(t))

theta(t) is the commanded trajectory (an ideal position servo drives the
motor side), phi the actual link angles, K = diag(k_i).  Unlike the paper's
model the inertial coupling between joints is kept.

* the compiled fixed-step classical RK4 (:func:`flexarm_planner.physics.kernels.rk4_advance`,
  ``rk4_record``, ``damped_rk4_advance``), also the stepper of the real-time simulator node.
* :func:`simulate`: a whole trajectory (plus optional settling time) at the
  fixed step, as a :class:`~flexarm_planner.physics.vibration.VibrationResponse`.
* :func:`coupled_objective_batch`: J of a batch of trajectories on the coupled model (RK4).

The model's DOP853 reference solution and its mechanical energy (the check of a stepper's
drift) are in :mod:`.reference` (not used online).

Mass matrix and bias forces come from :func:`flexarm_planner.physics.kernels.rigid_kernel`.
No ROS imports.
"""
from __future__ import annotations

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import damping_coefficients
from flexarm_planner.physics.kernel_types import CoupledHistory
from flexarm_planner.physics.precompiled import (coupled_objective_kernel, damped_rk4_advance,
                                                rk4_record)
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.physics.vibration import VibrationResponse, batch_arguments, n_steps

__all__ = ["simulate", "coupled_objective_batch"]


def simulate(arm: ArmParameters, trajectory: Trajectory, dt: float = 1e-4,
             t_after: float = 0.0, record_every: int = 1) -> VibrationResponse:
    """Simulate ``trajectory`` on the coupled model from delta = 0 (phi = theta(0),
    phi' = omega(0)) for its duration plus ``t_after`` seconds of holding the goal.

    A damped arm (``arm.damped``: the simulator's true arm) is stepped with the damping torque
    of each spring (:func:`~flexarm_planner.physics.kernels.damped_rk4_advance`).

    With ``record_every`` > 1 the step count of the motion is rounded up to a multiple of it
    (the step shortened to fit), so that the motion's last state is a recorded one: J and
    V_end (eq. 53) are taken at the motion's end, not up to ``record_every`` - 1 steps before
    it (on a short fast move the stiff mode's energy changes within a millisecond)."""
    every = max(1, int(record_every))
    steps_motion = -(-n_steps(trajectory.duration, dt) // every) * every
    h = trajectory.duration / steps_motion
    steps = steps_motion + -(-int(round(t_after / h)) // every) * every
    n = trajectory.n_joints
    th0, om0, _ = trajectory.at_time(0.0)
    phi, phid = th0.copy(), om0.copy()
    if arm.damped:
        return _simulate_damped(arm, trajectory, h, steps, record_every, phi, phid)
    rows = steps // record_every + 1
    out = CoupledHistory(np.empty(rows), *(np.empty((rows, n)) for _ in range(4)))
    r = rk4_record(trajectory.knot_times, trajectory.coefficients, trajectory.knot_times[0], h,
                   steps, phi, phid, arm.arrays(), out, record_every)
    th, om, ph, phd = (a[:r] for a in out[1:])
    return VibrationResponse.from_states("coupled", arm, out.t[:r], th, om, ph - th, phd - om,
                                         t_end=trajectory.knot_times[-1])


def _simulate_damped(arm: ArmParameters, trajectory: Trajectory, h: float, steps: int,
                     record_every: int, phi: np.ndarray, phid: np.ndarray) -> VibrationResponse:
    # the damped stepper records nothing itself: it is advanced a record interval at a time
    damping = np.ascontiguousarray(damping_coefficients(arm))
    arrays = arm.arrays()
    kt, cf = trajectory.knot_times, trajectory.coefficients
    rows = steps // record_every + 1
    t0 = kt[0]
    out_t = t0 + h * record_every * np.arange(rows)
    ph, phd = np.empty((rows, arm.n)), np.empty((rows, arm.n))
    ph[0], phd[0] = phi, phid
    for r in range(1, rows):
        damped_rk4_advance(kt, cf, t0 + (r - 1) * record_every * h, h, record_every, phi, phid,
                           arrays, damping)
        ph[r], phd[r] = phi, phid
    th, om, _ = trajectory.at_time(out_t)
    return VibrationResponse.from_states("coupled", arm, out_t, th, om, ph - th, phd - om,
                                         t_end=kt[-1])


def coupled_objective_batch(arm: ArmParameters, knot_times: np.ndarray, coeffs: np.ndarray,
                            dt: float = 2e-3) -> np.ndarray:
    """J measured on the coupled model for a batch of trajectories (B, K, n, 6), shape (B,).

    Same V and J as the paper's model (eq. 43-45, 53); RK4 at ``dt`` s (2 ms default; its
    agreement with the 0.1 ms simulation at 2 and 4 ms: docs/physics.md)."""
    knot_times, coeffs, h, steps, J = batch_arguments(knot_times, coeffs, dt)
    coupled_objective_kernel(knot_times, coeffs, h, steps, arm.arrays(), J)
    return J
