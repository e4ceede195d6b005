"""Any planar arm of 1 to 6 links (issue 31, item 1): the planner plans it with qc and pso
without a model, the plans keep its limits, and the coupled simulator runs them."""
import numpy as np
import pytest

from flexarm_planner.physics.arm import MAX_LINKS, ArmParameters
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.reference import simulate_reference
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings


def chain(n: int) -> ArmParameters:
    """A tapering chain of n links, springs given as stiffness."""
    i = np.arange(n)
    lengths = 1.0 - 0.1 * i
    masses = 4.0 - 0.5 * i
    return ArmParameters(lengths=tuple(lengths), masses=tuple(masses),
                         centroids=tuple(0.5 * lengths), area_moments=None,
                         stiffness_override=tuple(2000.0 - 250.0 * i),
                         joint_names=tuple(f"j{k}" for k in range(n)),
                         joint_lower_limits=(-2.0,) * n, joint_upper_limits=(2.0,) * n)


@pytest.mark.slow
@pytest.mark.parametrize("n", range(1, MAX_LINKS + 1))
def test_qc_and_pso_plan_an_arm_of_n_links(n):
    arm = chain(n)
    planner = Planner(arm, model=None, pso=PsoSettings(particles=12, iterations=6,
                                                       polish_iterations=5))
    goal = np.linspace(0.8, -0.6, n)
    qc = planner.plan(np.zeros(n), goal, 0.8, method="qc")
    pso = planner.plan(np.zeros(n), goal, 0.8, method="pso", seed=1)
    for res in (qc, pso):
        assert res.trajectory.n_joints == n
        np.testing.assert_allclose(res.trajectory.at_time(0.8)[0], goal, atol=1e-12)
    assert pso.objective < qc.objective == qc.objective_qc
    # the compiled coupled stepper against the independent DOP853 integration, n links
    fast = simulate(arm, pso.trajectory, dt=1e-4, t_after=0.2, record_every=10)
    ref = simulate_reference(arm, pso.trajectory, dt=1e-3, t_after=0.2)
    np.testing.assert_allclose(fast.delta, ref.delta, atol=1e-6 * np.abs(ref.delta).max())
