"""The NamedTuples the compiled kernels (:mod:`.kernels`) take besides the arm's
:class:`~flexarm_planner.physics.arm.ArmArrays`: groups of related scalars and of the output
buffers a caller allocates, each passed as one argument (numba types a NamedTuple by its
fields; the ahead-of-time copies, :mod:`.precompiled`, check every field).

Their field order is part of the compiled code's contract: this module is hashed into the
ahead-of-time extension's manifest.  No numba, no ROS imports; imports nothing of the project.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["BlendedCost", "BandCost", "ScoreBuffers", "CoupledHistory", "KERNEL_TUPLES"]


class BlendedCost(NamedTuple):
    """The blended cost w J/J_qc (paper model) + (1 - w) J_lin/J_lin,qc (the linearised coupled
    model) of a blended Gauss-Newton step
    (:func:`~flexarm_planner.physics.kernels.blended_normal_equations_kernel`)."""

    #: w, the paper model's weight (1: the linearised model is not run)
    paper_weight: float
    #: J of QC under the paper model, the paper part's scale
    J_paper_qc: float
    #: exact steps of the linearised model per segment
    linear_per_segment: int
    #: the linearised model's rows are taken every ``linear_stride`` steps
    linear_stride: int
    #: J of QC under the linearised model, the linearised part's scale
    J_linear_qc: float


class BandCost(NamedTuple):
    """The blended cost of a robustness band's Gauss-Newton step on F arms that differ in their
    springs only (:func:`~flexarm_planner.physics.kernels.band_normal_equations_kernel`): each
    arm's :class:`BlendedCost` with the shared weight and steps."""

    #: w, the paper model's weight (1: the linearised model is not run)
    paper_weight: float
    #: exact steps of the linearised model per segment
    linear_per_segment: int
    #: the linearised model's rows are taken every ``linear_stride`` steps
    linear_stride: int
    #: the arms' spring stiffnesses (F, n), N m/rad
    k: np.ndarray
    #: J of QC under the paper model on each arm (F,), the paper parts' scales
    J_paper_qc: np.ndarray
    #: J of QC under the linearised model on each arm (F,), the linearised parts' scales
    J_linear_qc: np.ndarray


class ScoreBuffers(NamedTuple):
    """What :func:`~flexarm_planner.physics.kernels.score_kernel` writes, for C+1
    trajectories of N via-points, n joints."""

    #: J (C+1,), paper model
    J: np.ndarray
    #: the largest joint-limit excursion of each (C+1,), rad (0: inside the limits)
    excursion: np.ndarray
    #: the knots (C+1, N+2, n, 3)
    knots: np.ndarray
    #: the quintic coefficients (C+1, N+1, n, 6)
    coeffs: np.ndarray


class CoupledHistory(NamedTuple):
    """The rows :func:`~flexarm_planner.physics.kernels.rk4_record` writes (at most R)."""

    #: times (R,), s
    t: np.ndarray
    #: commanded theta (R, n), rad
    theta: np.ndarray
    #: commanded omega (R, n), rad/s
    omega: np.ndarray
    #: actual phi (R, n), rad
    phi: np.ndarray
    #: actual phi' (R, n), rad/s
    phid: np.ndarray


#: The NamedTuples a kernel of the ahead-of-time extension may take, by name (the name is
#: what its manifest records).
KERNEL_TUPLES = {cls.__name__: cls for cls in (BlendedCost, BandCost, ScoreBuffers,
                                                   CoupledHistory)}
