"""The compiled kernels (flexarm_planner.physics.kernels): one arm argument, separate
recording kernels that step exactly as the non-recording ones."""
import numpy as np
import pytest

from flexarm_planner.physics import kernels
from flexarm_planner.physics.arm import ArmArrays, default_arm
from flexarm_planner.physics.kernel_types import BandCost, BlendedCost, CoupledHistory
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import n_steps
from flexarm_planner.planning.qc import qc_trajectory, via_point_coefficients, x0_via_points

ARM = default_arm()
TRAJ = qc_trajectory(rest_state([0.0, 0.0, 0.0]), rest_state([1.0, 0.5, -1.0]), 1.0)


def test_the_arm_is_one_named_read_only_argument():
    a = ARM.arrays()
    assert isinstance(a, ArmArrays) and a is ARM.arrays()  # computed once
    assert a.l.tolist() == list(ARM.lengths) and a.k is ARM.stiffness
    assert a.lower is ARM.lower and a.upper is ARM.upper
    for x in a:
        assert x.dtype == float and x.flags.c_contiguous and not x.flags.writeable


def test_paper_record_kernel_steps_as_the_objective_kernel():
    """Its last deflection state gives the objective kernel's final V bit for bit."""
    h, steps = 1e-3, n_steps(TRAJ.duration, 1e-3)
    n = ARM.n
    ht = np.empty(steps + 1)
    th, om, d, v = (np.empty((steps + 1, n)) for _ in range(4))
    kernels.paper_record_kernel(TRAJ.knot_times, TRAJ.coefficients, 0.0, h, steps, ARM.arrays(),
                                ht, th, om, d, v)
    np.testing.assert_array_equal(ht, 0.0 + np.arange(steps + 1) * h)
    # one step more than 0 steps: J of a 1-step objective is V(h) + V(h)/2 (trapezoid from V=0)
    J1 = np.empty(1)
    kernels.paper_objective_kernel(TRAJ.knot_times, TRAJ.coefficients[None], 0.0, h, 1,
                                   ARM.arrays(), J1)
    M = np.empty((n, n))
    tau, work = np.empty(n), np.empty((6, n))
    kernels.rigid_kernel(th[1], om[1], np.zeros(n), ARM.arrays(), M, tau, work)
    V1 = 0.5 * np.sum(ARM.stiffness * d[1] ** 2) + 0.5 * np.sum(np.diag(M) * v[1] ** 2)
    assert J1[0] == pytest.approx(V1 + 0.5 * h * V1 / h, rel=1e-12)
    assert d[0].tolist() == v[0].tolist() == [0.0] * n and np.abs(d[-1]).max() > 0


def test_stiffness_kernel_gives_each_arms_objective_kernel_J_bit_for_bit():
    """J on several spring sets at once (a band's arms at one payload) is, per arm, what the
    objective kernel of that arm gives, to the last bit, and it depends on the springs."""
    start, goal = rest_state([0.0, 0.0, 0.0]), rest_state([1.0, 0.5, -1.0])
    x0 = x0_via_points(start, goal, 1.2)
    rng = np.random.default_rng(3)
    via = x0 + rng.normal(scale=[0.05, 0.2, 1.0], size=(4,) + x0.shape)
    times, coeffs = via_point_coefficients(start, goal, via, 1.2)
    h, steps = 1.2 / n_steps(1.2, 1e-3), n_steps(1.2, 1e-3)
    arms = [ARM.scaled(stiffness_factor=f) for f in (0.8, 1.0, 1.3)]
    J = np.empty((3, 4))
    kernels.paper_objective_stiffness_kernel(times, coeffs, 0.0, h, steps, ARM.arrays(),
                                             np.stack([a.arrays().k for a in arms]), J)
    for f, a in enumerate(arms):
        Jf = np.empty(4)
        kernels.paper_objective_kernel(times, coeffs, 0.0, h, steps, a.arrays(), Jf)
        np.testing.assert_array_equal(J[f], Jf)
    assert len(set(J[:, 0].tolist())) == 3


