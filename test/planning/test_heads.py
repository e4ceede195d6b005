"""A general model with several heads (issue 13, item 3: several candidate outputs scored
online): the model file keeps them, the planner scores every head in its first round and
keeps the best, and a file whose heads do not match its weights is refused."""
from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.bpnn import READABLE_VERSIONS, BpnnModel, ModelFileError
from flexarm_planner.planning.planner import Candidate, CandidateSource, PlanOutcome, Planner
from flexarm_planner.resources import default_model_path

ARM = default_arm()
#: the numba kernels' first load in this process: seconds
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def primary():
    """The shipped model cut down to its primary head (a one-head general model)."""
    model = BpnnModel.load(default_model_path(), ARM)
    O = model.W2.shape[1] // model.heads
    return dataclasses.replace(model, W2=model.W2[:, :O].copy(), b2=np.zeros(O), heads=1)


def _with_heads(model: BpnnModel, *blocks: np.ndarray) -> BpnnModel:
    W2 = np.concatenate(blocks, axis=1)
    return dataclasses.replace(model, W2=W2, b2=np.zeros(W2.shape[1]), heads=len(blocks))


def test_a_model_file_keeps_its_heads(primary, tmp_path):
    model = _with_heads(primary, primary.W2, -primary.W2, 0.5 * primary.W2)
    model.save(tmp_path / "three.npz")
    loaded = BpnnModel.load(tmp_path / "three.npz", ARM)
    assert loaded.heads == 3 and loaded.format_version == READABLE_VERSIONS[-1]
    np.testing.assert_array_equal(loaded.W2, model.W2)
    req = Planner(ARM, model=loaded).request([0.2, 0.4, -0.1], [1.1, -0.3, 0.6], 1.4, "bpnn")
    heads = loaded.head_via_points(req.features, req.x0, req.scale)
    np.testing.assert_allclose(heads[1] - req.x0, -(heads[0] - req.x0), atol=1e-12)
    np.testing.assert_allclose(heads[2] - req.x0, 0.5 * (heads[0] - req.x0), atol=1e-12)


def test_a_file_of_the_one_head_format_has_one_head(primary, tmp_path):
    """Format version 3 (before the heads) stores no ``heads``: it is read as one head."""
    path = tmp_path / "v3.npz"
    primary.save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["heads"]
    meta["format_version"] = 3
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    assert BpnnModel.load(path, ARM).heads == 1


@pytest.mark.parametrize("heads, match", [(2, "and 2 heads"), (0, "positive integer"),
                                          ("2", "positive integer")])
def test_heads_that_do_not_match_the_weights_are_refused(primary, tmp_path, heads, match):
    path = tmp_path / "bad.npz"
    _with_heads(primary, primary.W2, primary.W2, primary.W2).save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["heads"] = heads
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    assert zipfile.is_zipfile(path)
    with pytest.raises(ModelFileError, match=match):
        BpnnModel.load(path, ARM)


def test_only_a_general_model_has_several_heads(primary):
    with pytest.raises(ValueError, match="general network only"):
        dataclasses.replace(primary, inputs="paper", symmetric=False, heads=2)


def test_the_planner_scores_every_head_and_keeps_the_best(primary):
    """A primary head that answers X0 (zero weights) and a second head that is the network:
    the second head's plan wins, the plan the network alone makes."""
    two = _with_heads(primary, np.zeros_like(primary.W2), primary.W2)
    kw = dict(refine=0, blended_steps=0, exemplars=0)
    request = ([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3)
    alone = Planner(ARM, model=primary, **kw).plan(*request, "bpnn")
    assert alone.candidate == Candidate(CandidateSource.NETWORK)  # (else the test is moot)
    res = Planner(ARM, model=two, **kw).plan(*request, "bpnn")
    assert res.candidate == Candidate(CandidateSource.NETWORK, head=2)
    assert res.candidate.fields() == {"candidate_source": "network", "candidate_head": 2,
                                      "candidate_exemplar": 0, "candidate_scale": 1.0,
                                      "refinement_steps": 0}
    assert res.outcome is PlanOutcome.PLANNED and not res.fallback and not res.warnings
    # (equal but for the last bits: the wider matrix product sums in another order)
    assert res.objective == pytest.approx(alone.objective, rel=1e-12)
    np.testing.assert_allclose(res.trajectory.knots, alone.trajectory.knots, rtol=1e-12,
                               atol=1e-12)


@pytest.mark.parametrize("factor, outcome, candidate", [
    (10.0, "SCALED_CORRECTION", dict(candidate_source="network", candidate_head=1,
                                     candidate_exemplar=0, candidate_scale=0.25,
                                     refinement_steps=0)),
    (40.0, "QC_NOT_BEATEN", dict(candidate_source="qc", candidate_head=0, candidate_exemplar=0,
                                 candidate_scale=0.0, refinement_steps=0)),
])
def test_a_correction_far_too_large_is_scaled_down_then_replaced_by_the_quintic(
        primary, factor, outcome, candidate):
    """The primary head's correction made ``factor`` x larger (its output range scaled): at 10 x
    the first round's 1, 3/4 and 1/2 of it lose to QC, the second round's 1/4 answers; at 40 x
    that loses too and the quintic answers; each a fallback with its warning (without
    refinement, which would start from X0 instead, and without the rescue search, which would
    search from the quintic's answer: test_rescue.py)."""
    from flexarm_planner.planning.bpnn import MinMax

    norm = primary.output_norm
    big = dataclasses.replace(primary, output_norm=MinMax(factor * norm.lo, factor * norm.hi))
    res = Planner(ARM, model=big, refine=0, blended_steps=0, exemplars=0, rescue=False).plan(
        [0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn")
    assert res.outcome is PlanOutcome[outcome] and res.fallback and res.outcome.fallback
    assert res.candidate.fields() == candidate
    d = res.to_dict()
    assert d["outcome"] == outcome and {k: d[k] for k in candidate} == candidate
    assert len(res.warnings) == 1 and res.objective <= res.objective_qc


def test_the_refinement_starts_from_the_best_head(primary):
    two = _with_heads(primary, np.zeros_like(primary.W2), primary.W2)
    request = ([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3)
    alone = Planner(ARM, model=primary, exemplars=0).plan(*request, "bpnn")
    res = Planner(ARM, model=two, exemplars=0).plan(*request, "bpnn")
    assert res.candidate.head == 2 and res.candidate.refined == alone.candidate.refined > 0
    assert res.objective == pytest.approx(alone.objective, rel=1e-9)
