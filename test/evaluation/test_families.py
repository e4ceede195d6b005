"""Request families of the general domain (issue 34, item 1): each family draws what its name
says, every request is one the planner accepts, and each family has its own stream."""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.evaluation.families import (NEAR_LIMIT, SHORT_MOVE, RequestFamily,
                                                 family_requests)
from flexarm_planner.evaluation.protocol import EvaluationConfig, general_requests
from flexarm_planner.physics.arm import default_arm, load_arm
from flexarm_planner.planning.request import validate_request
from flexarm_planner.resources import SOURCE_ROOT

ARM = default_arm()
COUNT = 40
OTHERS = [f for f in RequestFamily if f is not RequestFamily.UNIFORM]


@pytest.fixture(scope="module")
def drawn():
    return {f: family_requests(ARM, f, COUNT, 2020) for f in OTHERS}


def _at_limit(x, tol=0.0):
    return (x <= ARM.lower + tol) | (x >= ARM.upper - tol)


@pytest.mark.parametrize("family", OTHERS, ids=lambda f: f.value)
def test_every_request_is_inside_the_limits_and_accepted(drawn, family):
    starts, goals, durations = drawn[family]
    assert starts.shape == goals.shape == (COUNT, ARM.n) and durations.shape == (COUNT,)
    for s, g, d in zip(starts, goals, durations):
        assert np.all((s >= ARM.lower) & (s <= ARM.upper) & (g >= ARM.lower) & (g <= ARM.upper))
        validate_request(ARM, s, g, d, "qc")


def test_at_limit_puts_a_joint_of_the_start_or_the_goal_exactly_at_a_limit(drawn):
    starts, goals, _ = drawn[RequestFamily.AT_LIMIT]
    hit = np.any(_at_limit(starts), axis=1) | np.any(_at_limit(goals), axis=1)
    assert hit.all()
    assert np.any(np.any(_at_limit(goals), axis=1)) and np.any(np.any(_at_limit(starts), axis=1))
    # one or more joints: some requests have several at a limit
    assert max(np.sum(_at_limit(s), axis=1).max() for s in (starts, goals)) >= 2


def test_near_limit_puts_joints_within_its_margin_of_a_limit_not_at_it(drawn):
    starts, goals, _ = drawn[RequestFamily.NEAR_LIMIT]
    near = np.any(_at_limit(starts, NEAR_LIMIT), axis=1) | np.any(_at_limit(goals, NEAR_LIMIT),
                                                                  axis=1)
    assert near.all()
    assert not np.any(_at_limit(starts) | _at_limit(goals))


def test_short_moves_move_every_joint_less_than_the_bound(drawn):
    starts, goals, _ = drawn[RequestFamily.SHORT_MOVE]
    assert np.all(np.abs(goals - starts) < SHORT_MOVE)
    assert np.abs(goals - starts).max() > 0.5 * SHORT_MOVE


def test_single_joint_moves_move_one_joint(drawn):
    starts, goals, _ = drawn[RequestFamily.SINGLE_JOINT]
    moving = np.sum(goals != starts, axis=1)
    assert np.all(moving == 1)
    assert len(set(np.argmax(goals != starts, axis=1))) == ARM.n  # every joint takes a turn


@pytest.mark.parametrize("family, lo, hi", [(RequestFamily.SHORT_DURATION, 0.5, 0.8),
                                            (RequestFamily.LONG_DURATION, 2.0, 2.5),
                                            (RequestFamily.AT_LIMIT, 0.5, 2.5)])
def test_durations_lie_in_the_familys_range(drawn, family, lo, hi):
    d = drawn[family][2]
    assert np.all((d >= lo) & (d <= hi)) and d.max() - d.min() > 0.3 * (hi - lo)


def test_each_family_has_its_own_seeded_stream(drawn):
    again = family_requests(ARM, RequestFamily.SHORT_DURATION, COUNT, 2020)
    np.testing.assert_array_equal(again[1], drawn[RequestFamily.SHORT_DURATION][1])
    other_seed = family_requests(ARM, RequestFamily.SHORT_DURATION, COUNT, 7)
    assert not np.allclose(other_seed[1], again[1])
    uniform = general_requests(ARM, COUNT, 2020)
    # the long-duration family draws start and goal like the uniform one: a shared stream
    # would give the same starts
    assert not np.allclose(drawn[RequestFamily.LONG_DURATION][0], uniform[0])
    assert not np.allclose(drawn[RequestFamily.LONG_DURATION][0],
                           drawn[RequestFamily.SHORT_DURATION][0])


def test_families_draw_for_any_arm():
    two = load_arm(SOURCE_ROOT / "config" / "arms" / "two_link_lab.yaml")
    starts, goals, _ = family_requests(two, RequestFamily.AT_LIMIT, 5, 2020)
    assert starts.shape == (5, 2)


def test_the_evaluation_takes_a_family_of_the_general_domain_only():
    assert EvaluationConfig(seed=2020, goal_set="development", domain="general",
                            family="at_limit").family == "at_limit"
    with pytest.raises(ValueError, match="request family 'corner': choose one of uniform, "
                                         "at_limit"):
        EvaluationConfig(seed=2020, goal_set="development", domain="general", family="corner")
    with pytest.raises(ValueError, match="of the general domain"):
        EvaluationConfig(seed=2020, goal_set="development", family="at_limit")
    with pytest.raises(ValueError, match="the uniform family is"):
        family_requests(ARM, RequestFamily.UNIFORM, 3, 2020)
