"""What the arm's sensors measured during an identification run.

Pure: no ROS imports.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from flexarm_planner.errors import ConfigurationError

__all__ = ["Recording", "RecordingError", "load_recording"]


class RecordingError(ConfigurationError):
    """A recording that cannot be read or is malformed (the message says what)."""


@dataclasses.dataclass(frozen=True)
class Recording:
    """Samples of one identification run.

    Attributes:
        t: (N,) sample times, s, strictly increasing (the arm's clock).
        theta: (N, n) commanded (motor-side) joint angles, rad: the joint states.
        deflection: (N, n) elastic deflection of each link at its root, rad: what a strain
            gauge at each link root reads, converted to an angle (phi - theta).
        effort: (N, n) joint torque of each motor, N m (``JointState.effort`` of the
            commanded joint states: what the motor current gives), or None when the arm does
            not report it.  It fixes the inertia's absolute scale, so that a payload can be
            fitted (:mod:`flexarm_planner.identification.fit`).
    """
    t: np.ndarray
    theta: np.ndarray
    deflection: np.ndarray
    effort: np.ndarray | None = None

    def __post_init__(self):
        t = np.ascontiguousarray(self.t, dtype=float)
        th = np.ascontiguousarray(self.theta, dtype=float)
        d = np.ascontiguousarray(self.deflection, dtype=float)
        if t.ndim != 1 or th.ndim != 2 or th.shape != d.shape or th.shape[0] != t.shape[0]:
            raise RecordingError(f"recording: t (N,), theta and deflection (N, n) expected, got "
                                 f"{t.shape}, {th.shape}, {d.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(th)) and np.all(np.isfinite(d))):
            raise RecordingError("recording: samples must be finite")
        if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
            raise RecordingError("recording: sample times must be strictly increasing")
        for name, v in (("t", t), ("theta", th), ("deflection", d)):
            object.__setattr__(self, name, v)
        if self.effort is not None:
            e = np.ascontiguousarray(self.effort, dtype=float)
            if e.shape != th.shape:
                raise RecordingError(f"recording: effort (N, n) = {th.shape} expected, got "
                                     f"{e.shape}")
            if not np.all(np.isfinite(e)):
                raise RecordingError("recording: samples must be finite")
            object.__setattr__(self, "effort", e)

    @property
    def n_joints(self) -> int:
        return self.theta.shape[1]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    @property
    def sample_rate(self) -> float:
        """Median sample rate, Hz."""
        return float(1.0 / np.median(np.diff(self.t))) if self.t.size > 1 else 0.0

    def save(self, path: str | Path) -> None:
        extra = {} if self.effort is None else {"effort": self.effort}
        np.savez_compressed(path, t=self.t, theta=self.theta, deflection=self.deflection,
                            **extra)


def load_recording(path: str | Path) -> Recording:
    """Read a recording written by :meth:`Recording.save` (``flexarm identify --save``)."""
    try:
        with np.load(path) as f:
            effort = f["effort"] if "effort" in f.files else None
            return Recording(f["t"], f["theta"], f["deflection"], effort)
    except FileNotFoundError:
        raise RecordingError(f"recording not found: {path}") from None
    except (KeyError, ValueError, OSError) as exc:
        raise RecordingError(f"recording {path} cannot be read: {exc}") from None
