"""Hypothesis strategies over every field of a planning request (issue 14).

``request_fields()`` draws the fields of a PlanTrajectory request as plain Python values
(lists of floats, strings, ints): a valid request with 0 to 3 fields redrawn from broad
strategies, so that many pass validation and reach the planner and the others are broken in
one or several fields: wrong lengths, NaN/inf, positions
beyond the joint limits, huge velocities/accelerations, durations out of range, unknown or
padded methods, wrong joint names, out-of-range seeds.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

LIMIT = 3 * math.pi / 4
NAMES = ("joint1", "joint2", "joint3")
METHOD_NAMES = ("qc", "pso", "bpnn")
BAD_METHODS = ("", " bpnn ", "bpnn ", "BPNN", "Qc", "rrt", "qc\n", "pso\t", "bpnn+pso")

special = st.sampled_from([math.nan, math.inf, -math.inf, 1e6, -1e6, 1e300, -0.0, 5e-324])
position = st.one_of(st.floats(-LIMIT, LIMIT), st.floats(-4.0, 4.0), special,
                     st.floats(allow_nan=True, allow_infinity=True))
rate = st.one_of(st.just(0.0), st.floats(-5.0, 5.0), st.floats(-2000.0, 2000.0), special,
                 st.floats(-2e5, 2e5))


def _vector(elements, n_weights=(3, 3, 3, 3, 0, 1, 2, 4)):
    return st.sampled_from(n_weights).flatmap(lambda n: st.lists(elements, min_size=n,
                                                                 max_size=n))


@st.composite
def state_fields(draw):
    """(positions, velocities, accelerations) lists; velocities/accelerations often empty."""
    pos = draw(_vector(position))
    vel = draw(st.one_of(st.just([]), st.just([]), _vector(rate)))
    acc = draw(st.one_of(st.just([]), st.just([]), _vector(rate)))
    return pos, vel, acc


valid_position = st.floats(-0.95 * LIMIT, 0.95 * LIMIT)
valid_rate = st.one_of(st.just(0.0), st.floats(-2.0, 2.0))


@st.composite
def valid_state_fields(draw):
    pos = draw(st.lists(valid_position, min_size=3, max_size=3))
    vel = draw(st.one_of(st.just([]), st.lists(valid_rate, min_size=3, max_size=3)))
    acc = draw(st.one_of(st.just([]), st.lists(valid_rate, min_size=3, max_size=3)))
    return pos, vel, acc


FIELDS = ("start", "goal", "duration", "method", "seed", "joint_names")


@st.composite
def request_fields(draw, uint32_seed: bool = False):
    """A dict: start, goal ((positions, velocities, accelerations)), duration, method, seed,
    joint_names: a valid request with 0 to 3 of its fields replaced by broad (mostly bad)
    values."""
    out = {"start": draw(valid_state_fields()), "goal": draw(valid_state_fields()),
           "duration": draw(st.one_of(st.just(1.0), st.floats(0.3, 5.0))),
           "method": draw(st.sampled_from(METHOD_NAMES)),
           "seed": draw(st.integers(0, 2**32 - 1)),
           "joint_names": draw(st.sampled_from([[], list(NAMES)]))}
    for field in draw(st.lists(st.sampled_from(FIELDS), max_size=3, unique=True)):
        if field in ("start", "goal"):
            out[field] = draw(state_fields())
        elif field == "duration":
            out[field] = draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                        st.floats(0.0, 70.0),
                                        st.sampled_from([0.0, -1.0, 0.049, 60.01, 1e9])))
        elif field == "method":
            out[field] = draw(st.one_of(st.sampled_from(BAD_METHODS), st.text(max_size=6)))
        elif field == "seed" and not uint32_seed:
            out[field] = draw(st.integers(-10, -1))
        elif field == "joint_names":
            out[field] = draw(st.lists(st.sampled_from(NAMES + ("x", "")), max_size=4))
    return out


def as_validator_args(fields: dict) -> dict:
    """The fields as validate_request's arguments: a state is its positions alone when
    velocities and accelerations are empty, else the (m, 3) nested list, or the ragged lists
    as given (which the validator must refuse)."""
    def state(f):
        pos, vel, acc = f
        if not vel and not acc:
            return list(pos)
        vel = vel or [0.0] * len(pos)
        acc = acc or [0.0] * len(pos)
        if len(vel) == len(pos) == len(acc):
            return np.stack([pos, vel, acc], axis=-1).tolist() if pos else []
        return [pos, vel, acc]  # ragged
    return {"start": state(fields["start"]), "goal": state(fields["goal"]),
            "duration": fields["duration"], "method": fields["method"],
            "joint_names": fields["joint_names"] or None, "seed": fields["seed"]}