def test_linear_stiffness_kernel_gives_each_arms_linear_objective_bit_for_bit():
    """The linearised coupled J on several spring sets at once is, per arm, what the linearised
    objective kernel of that arm gives, to the last bit, and it depends on the springs."""
    start, goal = rest_state([0.0, 0.0, 0.0]), rest_state([1.0, 0.5, -1.0])
    x0 = x0_via_points(start, goal, 1.2)
    via = x0 + np.random.default_rng(3).normal(scale=[0.05, 0.2, 1.0], size=(4,) + x0.shape)
    times, coeffs = via_point_coefficients(start, goal, via, 1.2)
    arms = [ARM.scaled(stiffness_factor=f) for f in (0.8, 1.0, 1.3)]
    J = np.empty((3, 4))
    kernels.linear_objective_stiffness_kernel(times, coeffs, 0.03, 40, ARM.arrays(),
                                              np.stack([a.arrays().k for a in arms]), J)
    for f, a in enumerate(arms):
        Jf = np.empty(4)
        kernels.linear_objective_kernel(times, coeffs, 0.03, 40, a.arrays(), Jf)
        np.testing.assert_array_equal(J[f], Jf)
    assert len(set(J[:, 0].tolist())) == 3


@pytest.mark.parametrize("paper_weight", [1.0, 0.6])
def test_band_normal_equations_are_each_arms_blended_system_summed_in_turn(paper_weight):
    """A band step's system of arms that differ in their springs only (one run of the commanded
    motion) is, to the last bit, what the blended system of each arm, added in turn, gives;
    with paper weight 1 the linearised model is not run (its seed J NaN)."""
    start, goal = rest_state([0.0, 0.0, 0.0]), rest_state([1.0, 0.5, -1.0])
    x0 = x0_via_points(start, goal, 1.2)
    via = np.ascontiguousarray(x0 + np.random.default_rng(3).normal(scale=[0.05, 0.2, 1.0],
                                                                    size=x0.shape))
    arms = [ARM.scaled(stiffness_factor=f) for f in (1.0, 0.8, 1.2)]
    J_paper_qc = np.array([3.0, 2.0, 5.0])
    J_linear_qc = np.array([1.5, 0.7, 2.2])
    P = via.size
    A0, b0, seed = np.zeros((P, P)), np.zeros(P), np.empty(1)
    seeds = []
    for f, a in enumerate(arms):
        kernels.blended_normal_equations_kernel(
            start, goal, via, 1.2, 40, a.arrays(), 4,
            BlendedCost(paper_weight, J_paper_qc[f], 6, 2, J_linear_qc[f]), A0, b0, seed)
        seeds.append(seed[0])
    A1, b1, seeds1 = np.zeros((P, P)), np.zeros(P), np.empty(3)
    kernels.band_normal_equations_kernel(
        start, goal, via, 1.2, 40, ARM.arrays(), 4,
        BandCost(paper_weight, 6, 2, np.stack([a.arrays().k for a in arms]), J_paper_qc,
                 J_linear_qc), A1, b1, seeds1)
    np.testing.assert_array_equal(A1, A0)
    np.testing.assert_array_equal(b1, b0)
    np.testing.assert_array_equal(seeds1, seeds)
    assert np.isnan(seeds1).all() == (paper_weight == 1.0)
    assert np.abs(b1).max() > 0.0


def test_rk4_advance_and_rk4_record_reach_the_same_state_bit_for_bit():
    h, steps = 1e-4, 2000
    a_phi, a_rate = np.zeros(ARM.n), np.zeros(ARM.n)
    kernels.rk4_advance(TRAJ.knot_times, TRAJ.coefficients, 0.0, h, steps, a_phi, a_rate,
                        ARM.arrays())
    b_phi, b_rate = np.zeros(ARM.n), np.zeros(ARM.n)
    rows = steps // 100 + 1
    out_t = np.empty(rows)
    out = [np.empty((rows, ARM.n)) for _ in range(4)]
    r = kernels.rk4_record(TRAJ.knot_times, TRAJ.coefficients, 0.0, h, steps, b_phi, b_rate,
                           ARM.arrays(), CoupledHistory(out_t, *out), 100)
    assert r == rows
    assert a_phi.tolist() == b_phi.tolist() and a_rate.tolist() == b_rate.tolist()
    assert out[2][-1].tolist() == b_phi.tolist()  # the last row is the final state


def test_every_kernel_is_cached_against_all_the_packages_sources():
    """numba checks a cached kernel against its own file only, but a kernel's compiled code
    holds that of the kernels it calls from the package's other modules: every kernel is
    stamped with all of them (editing any module recompiles every kernel)."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    seen = 0
    for info in pkgutil.iter_modules(kernels.__path__):
        module = importlib.import_module(f"{kernels.__name__}.{info.name}")
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == module.__name__:
                locator = obj._cache._impl.locator
                assert isinstance(locator, (kernels.PackageCacheLocator,
                                            kernels.PackageUserCacheLocator)), obj.__name__
                assert locator.get_source_stamp() == kernels.source_stamp()
                seen += 1
    assert seen >= 40
