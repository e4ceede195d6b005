"""Plain-JSON views of the project's data (numpy arrays and scalars, tuples, dicts).

Lowest layer of the package with :mod:`flexarm_planner.errors`: imports numpy only.
No ROS imports.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(x: Any, strict: bool = False) -> Any:
    """``x`` with numpy arrays as (nested) lists, numpy scalars as Python numbers, tuples as
    lists and dict keys as strings, recursively.

    ``strict``: non-finite floats become None (strict JSON, for files other tools read, such
    as the evaluation's results.json); otherwise they stay (Python's json writes NaN, and
    reads it back, as the model file's meta needs)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v, strict) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, strict) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), strict)
    if isinstance(x, np.generic):
        return jsonable(x.item(), strict)
    if strict and isinstance(x, float) and not math.isfinite(x):
        return None
    return x
