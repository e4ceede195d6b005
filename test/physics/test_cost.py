"""The one suppression and the one blended cost (flexarm_planner.physics.cost), and the one
JSON view (flexarm_planner.serialization)."""
import json
import math

import numpy as np
import pytest

from flexarm_planner.physics.cost import (FINETUNE_LIMIT_POWER, FINETUNE_LIMIT_WEIGHT,
                                          POLISH_LIMIT_POWER, blended_cost, format_suppression,
                                          suppression)
from flexarm_planner.serialization import jsonable


def test_suppression_is_one_minus_the_ratio_and_undefined_without_motion():
    assert suppression(0.25, 1.0) == 0.75 and isinstance(suppression(0.25, 1.0), float)
    assert suppression(2.0, 1.0) == -1.0  # worse than QC is negative, not clipped
    assert math.isnan(suppression(0.0, 0.0))  # start = goal: nothing to suppress
    s = suppression([0.5, 0.0, 3.0], [1.0, 0.0, 4.0])
    assert s[0] == 0.5 and math.isnan(s[1]) and s[2] == 0.25
    assert format_suppression(0.625) == "62.5 %" and format_suppression(math.nan) == "n/a"


def test_a_plan_without_motion_has_undefined_suppression():
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner

    res = Planner(default_arm()).plan([0, 0, 0], [0, 0, 0], 1.0, "qc")  # no motion
    assert res.objective_qc == 0.0 and math.isnan(res.suppression)


def test_blended_cost_is_the_weighted_sum_with_an_explicit_penalty():
    J, Jc, v = np.array([1.0, 0.5]), np.array([2.0, 1.0]), np.array([0.0, 0.01])
    c = blended_cost(0.6, J, 1.0, Jc, 2.0, v, 1e4, POLISH_LIMIT_POWER)
    np.testing.assert_array_equal(c, 0.6 * J / 1.0 + (1.0 - 0.6) * Jc / 2.0 + 1e4 * v ** 2)
    assert c[0] == 1.0  # QC itself costs exactly 1
    lin = blended_cost(0.6, J, 1.0, Jc, 2.0, v, FINETUNE_LIMIT_WEIGHT, FINETUNE_LIMIT_POWER)
    assert lin[1] - c[1] == pytest.approx(20.0 * 0.01 - 1e4 * 0.01 ** 2)
    # one model alone needs only its J
    np.testing.assert_array_equal(blended_cost(1.0, J, 1.0, None, 2.0, v, 0.0, 2), J)
    np.testing.assert_array_equal(blended_cost(0.0, None, 1.0, Jc, 2.0, v, 0.0, 2), Jc / 2.0)


def test_jsonable_converts_numpy_and_strict_drops_non_finite():
    x = {"a": np.arange(3), 1: (np.float64(0.5), np.int64(2)), "nan": math.nan}
    assert jsonable(x)["a"] == [0, 1, 2] and jsonable(x)["1"] == [0.5, 2]
    assert math.isnan(jsonable(x)["nan"]) and jsonable(x, strict=True)["nan"] is None
    json.dumps(jsonable(x, strict=True), allow_nan=False)  # strict JSON
