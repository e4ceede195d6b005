"""Plans inside the joint limits by construction (issue 34, item 2): requests with a goal or a
start exactly at a joint limit are answered on the network's path without clipping, every
via-point and the whole trajectory between them inside the limits (checked densely, not at
the planner's own check points); the joint-limit check finds a bulge between its samples."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.evaluation.families import RequestFamily, family_requests
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import LIMIT_CHECK_SAMPLES, limit_violation
from flexarm_planner.planning.candidates import boxed_via, stepped_via
from flexarm_planner.planning.outcome import PlanOutcome
from flexarm_planner.planning.planner import Planner

MODEL = Path(__file__).resolve().parents[2] / "models" / "default.npz"


@pytest.fixture(scope="module")
def planner():
    return Planner(default_arm(), model=MODEL)


def _dense_excursion(arm, traj, points=20001):
    q = traj.at_time(np.linspace(0.0, traj.duration, points))[0]  # (points, n)
    return float(max(0.0, np.max(q - arm.upper), np.max(arm.lower - q)))


def test_requests_at_a_joint_limit_are_planned_on_the_network_path_inside_the_limits(planner):
    arm = planner.arm
    S, G, T = family_requests(arm, RequestFamily.AT_LIMIT, 12, seed=7)
    for s, g, d in zip(S, G, T):
        res = planner.plan(s, g, float(d), "bpnn")
        # the network's path: no fallback, no warning (a proposal that does not beat QC
        # refines from X0, "qc +gnK", still on that path; the rescue search may answer after
        # it, its search box inside the limits too)
        assert res.warnings == [] and not res.fallback, res.warnings
        assert res.outcome in (PlanOutcome.PLANNED, PlanOutcome.NEGLIGIBLE_VIBRATION,
                               PlanOutcome.SEARCHED)
        knots = res.trajectory.knots[:, :, 0]
        assert np.all(knots >= arm.lower) and np.all(knots <= arm.upper)
        assert _dense_excursion(arm, res.trajectory) == 0.0


def test_a_proposal_beyond_a_limit_is_bent_inside_and_one_with_room_is_untouched():
    arm = default_arm()
    x0 = np.zeros((3, 3, 3))
    x0[..., 0] = arm.upper - 0.02  # via-points 2 cm below the upper limits
    via = x0.copy()
    via[0, :, 0] += 0.5  # far beyond
    via[1, :, 0] -= 0.5  # inwards, with room to spare
    out = boxed_via(via, x0, arm.lower, arm.upper)
    assert np.all(out[0, :, 0] < arm.upper) and np.all(out[0, :, 0] > x0[0, :, 0])
    np.testing.assert_array_equal(out[1:], via[1:])
    step = np.zeros_like(x0)
    step[..., 0] = 1.0
    stepped = stepped_via(x0, step, arm.lower, arm.upper)
    assert np.all(stepped[..., 0] <= arm.upper)


def test_the_joint_limit_check_finds_a_bulge_between_its_samples():
    arm = default_arm()
    h = 0.25  # one 0.25 s segment of a 1 s, four-segment plan
    # joint 1 rises through its upper limit and back between two of its 16 check samples
    step = h / (LIMIT_CHECK_SAMPLES - 1)
    peak_t, bulge = 7.5 * step, 2e-3
    c = np.zeros((1, 4, 3, 6))
    c[0, :, :, 0] = 0.0
    # p(t) = upper + bulge - a (t - peak_t)^2, with a such that the samples at 7 and 8 steps
    # lie 1e-3 below the limit
    a = (bulge + 1e-3) / (0.5 * step) ** 2
    c[0, 0, 0, :3] = [arm.upper[0] + bulge - a * peak_t**2, 2 * a * peak_t, -a]
    sampled = np.linspace(0.0, h, LIMIT_CHECK_SAMPLES)
    p = np.polynomial.polynomial.polyval(sampled, c[0, 0, 0])
    assert np.all(p <= arm.upper[0])  # the samples alone would pass it
    assert limit_violation(arm, c, 1.0)[0] == pytest.approx(bulge, abs=1e-12)


def test_the_check_catches_a_start_at_rest_on_its_limit_that_first_moves_outwards():
    # p(t) = upper + t^3 (h/3 - t): at rest on the limit at t = 0, beyond it until h/3
    arm = default_arm()
    h = 0.25
    c = np.zeros((1, 4, 3, 6))
    c[0, 0, 0, :5] = [arm.upper[0], 0.0, 0.0, h / 3, -1.0]
    t = np.linspace(0.0, h / 3, 100001)
    peak = float(np.max(t**3 * (h / 3 - t)))
    assert limit_violation(arm, c, 1.0)[0] == pytest.approx(peak, rel=1e-6)
