"""Figures of merit over the vibration objectives: suppression and the one blended cost.

* :func:`suppression`: 1 - J / J_qc (paper Sec. IV.D), the fraction of the quintic's
  vibration a plan removes.
* :func:`blended_cost`: C = w J/J_qc (paper's model) + (1 - w) J_c/J_c,qc (coupled model)
  + a joint-limit penalty: what the PSO polish and the BPNN fine-tuning minimise.

No ROS imports.
"""
from __future__ import annotations

import numpy as np

__all__ = ["suppression", "format_suppression", "blended_cost", "POLISH_LIMIT_POWER", "FINETUNE_LIMIT_WEIGHT",
           "FINETUNE_LIMIT_POWER"]

#: The PSO polish (L-BFGS-B) penalises the squared excursion: the cost stays continuously
#: differentiable at the limit, which the quasi-Newton line search needs; its weight is
#: ``PsoSettings.limit_penalty`` (1e4 per rad^2).
POLISH_LIMIT_POWER = 2
#: The fine-tuning penalises the excursion itself, 20 per rad: its forward-difference
#: gradient points back inside with the same strength however small the excursion, so a
#: mini-batch step never drifts along the limit.
FINETUNE_LIMIT_WEIGHT = 20.0
FINETUNE_LIMIT_POWER = 1


def suppression(J, J_qc):
    """1 - J / J_qc, elementwise (scalars or arrays of one shape).

    Where J_qc = 0 (a request without motion: start = goal at rest, nothing vibrates) the
    suppression is undefined and is NaN; aggregates skip it (``np.nanmean``, or keep the
    finite entries).  This is the project's one definition: plans, PSO results, the
    evaluation, the trainer's fit report and the database summary all use it."""
    J = np.asarray(J, dtype=float)
    J_qc = np.asarray(J_qc, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(J_qc > 0, 1.0 - J / np.where(J_qc > 0, J_qc, 1.0), np.nan)
    return float(out) if out.ndim == 0 else out


def format_suppression(s: float) -> str:
    """A suppression as a percentage with one decimal ("62.5 %"), "n/a" where undefined."""
    return f"{100.0 * s:.1f} %" if np.isfinite(s) else "n/a"


def blended_cost(paper_weight: float, J: np.ndarray | None, J_qc: float,
                 J_coupled: np.ndarray | None, J_coupled_qc: float, excursion: np.ndarray,
                 limit_weight: float, limit_power: int) -> np.ndarray:
    """C = w J/J_qc + (1 - w) J_c/J_c,qc + limit_weight * excursion**limit_power, (B,).

    Args:
        paper_weight: w in [0, 1]; J (B,) is not needed (None) when w = 0, J_coupled (B,)
            not when w = 1.
        J_qc, J_coupled_qc: the quintic's J under each model (> 0: the caller handles a
            request without motion).
        excursion: (B,) largest joint-limit excursion, rad (``limit_violation``).
        limit_weight, limit_power: the penalty, explicit at each call:
            (``PsoSettings.limit_penalty``, :data:`POLISH_LIMIT_POWER`) in the polish,
            (:data:`FINETUNE_LIMIT_WEIGHT`, :data:`FINETUNE_LIMIT_POWER`) in fine-tuning.
    """
    f = paper_weight * J / J_qc if paper_weight > 0 else np.zeros(len(excursion))
    if paper_weight < 1:
        f = f + (1.0 - paper_weight) * J_coupled / J_coupled_qc
    return f + limit_weight * excursion ** limit_power
