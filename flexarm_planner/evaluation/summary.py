"""The evaluation's summary: per-sample suppression of J against QC on the same request, model
and arm, the per-method statistics (suppression, J, deflections, planning times, fallbacks,
candidates) and the robustness cases' (:func:`summarise`).  No ROS imports.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Any, Sequence

import numpy as np

from flexarm_planner.physics.cost import suppression

__all__ = ["MODELS", "summarise"]

#: the models every trajectory is measured under
MODELS = ("paper", "coupled")


def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "min": float("nan"),
                "max": float("nan"), "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max()), "count": int(v.size)}


def summarise(samples: list[dict[str, Any]], methods: Sequence[str],
              cases: Sequence[dict[str, Any]]) -> tuple[dict, dict]:
    """Per-method summary and robustness summary; also writes per-sample suppression in place."""
    summary: dict[str, Any] = {}
    for s in samples:
        qc = s["methods"]["qc"]
        for m in methods:
            info = s["methods"][m]
            if not info["feasible"]:
                continue
            info["suppression"] = {mod: suppression(info[mod]["J"], qc[mod]["J"])
                                   for mod in MODELS}
            info["robustness_suppression"] = {
                name: {"paper": suppression(r["paper_J"], qc["robustness"][name]["paper_J"]),
                       "coupled": suppression(r["coupled_J"], qc["robustness"][name]["coupled_J"])}
                for name, r in info["robustness"].items()}
    for m in methods:
        ok = [s["methods"][m] for s in samples if s["methods"][m]["feasible"]]
        entry: dict[str, Any] = {
            "feasible": len(ok), "infeasible": len(samples) - len(ok),
            "errors": sorted({s["methods"][m].get("error", "") for s in samples
                              if not s["methods"][m]["feasible"]}),
            "fell_back_to_qc": sum(1 for i in ok if i.get("candidate") == "qc" and m != "qc"),
            "warnings": sum(len(i["warnings"]) for i in ok),
            "planning_time": _stats([i["planning_time"] for i in ok]),
            "planning_time_repeated": _stats([i.get("planning_time_repeated") for i in ok]),
            # which candidate each plan kept ("network", "network x0.75", "exemplar 1", ...)
            "candidates": dict(sorted(Counter(i.get("candidate", "") for i in ok).items())),
        }
        for mod in MODELS:
            sup = _stats([i["suppression"][mod] for i in ok])
            entry[mod] = {
                "mean_suppression": sup["mean"], "median_suppression": sup["median"],
                "min_suppression": sup["min"], "max_suppression": sup["max"],
                "mean_J": _stats([i[mod]["J"] for i in ok])["mean"],
                "mean_peak_end_effector_deflection":
                    _stats([i[mod]["peak_end_effector_deflection"] for i in ok])["mean"],
                "mean_residual_amplitude": _stats([i[mod]["residual_amplitude"] for i in ok])["mean"],
                "mean_final_end_effector_deflection":
                    _stats([i[mod]["final_end_effector_deflection"] for i in ok])["mean"],
            }
        summary[m] = entry
    robustness: dict[str, Any] = {}
    for case in cases:
        name = case["name"]
        row = {"case": case}
        for m in methods:
            ok = [s["methods"][m] for s in samples if s["methods"][m]["feasible"]]
            row[m] = {
                "coupled_mean_suppression": _stats(
                    [i["robustness_suppression"][name]["coupled"] for i in ok])["mean"],
                "coupled_median_suppression": _stats(
                    [i["robustness_suppression"][name]["coupled"] for i in ok])["median"],
                "paper_mean_suppression": _stats(
                    [i["robustness_suppression"][name]["paper"] for i in ok])["mean"],
                "coupled_mean_residual_amplitude": _stats(
                    [i["robustness"][name]["coupled_residual_amplitude"] for i in ok])["mean"],
                # the worst plan, and how many ring more than the quintic on that arm
                "coupled_min_suppression": _stats(
                    [i["robustness_suppression"][name]["coupled"] for i in ok])["min"],
                "coupled_worse_than_qc": sum(
                    1 for i in ok if i["robustness_suppression"][name]["coupled"] < 0.0),
                "paper_worse_than_qc": sum(
                    1 for i in ok if i["robustness_suppression"][name]["paper"] < 0.0),
            }
        robustness[name] = row
    return summary, robustness
