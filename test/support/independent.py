"""Independent checks of a plan's claim "no worse than QC" under the paper's model (issue 32).

``res.objective <= res.objective_qc`` compares two numbers that the planner's own selection
produced from one compiled scoring call and filtered on (``Js <= J_qc``): it holds by
construction, whatever that scoring gets wrong.  :func:`assert_no_worse_than_qc` instead
recomputes both J from the answered trajectory and from the quintic built here, by the
reference integration of the paper's model (scipy DOP853 with the integral of V as a state,
:func:`~flexarm_planner.physics.reference.reference_response`, not the fast stepper the
planner scores with), and checks that the reported figures are those J."""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.reference import exact_objective, reference_response
from flexarm_planner.planning.qc import qc_trajectory

#: the planner scores at 4 ms (capped at 500 steps per motion for long ones): within 2.1e-3 of
#: 1 ms (physics.vibration.objective_step), and 1 ms within 3e-3 of the exact J
SCORING_RTOL = 5e-3


def paper_J(arm, trajectory) -> float:
    """J (eq. 53) of ``trajectory`` on the paper's model, by DOP853 (rtol 1e-9)."""
    return exact_objective(reference_response(arm, trajectory, rtol=1e-9, atol=1e-11))


def assert_no_worse_than_qc(arm, res, start, goal, *, strictly: bool = False,
                            slack: float = SCORING_RTOL) -> tuple[float, float]:
    """``res`` (a PlanResult of ``start`` -> ``goal``, (n, 3) states) reports J values its
    trajectory and the quintic really have (within the scoring step's error), and its plan is
    no worse than the quintic under the exact paper model: J <= J_qc (1 + slack), the slack
    being the scoring step's error (positions (n,) mean at rest); ``strictly``: below J_qc (1 - slack), a real suppression.
    Returns (J, J_qc), exact."""
    start, goal = (rest_state(x) if np.ndim(x) == 1 else np.asarray(x, float)
                   for x in (start, goal))
    qc = qc_trajectory(start, goal, res.trajectory.duration)
    J, J_qc = paper_J(arm, res.trajectory), paper_J(arm, qc)
    assert res.objective_qc == pytest.approx(J_qc, rel=slack, abs=1e-9)
    assert res.objective == pytest.approx(J, rel=slack, abs=1e-9 + slack * 1e-3 * J_qc)
    if strictly:
        assert J < (1.0 - slack) * J_qc, (J, J_qc)
    else:
        assert J <= (1.0 + slack) * J_qc, (J, J_qc)
    return J, J_qc
