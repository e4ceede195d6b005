"""The independent judge of the planner's coupled-model safeguards (the guard, the check): J of
the coupled model by its own RK4, the dynamics the simulator integrates, at a step far finer
than the planner's (0.5 ms by default)."""
from __future__ import annotations

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.qc import qc_trajectory

ARM = default_arm()


def coupled_J(traj, dt: float = 5e-4) -> float:
    """J of ``traj`` on the default arm's coupled model, RK4 at ``dt`` s."""
    return float(coupled_objective_batch(ARM, traj.knot_times, traj.coefficients[None],
                                         dt=dt)[0])


def coupled_J_qc(request, dt: float = 5e-4) -> float:
    """The same for the quintic of ``request`` = (start, goal, duration), from rest to rest."""
    start, goal, T = request
    return coupled_J(qc_trajectory(rest_state(start), rest_state(goal), T), dt)


def calmed(safe, unsafe, request):
    """Plan ``request`` with a planner with a coupled safeguard (``safe``) and one without it
    (``unsafe``) and check what the safeguard is for: the unsafe plan rings more than the
    quintic on the coupled arm, the safe one does not and is no worse than QC under the paper
    model.  Returns (unsafe plan, safe plan)."""
    J_qc = coupled_J_qc(request)
    before = unsafe.plan(*request, "bpnn")
    assert coupled_J(before.trajectory) > J_qc
    res = safe.plan(*request, "bpnn")
    assert coupled_J(res.trajectory) < J_qc
    assert res.objective <= res.objective_qc
    return before, res
