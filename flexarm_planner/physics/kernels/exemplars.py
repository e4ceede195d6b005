"""The planner's exemplars: the stored rows nearest to a request's key."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def nearest_rows_kernel(keys, q, out):
    """Indices of the len(out) rows of ``keys`` (E, K) nearest to ``q`` (K,) (Euclidean),
    nearest first, the lower index first on ties (the planner's exemplars, one query per
    request); keys float32 or float64, q float64, out int64."""
    k = out.shape[0]
    best = np.full(k, np.inf)
    for e in range(keys.shape[0]):
        d = 0.0
        for j in range(keys.shape[1]):
            diff = keys[e, j] - q[j]
            d += diff * diff
        if d < best[k - 1]:
            i = k - 1
            while i > 0 and best[i - 1] > d:  # insertion into the sorted short list
                best[i] = best[i - 1]
                out[i] = out[i - 1]
                i -= 1
            best[i] = d
            out[i] = e
