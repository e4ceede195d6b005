"""What every section of the evaluation report shares: the paper's figures (:data:`PAPER`),
the methods' labels, colours and paper figure numbers, and the number formats of the tables
(percentages, millimetres, times, paths).  No ROS imports, no matplotlib.
"""
from __future__ import annotations

import math
from pathlib import Path

__all__ = ["PAPER", "LABELS", "PAPER_FIGS", "COLORS", "is_finite", "fmt_pct", "fmt_mm",
           "fmt_time", "display_path"]

#: The paper's results (Sec. IV.D, Fig. 31): mean suppression vs QC, mean run time (MATLAB).
PAPER = {"qc": (0.0, 4.6), "pso": (0.77, 24480.0), "bpnn": (0.584, 7.4)}

LABELS = {"qc": "QC", "pso": "PSO", "bpnn": "BPNN", "zv": "ZV (per joint)",
          "zvd": "ZVD (per joint)", "zv_mm": "ZV (multimode)", "zvd_mm": "ZVD (multimode)",
          "ei": "EI (per joint)", "ei_mm": "EI (multimode)", "pso_band": "PSO (band)",
          "bpnn_band": "BPNN (band)"}
PAPER_FIGS = {"qc": ("15/16", "17/18"), "pso": ("19/20", "21/22"), "bpnn": ("24/25", "26/27")}
COLORS = {"qc": "tab:gray", "pso": "tab:blue", "bpnn": "tab:orange", "zv": "tab:green",
          "zvd": "tab:red", "zv_mm": "tab:olive", "zvd_mm": "tab:purple", "ei": "tab:brown",
          "ei_mm": "tab:pink", "pso_band": "tab:cyan", "bpnn_band": "black"}


def is_finite(x) -> bool:
    """Whether ``x`` is a number and finite (None is not)."""
    return x is not None and math.isfinite(x)


def fmt_pct(x: float | None, digits: int = 1) -> str:
    """``x`` as a percentage (0.123 -> '12.3 %'); 'n/a' for None or a non-finite value."""
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.{digits}f} %"


def fmt_mm(x: float | None) -> str:
    """``x`` m in mm, one decimal; 'n/a' for None or a non-finite value."""
    return "n/a" if x is None or not math.isfinite(x) else f"{1000 * x:.1f}"


def display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it (a committed report
    should not name the machine's checkout), else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def fmt_time(x: float | None) -> str:
    """``x`` s as '1.23 ms' below a second, else '1.23 s'; 'n/a' for None or non-finite."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x * 1e3:.3g} ms" if x < 1.0 else f"{x:.3g} s"
