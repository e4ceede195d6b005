"""Reference quantities only the tests use (none of it is in the package; the references the
benchmarks share live in :mod:`flexarm_planner.physics.reference`)."""
from __future__ import annotations

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.dynamics import mass_matrix


def kinetic_energy(arm: ArmParameters, theta, omega) -> np.ndarray:
    """T = 1/2 omega^T M(theta) omega of the rigid arm, shape (...) for theta, omega (..., n):
    the energy whose rate the inverse dynamics must balance (dT/dt = omega . tau)."""
    M = mass_matrix(arm, theta)
    om = np.asarray(omega, dtype=float)
    return 0.5 * np.einsum("...i,...ij,...j->...", om, M, om)
