"""Kinematics and rigid-body dynamics of the planar point-mass chain.

Relative joint angles theta (n,), link i has length l_i and a point mass m_i
at distance l_ig from joint i (the paper's ``I_jOi = m_j d^2``).  Absolute
link angle a_i = theta_1 + ... + theta_i.

The equations live once, in the compiled single-configuration kernel
:func:`flexarm_planner.physics.kernels.rigid_kernel`; the numpy API below broadcasts it over
any leading batch and time axes, and the coupled model and the vibration model call the
kernel directly from their own compiled loops.

    O_1 = 0,  O_{i+1} = O_i + l_i e(a_i),  r_i = O_i + l_ig e(a_i)        (positions)
    M_ij = sum_{k >= max(i,j)} m_k (r_k - O_i) . (r_k - O_j)              (mass matrix)
    tau_i = sum_{j >= i} m_j (r_j - O_i) x r_j''                          (paper eq. 15-27:
                                                   T_ib + T_is + T_ia = (M theta'' + c)_i)
No ROS imports.
"""
from __future__ import annotations

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.precompiled import positions_batch_kernel, rigid_batch_kernel

__all__ = [
    "forward_kinematics",
    "end_effector",
    "mass_matrix",
    "inverse_dynamics",
    "bias_forces",
    "damping_scale",
    "damping_coefficients",
    "joint_torques",
]


def _flat(arm: ArmParameters, *arrays: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    arrays = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in arrays])
    shape = arrays[0].shape
    if shape[-1:] != (arm.n,):
        raise ValueError(f"joint arrays must end with the joint axis of size {arm.n}, got shape {shape}")
    return shape[:-1], [np.ascontiguousarray(a.reshape(-1, arm.n)) for a in arrays]


def _rigid(arm: ArmParameters, theta, omega, alpha) -> tuple[np.ndarray, np.ndarray]:
    lead, (th, om, al) = _flat(arm, theta, omega, alpha)
    n = arm.n
    M = np.empty((th.shape[0], n, n))
    tau = np.empty((th.shape[0], n))
    rigid_batch_kernel(th, om, al, arm.arrays(), M, tau)
    return M.reshape(lead + (n, n)), tau.reshape(lead + (n,))


def forward_kinematics(arm: ArmParameters, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint origins and tip (..., n+1, 2) and link centroids (..., n, 2), m."""
    lead, (th,) = _flat(arm, theta)
    n = arm.n
    joints = np.empty((th.shape[0], n + 1, 2))
    cents = np.empty((th.shape[0], n, 2))
    positions_batch_kernel(th, arm.arrays(), joints, cents)
    return joints.reshape(lead + (n + 1, 2)), cents.reshape(lead + (n, 2))


def end_effector(arm: ArmParameters, theta: np.ndarray) -> np.ndarray:
    """Tip of the last link (..., 2), m."""
    return forward_kinematics(arm, theta)[0][..., -1, :]


def mass_matrix(arm: ArmParameters, theta: np.ndarray) -> np.ndarray:
    """M(theta), shape (..., n, n), kg m^2."""
    z = np.zeros_like(np.asarray(theta, dtype=float))
    return _rigid(arm, theta, z, z)[0]


def inverse_dynamics(arm: ArmParameters, theta, omega, alpha) -> np.ndarray:
    """Rigid inverse dynamics tau = M(theta) theta'' + c(theta, theta'), shape (..., n), N m.

    Entry i is the paper's T_ib + T_is + T_ia about O_i (eq. 15-27)."""
    return _rigid(arm, theta, omega, alpha)[1]


def bias_forces(arm: ArmParameters, theta, omega) -> np.ndarray:
    """Velocity-product (Coriolis and centrifugal) torques c(theta, theta'), shape (..., n)."""
    z = np.zeros_like(np.asarray(theta, dtype=float))
    return _rigid(arm, theta, omega, z)[1]


def damping_scale(arm: ArmParameters) -> np.ndarray:
    """2 sqrt(k_i M_ii(0)), N m s/rad, shape (n,): spring i's damping coefficient per unit
    damping ratio, M(0) the mass matrix of the stretched arm (each spring as if it alone
    carried the inertia outboard of it)."""
    return 2.0 * np.sqrt(arm.stiffness * np.diag(mass_matrix(arm, np.zeros(arm.n))))


def damping_coefficients(arm: ArmParameters) -> np.ndarray:
    """c_i = zeta_i * :func:`damping_scale`, N m s/rad, shape (n,), of the arm's
    ``damping_ratios`` (zeros when it has none)."""
    if arm.damping_ratios is None:
        return np.zeros(arm.n)
    return np.asarray(arm.damping_ratios) * damping_scale(arm)


def joint_torques(arm: ArmParameters, delta, delta_rate,
                  damping: np.ndarray | None = None) -> np.ndarray:
    """tau = K delta + C delta', N m, shape of ``delta`` (..., n): the torque each joint's
    spring and damper transmit, which the motor of an ideal position servo supplies (the
    coupled model's generalised force on the links is -tau, :mod:`.coupled`); what a
    motor's current reports as ``JointState.effort``.  ``damping``: the arm's
    :func:`damping_coefficients` (n,), when the caller has them (a loop over samples computes
    them once); None: computed here."""
    c = damping_coefficients(arm) if damping is None else damping
    return (arm.stiffness * np.asarray(delta, dtype=float)
            + c * np.asarray(delta_rate, dtype=float))
