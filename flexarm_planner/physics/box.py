"""Via-point positions inside the joint limits by construction (issue 34): the box map.

A correction ``delta`` of a position ``p`` (a network's correction of X0, a Gauss-Newton step
of a via-point) is applied as ``p + box_correction(delta, upper - p, p - lower)`` instead of
``p + delta`` clipped afterwards.  Per side, with the room ``m >= 0`` between ``p`` and the limit
and the band ``b = min(margin, m)``:

    delta' = delta                              while delta <= m - b
    delta' = m - b exp(-(delta - (m - b)) / b)  beyond                (and -delta' likewise below)

so the map is the identity for every correction that leaves at least ``margin`` rad of room
(the interior requests' plans are unchanged, bit for bit), continuous with its first
derivative, strictly increasing, and its range is the box: the position approaches a limit
and never crosses it (in floating point a correction far beyond it rounds onto the limit).  A side without room (``m = 0``: the position is at its
limit) takes no correction towards it.

Written once over the array namespace ``xp`` (``numpy`` or ``torch``: the planner's proposals
and steps, the trainer's network plans), so that the network is trained through the same map
that plans with it.  Shapes: ``delta``, ``room_up``, ``room_down`` broadcast together.
No ROS imports.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BOX_MARGIN", "box_correction", "boxed_positions", "clear_of_limits"]

#: Width, rad, of the band below each joint limit in which the box map bends a correction; a
#: correction that leaves at least this much room is applied as it is.
BOX_MARGIN = 0.05

#: The smallest band the map divides by (a side without room takes no correction).
_TINY = 1e-12


def _bend(delta: Any, room: Any, margin: float, xp: Any) -> Any:
    """The upper side of the map: corrections towards a limit ``room`` (>= 0) away."""
    band = xp.minimum(room * 0.0 + margin, room)
    knee = room - band
    over = xp.maximum(delta - knee, delta * 0.0)  # 0 below the knee: no exp of a large number
    safe = xp.maximum(band, band * 0.0 + _TINY)
    over = xp.minimum(over, 800.0 * safe)  # exp(-800) is 0: no overflow in the division
    return xp.minimum(delta, knee) + band * (1.0 - xp.exp(-over / safe))


def box_correction(delta: Any, room_up: Any, room_down: Any, margin: float = BOX_MARGIN,
                   xp: Any = np) -> Any:
    """The correction ``delta`` bent so that the position it moves stays strictly inside its
    limits (the module docstring's map), ``room_up`` and ``room_down`` (>= 0, rad) being the
    position's distances to its upper and lower limits; same shape as their broadcast."""
    if margin <= 0.0:
        raise ValueError(f"margin must be positive, got {margin!r}")
    return -_bend(-_bend(delta, room_up, margin, xp), room_down, margin, xp)


def clear_of_limits(positions: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    margin: float = BOX_MARGIN) -> bool:
    """Whether every position (..., n) lies at least ``margin`` inside [lower, upper] (n,):
    then the map is the identity for every correction that leads there from inside the
    limits (a start with less room than ``margin`` is bent only towards its limit), so the
    callers skip it (the common case online)."""
    return bool(np.all(positions <= upper - margin) and np.all(positions >= lower + margin))


def boxed_positions(position: np.ndarray, delta: np.ndarray, lower: np.ndarray,
                    upper: np.ndarray, margin: float = BOX_MARGIN) -> np.ndarray:
    """``position + box_correction(delta, ...)`` for positions (..., n) inside [lower, upper]
    (n,); the positions outside are first taken to their nearer limit (an input a hair outside
    by rounding)."""
    p = np.clip(position, lower, upper)
    return p + box_correction(delta, upper - p, p - lower, margin)
