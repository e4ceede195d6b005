"""The independent judge of the planner's coupled-model safeguards (the guard, the check).

:func:`coupled_J` is J of the coupled model (../shared/physics-spec.md, "Ground-truth
simulator")

    M(phi) phi'' + c(phi, phi') = -K (phi - theta(t)),
    V = 1/2 sum k_i delta_i^2 + 1/2 sum M_ii(theta) delta_i'^2,  J = V(tf) + mean of V,

computed here from scratch, with nothing of the planner's: the mass matrix and the bias forces
of the planar chain of point masses written out below (not the compiled ``rigid_kernel``),
integrated by scipy's adaptive DOP853 (not the compiled RK4 that the planner's check and the
simulator use), with the integral of V as an extra state (no quadrature).  It reproduces the
spec's reference value for the quintic (J = 29378 within 0.5 %, ``test_the_judge_...`` in
test/planning/test_coupled_check.py).

:func:`check_step_J` is what the planner's check itself computes (the compiled RK4 at a given
step), for the tests that are about that step's error, never as the judge."""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.qc import qc_trajectory

ARM = default_arm()
#: the point-mass chain of the default arm (physics-spec, eq. 68)
_L = np.array(ARM.lengths, float)
_LG = np.array(ARM.centroids, float)
_M = np.array(ARM.masses, float)
_K = np.array(ARM.stiffness, float)
assert ARM.payload == 0.0 and not ARM.damped  # the chain below has neither


#: lever of link i in the position of mass j (j, i): l_i for i < j, l_g,j for i = j, else 0
_LEVER = np.tril(np.broadcast_to(_L, (len(_L), len(_L))), -1) + np.diag(_LG)
#: (i, k) = 1 for i >= k: x @ _FROM sums the columns i >= k of x
_FROM = np.tril(np.ones((len(_L), len(_L))))


def _chain(phi: np.ndarray, rate: np.ndarray | None = None):
    """Mass matrix M (n, n) of the planar chain of point masses at relative angles ``phi``
    (M = sum_j m_j J_j^T J_j, J_j the Jacobian of mass j's position) and, with ``rate``, its
    bias forces c = sum_j m_j J_j^T (J_j' phi') (n,); else c is None."""
    a = _FROM @ phi                                         # absolute link angles
    cos, sin = np.cos(a), np.sin(a)
    # x and y of column k of J_j: sum over links k <= i <= j of lever_ji * (-sin a_i, cos a_i)
    jx = (_LEVER * -sin) @ _FROM                            # (j, k)
    jy = (_LEVER * cos) @ _FROM
    mjx, mjy = _M[:, None] * jx, _M[:, None] * jy
    M = jx.T @ mjx + jy.T @ mjy
    if rate is None:
        return M, None
    w2 = (_FROM @ rate) ** 2                               # absolute rates squared
    # J_j' phi' = -sum_i lever_ji a_i'^2 (cos a_i, sin a_i)
    ax, ay = -(_LEVER @ (w2 * cos)), -(_LEVER @ (w2 * sin))
    return M, mjx.T @ ax + mjy.T @ ay


_JUDGED: dict[tuple, float] = {}


def coupled_J(traj, rtol: float = 1e-8, atol: float = 1e-10) -> float:
    """J of ``traj`` on the default arm's coupled model (DOP853 of the equations above; about
    0.3 s, so each trajectory is judged once per test process)."""
    key = (np.asarray(traj.knot_times).tobytes(), np.asarray(traj.coefficients).tobytes(),
           rtol, atol)
    if key not in _JUDGED:
        _JUDGED[key] = _integrate(traj, rtol, atol)
    return _JUDGED[key]


def _integrate(traj, rtol: float, atol: float) -> float:
    """The state is the deflection delta = phi - theta and its rate (phi'' = theta'' +
    delta''), so that the tolerances are relative to the vibration itself, plus int V dt."""
    n = traj.n_joints
    t0, tf = float(traj.knot_times[0]), float(traj.knot_times[-1])

    def rhs(t, y):
        d, dr = y[:n], y[n:2 * n]
        th, om, al = traj.at_time(t)
        M, c = _chain(th + d, om + dr)
        V = 0.5 * (_K @ (d * d) + np.diagonal(_chain(th)[0]) @ (dr * dr))
        return np.concatenate([dr, np.linalg.solve(M, -c - _K * d) - al, [V]])

    sol = solve_ivp(rhs, (t0, tf), np.zeros(2 * n + 1), method="DOP853", rtol=rtol, atol=atol)
    assert sol.success, sol.message
    d, dr, integral = sol.y[:n, -1], sol.y[n:2 * n, -1], sol.y[-1, -1]
    th = traj.at_time(tf)[0]
    V_end = 0.5 * (_K @ (d * d) + np.diagonal(_chain(th)[0]) @ (dr * dr))
    return float(V_end + integral / (tf - t0))


def _qc(request):
    start, goal, T = request
    return qc_trajectory(rest_state(start), rest_state(goal), T)


def coupled_J_qc(request) -> float:
    """The same for the quintic of ``request`` = (start, goal, duration), from rest to rest."""
    return coupled_J(_qc(request))


def check_step_J(traj, dt: float) -> float:
    """What the planner's coupled check computes: the compiled RK4 at step ``dt`` s (the
    tests of that step's own error use it; it is not the judge)."""
    return float(coupled_objective_batch(ARM, traj.knot_times, traj.coefficients[None],
                                         dt=dt)[0])


def check_step_J_qc(request, dt: float) -> float:
    return check_step_J(_qc(request), dt)


def calmed(safe, unsafe, request):
    """Plan ``request`` with a planner with a coupled safeguard (``safe``) and one without it
    (``unsafe``) and check what the safeguard is for: the unsafe plan rings more than the
    quintic on the coupled arm, the safe one does not and is no worse than QC under the paper
    model, and the network answered it (not the quintic, not a fallback).
    Returns (unsafe plan, safe plan)."""
    from flexarm_planner.planning.planner import CandidateSource

    J_qc = coupled_J_qc(request)
    before = unsafe.plan(*request, "bpnn")
    assert coupled_J(before.trajectory) > J_qc
    res = safe.plan(*request, "bpnn")
    assert coupled_J(res.trajectory) < J_qc
    assert res.candidate.source is not CandidateSource.QC and not res.fallback
    assert res.objective < res.objective_qc
    return before, res
