"""The excitation motion of an identification run: quick moves that excite every mode, each
followed by a hold in which the arm vibrates freely (what :mod:`.fit` reads).

Pure: no ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.physics.limits import motion_peaks
from flexarm_planner.physics.trajectory import Trajectory, rest_state

__all__ = ["ExcitationSettings", "modal_frequencies", "excitation_trajectory"]


@dataclasses.dataclass(frozen=True)
class ExcitationSettings:
    """How the excitation is built.

    Attributes:
        amplitude: joint travel of each move, rad (reduced where the joint limits or the motor
            limits need it).
        move_periods: duration of each move in periods of the arm's slowest mode (a move
            shorter than the slowest period leaves every mode ringing).
        hold_periods: free vibration after each move, in periods of the slowest mode.
        min_hold: shortest hold, s.
        max_duration: the whole motion at most this long, s (holds shortened to fit).
        max_deflection: the amplitude is lowered until the nominal arm's deflections stay
            below this, rad: the fit linearises the model about each hold's pose, which is
            exact only for small deflections (its relative error is of the order of the
            deflection in radians).
    """
    amplitude: float = 0.4
    move_periods: float = 0.6
    hold_periods: float = 6.0
    min_hold: float = 0.8
    max_duration: float = 30.0
    max_deflection: float = 0.005

    def __post_init__(self):
        for name in ("amplitude", "move_periods", "hold_periods", "min_hold", "max_duration",
                     "max_deflection"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


def modal_frequencies(arm: ArmParameters, theta: np.ndarray) -> np.ndarray:
    """Natural frequencies of the arm held at ``theta`` (n,), Hz, ascending, shape (n,):
    sqrt(eig(M(theta)^-1 K)) / 2 pi of the coupled model linearised about the pose."""
    M = mass_matrix(arm, np.asarray(theta, float))
    w2 = np.linalg.eigvals(np.linalg.solve(M, np.diag(arm.stiffness))).real
    return np.sort(np.sqrt(np.maximum(w2, 0.0))) / (2.0 * np.pi)


def _poses(arm: ArmParameters, start: np.ndarray, amplitude: float) -> list[np.ndarray]:
    # each joint out and back, then all joints together out and back: the holds see the arm
    # in several shapes (M(theta) differs from hold to hold)
    poses = [start.copy()]
    room_up, room_down = arm.upper - start, start - arm.lower
    step = np.where(room_up >= room_down, 1.0, -1.0) * np.minimum(
        amplitude, 0.9 * np.maximum(room_up, room_down))
    for i in range(arm.n):
        out = poses[-1].copy()
        out[i] += step[i]
        poses += [out, start.copy()]
    poses += [start + step, start.copy()]
    return poses


def excitation_trajectory(arm: ArmParameters, start: np.ndarray | None = None,
                          settings: ExcitationSettings = ExcitationSettings()) -> Trajectory:
    """The excitation motion from rest at ``start`` (n,) rad (default: all joints at 0, or the
    middle of the limits where 0 is outside them) back to rest at ``start``.

    A chain of rest-to-rest quintics, each move followed by a hold (a segment between two equal
    rest knots).  Moves are slowed until they keep the arm's motor limits.

    Raises:
        ValueError: ``start`` has the wrong shape, is not finite or lies outside the limits.
    """
    if start is None:
        start = np.where((arm.lower < 0) & (arm.upper > 0), 0.0, 0.5 * (arm.lower + arm.upper))
    start = np.asarray(start, float)
    if start.shape != (arm.n,) or not np.all(np.isfinite(start)):
        raise ValueError(f"start must be {arm.n} finite joint angles, got {start.tolist()}")
    if np.any(start < arm.lower) or np.any(start > arm.upper):
        raise ValueError(f"start {start.tolist()} lies outside the joint limits")
    frequencies = modal_frequencies(arm, start)
    slowest = 1.0 / frequencies[0]
    move = settings.move_periods * slowest
    moves = 2 * arm.n + 2
    hold = max(settings.min_hold, settings.hold_periods * slowest)
    hold = min(hold, max(settings.min_hold, settings.max_duration / moves - move))
    amplitude = settings.amplitude
    for _ in range(40):  # smaller moves until the deflections are small, slower for the motors
        poses = _poses(arm, start, amplitude)
        traj = _chain(arm, poses, move, hold)
        peaks, _ = motion_peaks(arm, traj.knot_times, traj.coefficients)
        if not np.all(peaks <= arm.motion_limits):
            move *= 1.15
            continue
        # the nominal arm's deflection, coarsely (a step of 1/20 of the fastest period)
        dt = min(1e-3, 0.05 / frequencies[-1])
        peak = float(np.abs(simulate(arm, traj, dt=dt).delta).max())
        if peak <= settings.max_deflection:
            return traj
        amplitude *= 0.9 * settings.max_deflection / peak
    raise ValueError("no excitation keeps the motor limits and small deflections: lower the "
                     "amplitude")


def _chain(arm: ArmParameters, poses: list[np.ndarray], move: float, hold: float) -> Trajectory:
    knots, times, t = [rest_state(poses[0])], [0.0], 0.0
    for pose in poses[1:]:
        t += move
        knots.append(rest_state(pose))
        times.append(t)
        t += hold
        knots.append(rest_state(pose))
        times.append(t)
    return Trajectory(times, np.stack(knots), arm.joint_names)
