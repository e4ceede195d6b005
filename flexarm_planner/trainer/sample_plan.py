"""Which motions a PSO database holds: the sample plan (:class:`SamplePlan`) and its samples.

The paper's training set (Sec. IV.C) by default: a ``grid_points``^n grid of goals over
the goal box (``np.linspace(lower, upper, grid_points)`` per joint, joint 1 varying
slowest) followed by ``random_goals`` uniform random goals in the same box, every
motion from rest at the start position to rest at the goal.  Start positions and
durations are drawn uniformly from their ranges (a degenerate range gives a constant:
by default every motion starts at 0 and lasts 1 s).  Each sample has a fixed index
(its position in the plan) and its own PSO seed derived from (plan seed, index), so
any worker, in any order, on any machine, computes the same result.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from flexarm_planner.physics.trajectory import rest_state

__all__ = ["PAPER_SAMPLES", "SamplePlan", "Sample", "sample_seed"]

#: Size of the paper's training set (7^3 grid + 300 random goals).
PAPER_SAMPLES = 7 ** 3 + 300


def _tuple(v: Any, n: int, name: str) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float).ravel()
    if a.size == 1:
        a = np.repeat(a, n)
    if a.size != n:
        raise ValueError(f"{name}: expected 1 or {n} values (one per joint), got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: values must be finite, got {a.tolist()}")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class SamplePlan:
    """Which motions the database holds (defaults: the paper's 7^3 grid + 300 random goals).

    Attributes:
        grid_points: goals per joint of the grid (0: no grid).
        random_goals: uniform random goals after the grid.
        goal_lower, goal_upper: the goal box, rad (None: the arm's joint limits).
        duration_min, duration_max: motion duration range, s (uniform; equal: constant).
        start_lower, start_upper: start position range, rad (None: 0; uniform per joint).
        seed: seed of the random goals, starts, durations and of every sample's PSO.
    """

    grid_points: int = 7
    random_goals: int = 300
    goal_lower: tuple[float, ...] | None = None
    goal_upper: tuple[float, ...] | None = None
    duration_min: float = 1.0
    duration_max: float = 1.0
    start_lower: tuple[float, ...] | None = None
    start_upper: tuple[float, ...] | None = None
    seed: int = 0

    def resolved(self, arm) -> "SamplePlan":
        """The plan with every default filled in for ``arm`` and checked (ValueError)."""
        n = arm.n
        if int(self.grid_points) < 0 or int(self.random_goals) < 0:
            raise ValueError("grid_points and random_goals must be >= 0")
        gl = _tuple(arm.lower if self.goal_lower is None else self.goal_lower, n, "goal_lower")
        gu = _tuple(arm.upper if self.goal_upper is None else self.goal_upper, n, "goal_upper")
        sl = _tuple(0.0 if self.start_lower is None else self.start_lower, n, "start_lower")
        su = _tuple(sl if self.start_upper is None else self.start_upper, n, "start_upper")
        for name, lo, hi in (("goal", gl, gu), ("start", sl, su)):
            for j in range(n):
                if lo[j] > hi[j]:
                    raise ValueError(f"{name} box: lower {lo[j]} > upper {hi[j]} for joint {j + 1}")
                if lo[j] < arm.lower[j] - 1e-12 or hi[j] > arm.upper[j] + 1e-12:
                    raise ValueError(
                        f"{name} box [{lo[j]:.6g}, {hi[j]:.6g}] of joint {j + 1} leaves the joint "
                        f"limits [{arm.lower[j]:.6g}, {arm.upper[j]:.6g}]")
        dmin, dmax = float(self.duration_min), float(self.duration_max)
        if not (math.isfinite(dmin) and math.isfinite(dmax) and 0 < dmin <= dmax):
            raise ValueError(f"duration range [{dmin}, {dmax}] s: need 0 < min <= max")
        plan = dataclasses.replace(self, grid_points=int(self.grid_points),
                                   random_goals=int(self.random_goals), goal_lower=gl,
                                   goal_upper=gu, start_lower=sl, start_upper=su,
                                   duration_min=dmin, duration_max=dmax, seed=int(self.seed))
        if plan.size(n) == 0:
            raise ValueError("the sample plan is empty (grid_points = random_goals = 0)")
        return plan

    def size(self, n: int) -> int:
        return int(self.grid_points) ** n * (1 if self.grid_points else 0) + int(self.random_goals)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SamplePlan":
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    def samples(self, arm) -> list["Sample"]:
        """Every sample of the plan, in index order (deterministic for a given seed)."""
        p = self.resolved(arm)
        n = arm.n
        gl, gu = np.array(p.goal_lower), np.array(p.goal_upper)
        goals = []
        if p.grid_points > 0:
            axes = [np.linspace(gl[j], gu[j], p.grid_points) for j in range(n)]
            mesh = np.meshgrid(*axes, indexing="ij")
            goals.append(np.stack([m.ravel() for m in mesh], axis=-1))
        if p.random_goals > 0:
            rng = np.random.default_rng([p.seed, 1])
            goals.append(rng.uniform(gl, gu, size=(p.random_goals, n)))
        goal_pos = np.concatenate(goals, axis=0)
        S = goal_pos.shape[0]
        sl, su = np.array(p.start_lower), np.array(p.start_upper)
        if np.any(su > sl):
            start_pos = np.random.default_rng([p.seed, 2]).uniform(sl, su, size=(S, n))
        else:
            start_pos = np.broadcast_to(sl, (S, n))
        if p.duration_max > p.duration_min:
            durations = np.random.default_rng([p.seed, 3]).uniform(p.duration_min, p.duration_max,
                                                                   size=S)
        else:
            durations = np.full(S, p.duration_min)
        out = []
        for i in range(S):
            out.append(Sample(i, rest_state(start_pos[i]), rest_state(goal_pos[i]),
                              float(durations[i]), sample_seed(p.seed, i)))
        return out


@dataclasses.dataclass
class Sample:
    """One motion of the plan: index, start and goal states (n, 3), duration, PSO seed."""

    index: int
    start: np.ndarray
    goal: np.ndarray
    duration: float
    pso_seed: int

    def task(self) -> dict[str, Any]:
        """Small picklable form sent to a worker."""
        return {"index": self.index, "start": self.start.tolist(), "goal": self.goal.tolist(),
                "duration": self.duration, "pso_seed": self.pso_seed}


def sample_seed(seed: int, index: int) -> int:
    """The PSO seed of sample ``index`` of a plan with ``seed`` (uint32, order independent)."""
    return int(np.random.SeedSequence([int(seed), 0x5053_4F00, int(index)]).generate_state(1)[0])
