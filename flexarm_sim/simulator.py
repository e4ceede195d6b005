"""The stateful real-time simulator of the coupled flexible arm (what the sim node steps).

The equations and the compiled RK4 stepper are physics
(:mod:`flexarm_planner.physics.coupled`); this module keeps the state of one running arm: the
link angles and rates, the simulation time and the trajectory being executed;
:class:`MotionRecorder` samples a running motion and measures it.  No ROS imports.
"""
from __future__ import annotations

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import damping_coefficients
from flexarm_planner.physics.kernels import damped_rk4_advance, rk4_advance
from flexarm_planner.physics.trajectory import Trajectory, rest_state
from flexarm_planner.physics.vibration import VibrationResponse
from flexarm_sim.errors import SimulatorError

__all__ = ["CoupledSimulator", "MotionRecorder", "hold_trajectory"]


def hold_trajectory(positions: np.ndarray, joint_names=None) -> Trajectory:
    """A trajectory that holds ``positions`` (n,) rad at rest (what is commanded when nothing
    is: at start and after a reset)."""
    knot = rest_state(positions)
    return Trajectory([0.0, 1.0], np.stack([knot, knot]), joint_names)


class CoupledSimulator:
    """Stateful fixed-step simulator of the coupled model (what the sim node runs).

    Time ``t`` is simulation time in seconds.  A trajectory is executed from
    ``start_time`` on (its time_from_start is relative to that); a new one
    replaces the running one at once, as a joint_trajectory_controller does.

    Args:
        arm: the simulated (true) arm.
        dt: fixed RK4 step, s, > 0 (0.1 ms default, a 10 kHz internal rate; why, and the
            energy drift at 1 ms and 0.1 ms: docs/physics.md).
        initial_positions: (n,) commanded = actual at rest, rad.
    """

    def __init__(self, arm: ArmParameters, dt: float = 1e-4,
                 initial_positions: np.ndarray | None = None):
        if not dt > 0:
            raise SimulatorError(f"step must be positive, got {dt}")
        self.arm = arm
        self.dt = float(dt)
        p0 = np.zeros(arm.n) if initial_positions is None else np.asarray(initial_positions, float)
        self.phi = p0.copy()
        self.phi_rate = np.zeros(arm.n)
        self.t = 0.0
        self.trajectory = hold_trajectory(p0)
        self.start_time = 0.0
        self._arrays = arm.arrays()
        # the true arm's structural damping (ArmParameters.damping_ratios), None: undamped
        self._damping = (np.ascontiguousarray(damping_coefficients(arm)) if arm.damped
                         else None)

    def set_trajectory(self, trajectory: Trajectory, start_time: float | None = None) -> None:
        """Execute ``trajectory`` from ``start_time`` (default: now).  Raises SimulatorError (a
        ValueError) for a trajectory of another joint count than the arm's."""
        if trajectory.n_joints != self.arm.n:
            raise SimulatorError(f"trajectory has {trajectory.n_joints} joints, the arm has "
                                 f"{self.arm.n}")
        self.trajectory = trajectory
        self.start_time = self.t if start_time is None else float(start_time)

    def commanded(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commanded (theta, omega, alpha) at simulation time t (default now)."""
        t = self.t if t is None else t
        return self.trajectory.at_time(t - self.start_time)

    def commanded_state(self, t: float | None = None) -> np.ndarray:
        """The commanded state at simulation time t (default now) as one (n, 3) array of
        (theta, omega, alpha) rows, the layout of a trajectory's knot."""
        return np.stack(self.commanded(t), axis=-1)

    @property
    def motion_active(self) -> bool:
        return self.t - self.start_time < self.trajectory.duration

    def step(self, steps: int = 1) -> None:
        """Advance by ``steps`` fixed steps."""
        if steps <= 0:
            return
        tr = self.trajectory
        if self._damping is None:
            rk4_advance(tr.knot_times, tr.coefficients, self.t - self.start_time, self.dt,
                        int(steps), self.phi, self.phi_rate, self._arrays)
        else:
            damped_rk4_advance(tr.knot_times, tr.coefficients, self.t - self.start_time,
                               self.dt, int(steps), self.phi, self.phi_rate, self._arrays,
                               self._damping)
        self.t += steps * self.dt


def _state_rows(index: int, doc: str) -> property:
    """A read-only view property of MotionRecorder: row ``index`` of its states, recorded rows."""
    return property(lambda self: self._states[index, :self.rows], doc=doc)


class MotionRecorder:
    """Samples the simulator state every ``every`` steps from the start of a motion until
    motion end + settle_time (into arrays allocated once: a long motion costs no more per
    sample); turns the samples into the core's VibrationResponse metrics.

    The stepping loop (the sim node's) steps ``sim`` by at most :attr:`steps_to_sample` steps,
    counts them off it and calls :meth:`record` when it reaches 0, until :attr:`done`.  The
    first sample is taken at construction.  Samples beyond the preallocated rows (a caller that
    steps past :attr:`done`) are dropped.

    Args:
        sim: the simulator, whose trajectory of this motion has just been set (its
            ``start_time`` is the motion's start).
        every: steps between samples, >= 1.
        duration: the motion's duration T, s.
        settle_time: time measured after T, s.
    """

    def __init__(self, sim: CoupledSimulator, every: int, duration: float, settle_time: float):
        self.sim = sim
        self.every = every
        self.duration = duration
        self.end_time = sim.start_time + duration + settle_time
        rows = int(np.ceil((duration + settle_time) / (every * sim.dt))) + 2
        n = sim.arm.n
        self._t = np.empty(rows)
        self._states = np.empty((4, rows, n))  # theta, omega, phi, phi_rate
        self.rows = 0
        self.steps_to_sample = 0
        self.record()

    def record(self) -> None:
        """Sample the simulator's state now (dropped when the rows are full) and restart the
        count of steps to the next sample."""
        s = self.sim
        if self.rows < self._t.shape[0]:
            th, om, _ = s.commanded()
            r = self.rows
            self._t[r] = s.t - s.start_time
            self._states[0, r] = th
            self._states[1, r] = om
            self._states[2, r] = s.phi
            self._states[3, r] = s.phi_rate
            self.rows += 1
        self.steps_to_sample = self.every

    @property
    def t(self) -> np.ndarray:
        """(rows,) sample times from the motion's start, s (a view)."""
        return self._t[:self.rows]

    theta = _state_rows(0, "(rows, n) commanded positions, rad (a view).")
    omega = _state_rows(1, "(rows, n) commanded velocities, rad/s (a view).")
    phi = _state_rows(2, "(rows, n) actual link angles, rad (a view).")
    phi_rate = _state_rows(3, "(rows, n) actual link rates, rad/s (a view).")

    @property
    def done(self) -> bool:
        """Whether the simulation time has reached motion end + settle_time."""
        return self.sim.t >= self.end_time - 0.5 * self.sim.dt

    def response(self) -> VibrationResponse:
        """The core's measure of the samples so far (the "coupled" model, T = duration)."""
        th, om, ph, phd = (a[:self.rows] for a in self._states)
        return VibrationResponse.from_states("coupled", self.sim.arm, self.t.copy(), th, om,
                                             ph - th, phd - om, t_end=self.duration)
