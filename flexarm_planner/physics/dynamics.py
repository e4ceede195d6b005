"""Kinematics and rigid-body dynamics of the planar point-mass chain.

Relative joint angles theta (n,), link i has length l_i and a point mass m_i
at distance l_ig from joint i (the paper's ``I_jOi = m_j d^2``).  Absolute
link angle a_i = theta_1 + ... + theta_i.

The equations live once, in the compiled single-configuration kernel
:func:`rigid_kernel`; the numpy API below broadcasts it over any leading batch
and time axes, and the simulator and the vibration model call the kernel
directly from their own compiled loops.

    O_1 = 0,  O_{i+1} = O_i + l_i e(a_i),  r_i = O_i + l_ig e(a_i)        (positions)
    M_ij = sum_{k >= max(i,j)} m_k (r_k - O_i) . (r_k - O_j)              (mass matrix)
    tau_i = sum_{j >= i} m_j (r_j - O_i) x r_j''                          (paper eq. 15-27:
                                                   T_ib + T_is + T_ia = (M theta'' + c)_i)
No ROS imports.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from flexarm_planner.physics.arm import ArmParameters

__all__ = [
    "rigid_kernel",
    "forward_kinematics",
    "end_effector",
    "mass_matrix",
    "inverse_dynamics",
    "bias_forces",
    "kinetic_energy",
]


@njit(cache=True, nogil=True)
def rigid_kernel(theta, omega, alpha, l, m, lg, M, tau, work):
    """One configuration: writes the mass matrix M (n, n) and the inverse dynamics
    tau = M(theta) alpha + c(theta, omega) (n,) in place.

    With alpha = 0 tau is the velocity-product term c(theta, omega).
    ``work`` is a (6, n) scratch array (callers in hot loops allocate it once).
    """
    n = theta.shape[0]
    ox = work[0]  # joint origins O_i
    oy = work[1]
    rx = work[2]  # centroids r_i
    ry = work[3]
    ax = work[4]  # centroid accelerations r_i''
    ay = work[5]
    a = 0.0
    ad = 0.0
    add = 0.0
    px = 0.0
    py = 0.0
    pax = 0.0  # acceleration of the current joint origin
    pay = 0.0
    for i in range(n):
        a += theta[i]
        ad += omega[i]
        add += alpha[i]
        c = np.cos(a)
        s = np.sin(a)
        ox[i] = px
        oy[i] = py
        rx[i] = px + lg[i] * c
        ry[i] = py + lg[i] * s
        # d2/dt2 of L e(a) = L (a'' e_perp - a'^2 e), e_perp = (-s, c)
        gx = -add * s - ad * ad * c
        gy = add * c - ad * ad * s
        ax[i] = pax + lg[i] * gx
        ay[i] = pay + lg[i] * gy
        px += l[i] * c
        py += l[i] * s
        pax += l[i] * gx
        pay += l[i] * gy
    for i in range(n):
        t = 0.0
        for j in range(i, n):
            t += m[j] * ((rx[j] - ox[i]) * ay[j] - (ry[j] - oy[i]) * ax[j])
        tau[i] = t
        for j in range(i, n):
            s2 = 0.0
            for k in range(j, n):  # k >= max(i, j) = j
                s2 += m[k] * ((rx[k] - ox[i]) * (rx[k] - ox[j]) + (ry[k] - oy[i]) * (ry[k] - oy[j]))
            M[i, j] = s2
            M[j, i] = s2


@njit(cache=True, nogil=True)
def _rigid_batch(theta, omega, alpha, l, m, lg, M, tau):
    work = np.empty((6, theta.shape[1]))
    for b in range(theta.shape[0]):
        rigid_kernel(theta[b], omega[b], alpha[b], l, m, lg, M[b], tau[b], work)


@njit(cache=True, nogil=True)
def joint_positions_kernel(theta, l, lg, joints, centroids):
    """Joint origins O_1..O_n and the tip, joints (n+1, 2); centroids (n, 2)."""
    n = theta.shape[0]
    a = 0.0
    px = 0.0
    py = 0.0
    for i in range(n):
        a += theta[i]
        c = np.cos(a)
        s = np.sin(a)
        joints[i, 0] = px
        joints[i, 1] = py
        centroids[i, 0] = px + lg[i] * c
        centroids[i, 1] = py + lg[i] * s
        px += l[i] * c
        py += l[i] * s
    joints[n, 0] = px
    joints[n, 1] = py


@njit(cache=True, nogil=True)
def _positions_batch(theta, l, lg, joints, centroids):
    for b in range(theta.shape[0]):
        joint_positions_kernel(theta[b], l, lg, joints[b], centroids[b])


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
    l, m, lg, _ = arm.arrays()
    _rigid_batch(th, om, al, l, m, lg, M, tau)
    return M.reshape(lead + (n, n)), tau.reshape(lead + (n,))


def forward_kinematics(arm: ArmParameters, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint origins and tip (..., n+1, 2) and link centroids (..., n, 2), m."""
    lead, (th,) = _flat(arm, theta)
    n = arm.n
    joints = np.empty((th.shape[0], n + 1, 2))
    cents = np.empty((th.shape[0], n, 2))
    l, _, lg, _ = arm.arrays()
    _positions_batch(th, l, lg, joints, cents)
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


def kinetic_energy(arm: ArmParameters, theta, omega) -> np.ndarray:
    """1/2 omega^T M(theta) omega, shape (...)."""
    M = mass_matrix(arm, theta)
    om = np.asarray(omega, dtype=float)
    return 0.5 * np.einsum("...i,...ij,...j->...", om, M, om)
