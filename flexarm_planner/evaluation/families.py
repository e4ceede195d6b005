"""Request families of the general domain (issue 34): the kinds of request a robot makes besides
the uniform draw the planner was developed on.

Each family is a way of drawing rest-to-rest requests (start, goal, duration) inside the joint
limits; every family has its own random stream, derived from the evaluation seed and the
family's key by ``numpy.random.SeedSequence(seed, spawn_key=(FAMILY_STREAM, key))``, so no two
families (and no family and the uniform draw, ``default_rng([seed, 2])``) share a stream.  A
request whose quintic breaks the motor limits (the planner refuses it) is drawn again, as the
uniform draw does.  The uniform family is
:func:`flexarm_planner.evaluation.goal_sets.general_requests` itself.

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

Pure: no ROS imports.
"""
from __future__ import annotations

import enum

import numpy as np

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.planning.request import validate_request

__all__ = ["RequestFamily", "FAMILY_STREAM", "GENERAL_DURATIONS", "NEAR_LIMIT", "SHORT_MOVE",
           "family_stream", "family_requests", "accepted_requests"]


class RequestFamily(enum.Enum):
    """A kind of request (the module docstring's table); the value is the family's name."""
    UNIFORM = "uniform"
    AT_LIMIT = "at_limit"
    NEAR_LIMIT = "near_limit"
    SHORT_MOVE = "short_move"
    SINGLE_JOINT = "single_joint"
    SHORT_DURATION = "short_duration"
    LONG_DURATION = "long_duration"


#: the spawn-key purpose of the families' streams (the uniform draw keeps its own stream)
FAMILY_STREAM = 34
#: the families' stream keys (fixed: a new family takes a new key)
_KEYS = {f: k for k, f in enumerate(RequestFamily)}
#: how close to a limit a near-limit joint is, rad
NEAR_LIMIT = 0.2
#: every joint of a short move moves less than this, rad
SHORT_MOVE = 0.3
#: The general domain's durations, s (the shipped general model's, docs/planning.md).
GENERAL_DURATIONS = (0.5, 2.5)
_DURATIONS = {RequestFamily.SHORT_DURATION: (0.5, 0.8),
              RequestFamily.LONG_DURATION: (2.0, 2.5)}


def family_stream(seed: int, family: RequestFamily) -> np.random.Generator:
    """The family's own generator for evaluation seed ``seed`` (>= 0)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed),
                                                        spawn_key=(FAMILY_STREAM,
                                                                   _KEYS[family])))


def _draw(arm: ArmParameters, family: RequestFamily, rng: np.random.Generator):
    lo, hi = arm.lower, arm.upper
    s, g = rng.uniform(lo, hi), rng.uniform(lo, hi)
    d = float(rng.uniform(*_DURATIONS.get(family, GENERAL_DURATIONS)))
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


def accepted_requests(arm: ArmParameters, family: RequestFamily, count: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` requests of ``family`` drawn from ``rng``: starts and goals (count, n),
    durations (count,); a request the planner would refuse (its quintic breaks the motor
    limits) is drawn again."""
    starts, goals, durations = [], [], []
    while len(durations) < count:
        s, g, d = _draw(arm, family, rng)
        try:
            validate_request(arm, s, g, d, "qc")
        except PlanningRequestError:
            continue
        starts.append(s)
        goals.append(g)
        durations.append(d)
    n = arm.n
    return (np.array(starts).reshape(-1, n), np.array(goals).reshape(-1, n),
            np.array(durations))


def family_requests(arm: ArmParameters, family: RequestFamily, count: int, seed: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` requests of ``family`` (not the uniform one: that is ``general_requests``)
    for ``arm`` from :func:`family_stream` (:func:`accepted_requests`).  Raises ValueError
    for the uniform family."""
    if family is RequestFamily.UNIFORM:
        raise ValueError("the uniform family is evaluation.protocol.general_requests")
    return accepted_requests(arm, family, count, family_stream(seed, family))
