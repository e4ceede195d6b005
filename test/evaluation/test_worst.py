"""The worst requests of a family and their causes (issue 34, item 3): ranked by the gap to
PSO, refused when the reference is another set, and diagnosed from a replan."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.evaluation.worst import Cause, diagnose, worst_requests
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.qc import x0_via_points
from flexarm_planner.physics.trajectory import rest_state

MODEL = Path(__file__).resolve().parents[2] / "models" / "default.npz"


def _sample(index, start, goal, duration, bpnn, pso, via):
    knots = np.concatenate([rest_state(start)[None], via, rest_state(goal)[None]])
    return {"index": index, "start": list(start), "goal": list(goal), "duration": duration,
            "methods": {
                "bpnn": {"feasible": True, "candidate": "network",
                         "suppression": {"paper": bpnn[0], "coupled": bpnn[1]}},
                "pso": {"feasible": True, "trajectory": {"knots": knots.tolist()},
                        "suppression": {"paper": pso[0], "coupled": pso[1]}}}}


def _set():
    start, goal, T = np.zeros(3), np.array([1.0, 0.5, -1.0]), 1.0
    via = x0_via_points(rest_state(start), rest_state(goal), T, 3)
    return [_sample(0, start, goal, T, (0.8, 0.8), (0.9, 0.9), via),
            _sample(1, start, goal, T, (0.2, 0.4), (0.9, 0.8), via),  # gap 0.55
            _sample(2, start, goal, T, (0.9, 0.9), (0.8, 0.8), via)]  # BPNN better: gap < 0


def test_requests_are_ranked_by_the_mean_gap_to_pso_largest_first():
    rows = worst_requests(_set(), count=2)
    assert [w.index for w in rows] == [1, 0]
    assert rows[0].gap == pytest.approx(0.55)
    assert rows[0].pso_via_points.shape == (3, 3, 3)


def test_a_reference_of_other_requests_is_refused():
    other = _set()
    other[1]["goal"] = [0.0, 0.0, 0.1]
    with pytest.raises(ValueError, match="request 1 differs from the reference's"):
        worst_requests(_set(), reference=other)
    with pytest.raises(ValueError, match="the reference has 2 requests, the run 3"):
        worst_requests(_set(), reference=_set()[:2])


def test_a_pso_plan_along_a_joint_limit_is_diagnosed_as_limits():
    planner = Planner(default_arm(), model=MODEL)
    (w,) = worst_requests(_set(), count=1)
    via = w.pso_via_points.copy()
    via[1, 2, 0] = planner.arm.upper[2] - 0.01  # PSO's second via-point of joint 3 at the limit
    w = dataclasses.replace(w, pso_via_points=via)
    cause, detail = diagnose(planner, w)
    assert cause is Cause.LIMITS
    assert "via-point 2 of joint 3 is 0.010 rad from its limit" in detail


def test_a_gap_on_the_coupled_model_alone_is_the_paper_models_optimum():
    planner = Planner(default_arm(), model=MODEL)
    (w,) = worst_requests(_set(), count=1)
    w = dataclasses.replace(w, bpnn=(0.9, 0.1), pso=(0.89, 0.9))
    cause, detail = diagnose(planner, w)
    assert cause is Cause.MODEL
    assert "paper model 90.0 % against PSO's 89.0 %, coupled 10.0 % against 90.0 %" in detail


@pytest.mark.slow
def test_a_request_the_rescue_search_answered_is_diagnosed_as_rescue():
    """The at_limit development request 55: the coupled check replaced every refined point by
    the quintic, and the rescue search answered (outcome SEARCHED)."""
    from flexarm_planner.evaluation.families import RequestFamily, family_requests
    from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED

    arm = default_arm()
    S, G, T = family_requests(arm, RequestFamily.AT_LIMIT, 56, DEVELOPMENT_SEED)
    via = x0_via_points(rest_state(S[55]), rest_state(G[55]), T[55], 3)
    (w,) = worst_requests([_sample(55, S[55], G[55], T[55], (0.3, 0.3), (0.9, 0.9), via)],
                          count=1)
    cause, detail = diagnose(Planner(arm, model=MODEL), w)
    assert cause is Cause.RESCUE
    assert detail.startswith("the quintic answered: the rescue search seeded by")
