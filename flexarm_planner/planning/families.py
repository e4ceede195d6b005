"""Request families of the general domain (issue 34): the kinds of request a robot makes besides
the uniform draw, and one draw of each (:func:`draw_request`), shared by the evaluation's
development and final sets (:mod:`flexarm_planner.evaluation.families`) and the trainer's
batches (:func:`flexarm_planner.trainer.general_network.sample_requests`), so that the network
is trained on the kinds of request it is judged on.

=================  ==========================================================================
family             start, goal, duration
=================  ==========================================================================
uniform            start and goal uniform in the joint limits, T uniform in [0.5, 2.5] s
at_limit           uniform, then in the goal or the start (one of the two, even odds) one or
                   more joints (how many uniform in 1..n) exactly at a joint limit
near_limit         the same, those joints within 0.2 rad of a limit instead of at it
short_move         start uniform, every joint moving less than 0.3 rad (goal clipped to the
                   limits)
single_joint       start uniform, one joint moving to a uniform goal, the others still
short_duration     start and goal uniform, T uniform in [0.5, 0.8] s
long_duration      start and goal uniform, T uniform in [2.0, 2.5] s
=================  ==========================================================================

A draw is not checked against the motor limits: the callers draw again where the quintic of a
request breaks them (the planner refuses those).
Pure: no ROS imports.
"""
from __future__ import annotations

import enum

import numpy as np

from flexarm_planner.physics.arm import ArmParameters

__all__ = ["RequestFamily", "GENERAL_DURATIONS", "NEAR_LIMIT", "SHORT_MOVE", "family_durations",
           "draw_request"]


class RequestFamily(enum.Enum):
    """A kind of request (the module docstring's table); the value is the family's name."""
    UNIFORM = "uniform"
    AT_LIMIT = "at_limit"
    NEAR_LIMIT = "near_limit"
    SHORT_MOVE = "short_move"
    SINGLE_JOINT = "single_joint"
    SHORT_DURATION = "short_duration"
    LONG_DURATION = "long_duration"


#: how close to a limit a near-limit joint is, rad
NEAR_LIMIT = 0.2
#: every joint of a short move moves less than this, rad
SHORT_MOVE = 0.3
#: The general domain's durations, s (the shipped general model's, docs/planning.md).
GENERAL_DURATIONS = (0.5, 2.5)
_DURATIONS = {RequestFamily.SHORT_DURATION: (0.5, 0.8),
              RequestFamily.LONG_DURATION: (2.0, 2.5)}


def family_durations(family: RequestFamily) -> tuple[float, float]:
    """The family's duration range, s."""
    return _DURATIONS.get(family, GENERAL_DURATIONS)


def draw_request(arm: ArmParameters, family: RequestFamily, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """One request of ``family`` for ``arm`` drawn from ``rng`` (the module docstring's
    table): start and goal (n,) rad, duration s."""
    lo, hi = arm.lower, arm.upper
    s, g = rng.uniform(lo, hi), rng.uniform(lo, hi)
    d = float(rng.uniform(*family_durations(family)))
    if family in (RequestFamily.AT_LIMIT, RequestFamily.NEAR_LIMIT):
        state = g if rng.random() < 0.5 else s
        joints = rng.choice(arm.n, size=int(rng.integers(1, arm.n + 1)), replace=False)
        upper = rng.random(joints.size) < 0.5
        limit = np.where(upper, hi[joints], lo[joints])
        if family is RequestFamily.AT_LIMIT:
            state[joints] = limit
        else:
            inward = rng.uniform(0.0, NEAR_LIMIT, joints.size)
            state[joints] = np.where(upper, limit - inward, limit + inward)
    elif family is RequestFamily.SHORT_MOVE:
        g = np.clip(s + rng.uniform(-SHORT_MOVE, SHORT_MOVE, arm.n), lo, hi)
    elif family is RequestFamily.SINGLE_JOINT:
        g = s.copy()
        j = int(rng.integers(arm.n))
        g[j] = rng.uniform(lo[j], hi[j])
    return s, g, d
