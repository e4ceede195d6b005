"""The anytime PSO (issue 18): a deadline cuts the swarm or the polish, the best point so far is
returned, never worse than QC; a deadline that does not cut gives the very same search."""
import time

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.pso import CHUNK_SECONDS, PsoSettings, SearchCut, pso_search

ARM = default_arm()
REST = rest_state([0.0, 0.0, 0.0])
GOAL = rest_state([1.0, 0.5, -1.0])
SMALL = PsoSettings(particles=12, iterations=4, polish_iterations=3)
#: what a cut search may overrun its deadline by in these tests: one chunk of evaluations
#: (CHUNK_SECONDS) slowed down by a loaded machine, and the final evaluations
OVERRUN = 0.05


@pytest.fixture(scope="module", autouse=True)
def compiled():
    pso_search(ARM, REST, GOAL, 1.0, PsoSettings(particles=3, iterations=1, polish_iterations=1))


def test_a_deadline_that_does_not_cut_gives_the_same_search_bit_for_bit():
    free = pso_search(ARM, REST, GOAL, 1.0, SMALL, seed=4)
    timed = pso_search(ARM, REST, GOAL, 1.0, SMALL, seed=4, deadline=time.perf_counter() + 600)
    assert not timed.deadline_reached and timed.polish_completed
    assert timed.cut_during is SearchCut.NONE
    assert np.array_equal(timed.via_points, free.via_points)
    assert timed.objective == free.objective and timed.objective_qc == free.objective_qc
    assert np.array_equal(timed.history, free.history)
    assert timed.swarm_iterations == SMALL.iterations


def test_the_deadline_cuts_the_default_swarm_and_the_best_so_far_is_returned():
    allowance = 0.2  # the default search takes seconds
    t0 = time.perf_counter()
    res = pso_search(ARM, REST, GOAL, 1.0, PsoSettings(), seed=0, deadline=t0 + allowance)
    took = time.perf_counter() - t0
    assert res.deadline_reached and not res.polish_completed
    assert res.cut_during is SearchCut.SWARM
    assert res.swarm_iterations < PsoSettings().iterations
    assert len(res.history) == res.swarm_iterations + 1
    assert took <= allowance + OVERRUN, took
    assert res.objective <= res.objective_qc  # never worse than QC
    assert res.objective <= res.history[-1]  # the cut iteration's evaluated chunks count too


def test_the_deadline_cuts_the_polish():
    settings = PsoSettings(particles=6, iterations=2, polish_iterations=10000,
                           tolerance=0.0)  # the swarm ends quickly, the polish would not
    res = pso_search(ARM, REST, GOAL, 1.0, settings, seed=1, deadline=time.perf_counter() + 0.4)
    assert res.deadline_reached and res.swarm_iterations == 2 and not res.polish_completed
    assert res.cut_during is SearchCut.POLISH
    assert res.objective <= res.objective_swarm <= res.objective_qc


def test_a_deadline_already_passed_answers_x0_the_quintic():
    res = pso_search(ARM, REST, GOAL, 1.0, PsoSettings(), seed=0, deadline=time.perf_counter())
    assert res.deadline_reached and res.swarm_iterations == 0
    assert res.cut_during is SearchCut.SWARM
    assert np.array_equal(res.via_points, res.x0)
    assert res.objective == res.objective_qc > 0



def test_the_polish_survives_a_diverged_probe():
    """A probe whose cost is absurd (a coupled RK4 step that diverged: J ~ 1e305) counts as
    infeasible: the difference quotient stays finite (it overflowed to inf, with a warning,
    before) and the polish still descends the quadratic beside the wall."""
    import warnings

    from flexarm_planner.planning.pso import _polish

    lo, hi = np.zeros(3), np.ones(3)

    def cost(P):
        f = np.sum((P - 0.3) ** 2, axis=1)
        return np.where(P[:, 0] > 0.85, 1e305, f)

    x = np.array([0.85 - 5e-8, 0.8, 0.8])  # the first difference probe lands beyond 0.85
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        best, f, count, completed = _polish(cost, x, float(cost(x[None])[0]), lo, hi, 20)
    assert completed and np.isfinite(f)
    assert f < 0.8 * float(cost(x[None])[0])
