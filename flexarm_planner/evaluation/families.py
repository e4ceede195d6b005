"""The request families' evaluation sets (issue 34): the kinds of request a robot makes besides
the uniform draw the planner was developed on, each from its own random stream.

Each family is a way of drawing rest-to-rest requests (start, goal, duration) inside the joint
limits; every family has its own random stream, derived from the evaluation seed and the
family's key by ``numpy.random.SeedSequence(seed, spawn_key=(FAMILY_STREAM, key))``, so no two
families (and no family and the uniform draw, ``default_rng([seed, 2])``) share a stream.  A
request whose quintic breaks the motor limits (the planner refuses it) is drawn again, as the
uniform draw does.  The uniform family is
:func:`flexarm_planner.evaluation.goal_sets.general_requests` itself.

What each family draws: :mod:`flexarm_planner.planning.families` (its table); the trainer draws
its batches from the same families.

Pure: no ROS imports.
"""
from __future__ import annotations

import numpy as np

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.planning.families import (GENERAL_DURATIONS, NEAR_LIMIT, SHORT_MOVE,
                                               RequestFamily, draw_request)
from flexarm_planner.planning.request import validate_request

__all__ = ["RequestFamily", "FAMILY_STREAM", "GENERAL_DURATIONS", "NEAR_LIMIT", "SHORT_MOVE",
           "family_stream", "family_requests", "accepted_requests"]


#: the spawn-key purpose of the families' streams (the uniform draw keeps its own stream)
FAMILY_STREAM = 34
#: the families' stream keys (fixed: a new family takes a new key)
_KEYS = {f: k for k, f in enumerate(RequestFamily)}


def family_stream(seed: int, family: RequestFamily) -> np.random.Generator:
    """The family's own generator for evaluation seed ``seed`` (>= 0)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed),
                                                        spawn_key=(FAMILY_STREAM,
                                                                   _KEYS[family])))


def accepted_requests(arm: ArmParameters, family: RequestFamily, count: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` requests of ``family`` drawn from ``rng``: starts and goals (count, n),
    durations (count,); a request the planner would refuse (its quintic breaks the motor
    limits) is drawn again."""
    starts, goals, durations = [], [], []
    while len(durations) < count:
        s, g, d = draw_request(arm, family, rng)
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
