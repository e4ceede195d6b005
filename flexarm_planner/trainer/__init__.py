"""Offline trainer: the resumable PSO database and the BPNN fit (``flexarm train``).

- :mod:`.database`: the parallel (local processes or Dask) PSO runner that fills the database;
  :mod:`.sample_plan` the sample plan (which motions), :mod:`.database_store` the crash-safe
  SQLite store, reading it back and the ``.npz`` export.
- :mod:`.train`: the paper's BPNN trained on a database (MSE), its fine-tuning on the
  objective, and the database helpers (mirror images, split by mirror group).
- :mod:`.fit`: the database fit end to end: loss curve (CSV + PNG), model file, report.
- :mod:`.amortized`: the general network trained on the objective of its own plans over fresh
  random requests (the shipped model, ``flexarm train general``); :mod:`.amortized_settings`
  its settings and domain, :mod:`.general_network` the network in torch and its cost.

Heavy imports (numba, torch, dask, matplotlib) happen inside functions, so that
importing this package stays cheap.  No ROS imports.
"""
from __future__ import annotations

__all__ = ["database", "sample_plan", "database_store", "fit", "train", "amortized",
           "amortized_settings", "general_network"]
