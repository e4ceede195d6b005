"""The coupled model linearised about the commanded motion (physics/reference.py), checked
against independent computations: its decoupled variant is the paper's model (the fast stepper
of vibration.py), and the full linearisation converges to the coupled model (the RK4 of
coupled.py) at second order as the motion shrinks, while the paper's decoupling does not."""
import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.reference import LINEAR_TERMS, linearized_objective
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning.qc import qc_trajectory

ARM = default_arm()


def _motion(scale: float, duration: float = 0.6):
    return qc_trajectory(rest_state(scale * np.array([0.2, 0.5, -0.3])),
                         rest_state(scale * np.array([1.0, -0.4, 0.9])), duration)


def _coupled(tr):
    return coupled_objective_batch(ARM, tr.knot_times, tr.coefficients[None], 1e-4)[0]


def test_the_decoupled_variant_is_the_papers_model():
    tr = _motion(1.0, 1.0)
    J_paper = objective_batch(ARM, tr.knot_times, tr.coefficients[None], 1e-4)[0]
    assert linearized_objective(ARM, tr, "paper", 1e-4) == pytest.approx(J_paper, rel=1e-6)


def test_the_full_linearisation_converges_to_the_coupled_model_at_second_order():
    """J - J_coupled = O(amplitude^2) relative: a tenth of the motion, a hundredth of the
    relative error; the paper's decoupling keeps its error (about 33 % for this 0.6 s move)."""
    err = {}
    for scale in (0.1, 0.01):
        tr = _motion(scale)
        Jc = _coupled(tr)
        err[scale] = {t: abs(linearized_objective(ARM, tr, t, 1e-4) / Jc - 1) for t in LINEAR_TERMS}
    assert err[0.1]["full"] < 1e-3
    assert err[0.01]["full"] < 0.02 * err[0.1]["full"]
    assert err[0.01]["mass"] < 0.02 * err[0.1]["mass"]  # G vanishes with the motion too
    assert err[0.1]["paper"] > 0.25 and err[0.01]["paper"] > 0.25


def test_bad_arguments_are_refused():
    tr = _motion(1.0)
    with pytest.raises(ValueError, match="terms must be one of paper, mass, full"):
        linearized_objective(ARM, tr, "exact")
    with pytest.raises(ValueError, match="dt must be positive"):
        linearized_objective(ARM, tr, "full", 0.0)
    two = qc_trajectory(rest_state([0.0, 0.0]), rest_state([0.5, 0.5]), 1.0)
    with pytest.raises(ValueError, match="trajectory has 2 joints, the arm 3"):
        linearized_objective(ARM, two)
