"""Request values checked one way everywhere: a finite number (:func:`finite_number`), with
one message per failure naming the field.  Used by the request (:mod:`.request`) and the
robustness band (:mod:`.band`).

No ROS imports; nothing of the project but :mod:`flexarm_planner.errors`.
"""
from __future__ import annotations

import math

from flexarm_planner.errors import PlanningRequestError

__all__ = ["finite_number"]


def finite_number(value, name: str, what: str) -> float:
    """``value`` as a finite float; raises PlanningRequestError naming ``name`` and ``what``
    it should be ("number of seconds", "mass in kg") for a bool, a non-number, inf or NaN."""
    if isinstance(value, bool):
        raise PlanningRequestError(f"{name}: expected a {what}, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PlanningRequestError(f"{name}: expected a {what}, got {value!r}") from None
    if not math.isfinite(x):
        raise PlanningRequestError(f"{name} must be a finite {what}, got {value}")
    return x
