"""Offline trainer: the resumable PSO database and the BPNN fit (``flexarm train``).

- :mod:`.database`: the sample plan, the crash-safe SQLite store, the parallel
  (local processes or Dask) PSO runner and the ``.npz`` export.
- :mod:`.fit`: BPNN training on a database, loss curve (CSV + PNG), model file, report.

Heavy imports (numba, torch, dask, matplotlib) happen inside functions, so that
importing this package stays cheap.  No ROS imports.
"""
from __future__ import annotations

__all__ = ["database", "fit"]
