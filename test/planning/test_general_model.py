"""The planner with a general model (issue 13, item 1): rest-to-rest requests anywhere in the
joint limits and 0.5-2.5 s are answered by the network path, no fallback and no warning;
moving boundary states and other durations by the documented fallback, with its warning."""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.planner import CandidateSource, PlanOutcome, Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.trainer.amortized import AmortizedSettings, train_general
from support.independent import assert_no_worse_than_qc

#: torch and a (tiny) training or the compiled kernels' first load: seconds each
pytestmark = pytest.mark.slow

ARM = default_arm()
TINY = AmortizedSettings(hidden=8, steps=3, batch_size=8, objective_steps=40, validation_size=8,
                         validate_every=3, checkpoint_every=3)


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    path = tmp_path_factory.mktemp("general") / "general.npz"
    train_general(ARM, path, TINY, resume=False)
    # the rescue search off: these tests are of the domain and the network path (a tiny
    # model's poor plans would all be searched again: test_rescue.py)
    return Planner(ARM, model=path, rescue=False,
                   fallback_pso=PsoSettings(particles=6, iterations=3, polish_iterations=2))


@pytest.mark.parametrize("start, goal, duration", [
    ([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.0),
    ([-2.3, 2.3, -2.0], [2.3, -2.3, 2.0], 2.5),      # across the whole workspace, slowest
    ([0.0, 0.0, 0.0], [0.5, 0.2, -0.3], 0.5),       # fastest
    ([1.2, -0.7, 0.4], [1.2, -0.7, 0.4 + 1e-3], 1.7),  # a tiny move
])
def test_rest_to_rest_requests_of_the_domain_take_the_network_path(planner, start, goal, duration):
    """No PSO search and no domain warning (this tiny model's corrections may lose to QC;
    then the refinement starts from QC, and only if it fails too does QC answer, with the
    selection's warning: never worse than QC)."""
    res = planner.plan(start, goal, duration, "bpnn")
    assert res.candidate.source is not CandidateSource.PSO
    assert not any("training domain" in w for w in res.warnings)
    # QC answers as a fallback only when neither the network nor a refinement step beat it
    # (QC_NOT_BEATEN, or the scaled-down correction rang more); without one when the coupled
    # check or guard replaced the plan (QC_RINGS_MORE, its note says so)
    assert res.outcome not in (PlanOutcome.OUTSIDE_DOMAIN, PlanOutcome.DEADLINE_CUT)
    assert res.fallback == res.outcome.fallback
    assert (res.candidate.source is CandidateSource.QC and res.candidate.refined == 0) == (
        res.outcome in (PlanOutcome.QC_NOT_BEATEN, PlanOutcome.QC_SCALED_RINGS_MORE,
                        PlanOutcome.QC_RINGS_MORE))
    # never worse than QC: both J recomputed from the answered and a fresh quintic trajectory
    # (DOP853 of the paper model), the reported ones within the scoring step's error of them
    assert_no_worse_than_qc(planner.arm, res, start, goal)


def test_the_shift_of_joint_1_changes_nothing_but_the_angles(planner):
    """The models do not depend on joint 1's angle, nor does the network: shifted requests get
    the shifted plan and the same J."""
    a = planner.plan([0.2, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn")
    b = planner.plan([0.9, 0.5, -0.3], [1.7, -0.4, 0.9], 1.3, "bpnn")
    shift = np.zeros((1, 3, 3))
    shift[0, 0, 0] = 0.7
    np.testing.assert_allclose(b.trajectory.knots, a.trajectory.knots + shift, atol=1e-9)
    assert b.objective == pytest.approx(a.objective, rel=1e-6)


@pytest.mark.parametrize("case", ["moving start", "duration 3 s", "duration 0.3 s"])
def test_requests_outside_the_domain_fall_back_with_a_warning(planner, case):
    start, duration = rest_state([0.3, 0.5, -0.3]), 1.0
    if case == "moving start":
        start[1, 1] = 0.4
    else:
        duration = float(case.split()[1])
    res = planner.plan(start, [0.8, -0.2, 0.5], duration, "bpnn")
    assert res.fallback and res.outcome.fallback
    assert res.outcome in (PlanOutcome.OUTSIDE_DOMAIN, PlanOutcome.SCALED_CORRECTION,
                           PlanOutcome.QC_NOT_BEATEN)
    assert any("outside the model's training domain" in w for w in res.warnings)


@pytest.mark.parametrize("start, goal, duration", [
    ([0.0, 0.0, 0.0], [1.0, -0.5, 0.8], 1.0),    # the paper's slice: exemplars within reach
    ([0.4, -1.0, 0.7], [-1.2, 0.3, 1.5], 1.8),   # elsewhere: none within EXEMPLAR_RADIUS
])
def test_the_planners_proposals_are_the_network_and_exemplar_calls_of_one_input(start, goal,
                                                                               duration):
    """BpnnModel.proposals (the network input computed once) answers exactly what
    head_via_points (the primary head first: predict_via_points) and nearest_via_points
    answer on their own."""
    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.planning.candidates import EXEMPLAR_RADIUS
    from flexarm_planner.resources import default_model_path

    model = BpnnModel.load(default_model_path(), ARM)
    req = Planner(ARM, model=model).request(start, goal, duration, "bpnn")
    heads, ex = model.proposals(req.features, req.x0, req.scale, 2, EXEMPLAR_RADIUS)
    np.testing.assert_array_equal(heads, model.head_via_points(req.features, req.x0, req.scale))
    np.testing.assert_array_equal(heads[0], model.predict_via_points(req.features, req.x0,
                                                                     req.scale))
    np.testing.assert_array_equal(ex, model.nearest_via_points(req.features, req.x0, req.scale, 2,
                                                               EXEMPLAR_RADIUS))
    assert heads.shape == (model.heads,) + req.x0.shape and ex.shape[1:] == req.x0.shape
    assert (len(ex) > 0) == (start == [0.0, 0.0, 0.0])  # the exemplars are the paper's slice
