"""The min-max map of the network's features to [-1, 1] (:class:`MinMax`, eq. 60-61), stored
with every model (:mod:`flexarm_planner.planning.bpnn`).  Pure numpy; no ROS imports.
"""
from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["MinMax"]


@dataclasses.dataclass
class MinMax:
    """Min-max map of each feature to [-1, 1] (eq. 60-61, as the spec reads them).

    Constant features (span below 1e-12) map to 0 and back to their value.  Both maps are
    stored as one affine map each (they run on every online request)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)
        span = self.hi - self.lo
        varies = span > 1e-12
        half = np.where(varies, 0.5 * span, 0.0)
        self._fwd_gain = np.where(varies, 1.0 / np.where(varies, half, 1.0), 0.0)
        self._fwd_offset = -(self.lo + half) * self._fwd_gain  # 0 where the gain is 0
        self._inv_gain = half
        self._inv_offset = self.lo + half

    @property
    def forward_gain(self) -> np.ndarray:
        """g of the forward map x -> g x + o (0 for constant features)."""
        return self._fwd_gain

    @property
    def forward_offset(self) -> np.ndarray:
        """o of the forward map x -> g x + o."""
        return self._fwd_offset

    @property
    def half_span(self) -> np.ndarray:
        """(hi - lo) / 2, 0 for constant features: d inverse / d z."""
        return self._inv_gain

    @classmethod
    def fit(cls, x: np.ndarray) -> "MinMax":
        return cls(np.min(x, axis=0), np.max(x, axis=0))

    def forward(self, x: np.ndarray) -> np.ndarray:
        """x -> 2 (x - lo) / (hi - lo) - 1."""
        return x * self._fwd_gain + self._fwd_offset

    def inverse(self, z: np.ndarray) -> np.ndarray:
        """z -> (z + 1) (hi - lo) / 2 + lo."""
        return z * self._inv_gain + self._inv_offset

    def forward_subset(self, x: np.ndarray, index: np.ndarray) -> np.ndarray:
        """:meth:`forward` of the features ``index`` only: x (..., len(index))."""
        return x * self._fwd_gain[index] + self._fwd_offset[index]
