"""Report writer for :func:`flexarm_planner.evaluation.protocol.run_evaluation` (issue 7).

Writes into one folder:

* ``README.md``: summary tables, targets (issue 7) and the paper's figures (Sec. IV.D), notes;
* ``results.json``: every number (config, goals, per-sample metrics, summary, robustness);
* PNG figures named after the paper's:
  ``joints_<method>.png`` (Fig. 15/16 QC, 19/20 PSO, 24/25 BPNN: commanded vs actual joint
  angles and joint deflection), ``end_effector_<method>.png`` (Fig. 17/18, 21/22, 26/27: path
  and deflection), ``fig30_suppression_per_sample.png``, ``fig31_average_performance.png``,
  ``fig23_bpnn_loss.png`` (from ``<model stem>_loss.csv``, columns epoch,train_loss,val_loss as
  ``flexarm train`` writes them; epoch,train,val also read) and
  ``robustness.png``.
No ROS imports.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_planner.evaluation.protocol import (REPEAT_TIMING_BELOW, REPEAT_TIMING_CALLS,
                                                 sample_histories)
from flexarm_planner.serialization import jsonable

__all__ = ["write_report", "write_general_report", "general_figures", "loss_csv_path", "PAPER", "TARGETS", "figure_names", "targets_table"]

#: The paper's results (Sec. IV.D, Fig. 31): mean suppression vs QC, mean run time (MATLAB).
PAPER = {"qc": (0.0, 4.6), "pso": (0.77, 24480.0), "bpnn": (0.584, 7.4)}
#: Issue 7 targets: (paper model, coupled) mean suppression; BPNN planning time.
TARGETS = {"pso": (0.85, 0.80), "bpnn": (0.75, 0.70)}
BPNN_TIME_TARGET = 1e-3

LABELS = {"qc": "QC", "pso": "PSO", "bpnn": "BPNN", "zv": "ZV (per joint)",
          "zvd": "ZVD (per joint)", "zv_mm": "ZV (multimode)", "zvd_mm": "ZVD (multimode)",
          "ei": "EI (per joint)", "ei_mm": "EI (multimode)", "pso_band": "PSO (band)",
          "bpnn_band": "BPNN (band)"}
PAPER_FIGS = {"qc": ("15/16", "17/18"), "pso": ("19/20", "21/22"), "bpnn": ("24/25", "26/27")}
COLORS = {"qc": "tab:gray", "pso": "tab:blue", "bpnn": "tab:orange", "zv": "tab:green",
          "zvd": "tab:red", "zv_mm": "tab:olive", "zvd_mm": "tab:purple", "ei": "tab:brown",
          "ei_mm": "tab:pink", "pso_band": "tab:cyan", "bpnn_band": "black"}


def loss_csv_path(model: str | Path | None) -> Path | None:
    """``models/default.npz`` -> ``models/default_loss.csv``."""
    if model is None:
        return None
    p = Path(model)
    return p.with_name(p.stem + "_loss.csv")


def figure_names(methods) -> list[str]:
    names = []
    for m in methods:
        names += [f"joints_{m}.png", f"end_effector_{m}.png"]
    return names + ["fig30_suppression_per_sample.png", "fig31_average_performance.png",
                    "robustness.png"]


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def _pct(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.{digits}f} %"


def _mm(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{1000 * x:.1f}"


def _display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it (a committed report
    should not name the machine's checkout), else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _time(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x * 1e3:.3g} ms" if x < 1.0 else f"{x:.3g} s"


# ---------------------------------------------------------------------------- figures

def _plt():
    import matplotlib  # heavy to import, and only the figures need it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_joints(plt, m, hist, path):
    c, p = hist["coupled"], hist["paper"]
    n = c.theta.shape[1]
    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for j in range(n):
        col = f"C{j}"
        ax[0].plot(c.t, c.theta[:, j], color=col, label=f"joint {j + 1} commanded")
        ax[0].plot(c.t, c.phi[:, j], color=col, ls="--", label=f"joint {j + 1} actual (coupled)")
        ax[1].plot(c.t, c.delta[:, j], color=col, label=f"joint {j + 1} coupled simulator")
        ax[1].plot(p.t, p.delta[:, j], color=col, ls=":", label=f"joint {j + 1} paper model")
    for a in ax:
        a.axvline(c.t_end, color="k", lw=0.8, alpha=0.5)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("joint angle (rad)")
    ax[1].set_ylabel("joint deflection delta (rad)")
    ax[1].set_xlabel("time (s)  (motion ends at the vertical line)")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].legend(fontsize=7, ncol=2)
    figs = PAPER_FIGS.get(m)
    ax[0].set_title(f"{LABELS.get(m, m)}: joint angles and deflection"
                    + (f" (paper Fig. {figs[0]})" if figs else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_end_effector(plt, m, hist, path):
    c, p = hist["coupled"], hist["paper"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(c.end_effector_commanded[:, 0], c.end_effector_commanded[:, 1], "k-",
               label="commanded")
    ax[0].plot(c.end_effector_actual[:, 0], c.end_effector_actual[:, 1], "C3--",
               label="actual (coupled)")
    ax[0].plot(p.end_effector_actual[:, 0], p.end_effector_actual[:, 1], "C0:",
               label="actual (paper model)")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    ax[1].plot(c.t, 1000 * c.end_effector_deflection, "C3", label="coupled simulator")
    ax[1].plot(p.t, 1000 * p.end_effector_deflection, "C0:", label="paper model")
    ax[1].axvline(c.t_end, color="k", lw=0.8, alpha=0.5)
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("end-effector deflection (mm)")
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3)
    figs = PAPER_FIGS.get(m)
    fig.suptitle(f"{LABELS.get(m, m)}: end-effector path and deflection"
                 + (f" (paper Fig. {figs[1]})" if figs else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_bars(plt, result, methods, path):
    samples = result["samples"]
    others = [m for m in methods if m != "qc"]
    x = np.arange(len(samples))
    w = 0.8 / max(1, len(others))
    fig, ax = plt.subplots(2, 1, figsize=(max(8, 0.5 * len(samples) * len(others) / 2 + 4), 7),
                           sharex=True)
    for k, mod in enumerate(("paper", "coupled")):
        for i, m in enumerate(others):
            vals = [100 * s["methods"][m]["suppression"][mod] if s["methods"][m]["feasible"]
                    else np.nan for s in samples]
            ax[k].bar(x + (i - (len(others) - 1) / 2) * w, vals, w, label=LABELS.get(m, m),
                      color=COLORS.get(m))
        ax[k].axhline(0, color="k", lw=0.8)
        ax[k].set_ylabel("suppression of J vs QC (%)")
        ax[k].set_title("paper model" if mod == "paper" else "coupled simulator")
        ax[k].grid(axis="y", alpha=0.3)
        lo = min(-20.0, np.nanmin([p.get_height() for p in ax[k].patches] or [0]))
        ax[k].set_ylim(max(lo, -200), 105)
    ax[1].set_xticks(x, [str(s["index"] + 1) for s in samples])
    ax[1].set_xlabel("sample (goal) number")
    if others:  # qc alone has no bars (its suppression is 0 by definition)
        ax[0].legend(fontsize=8, ncol=len(others))
    fig.suptitle("Per-sample suppression (paper Fig. 30); bars below -200 % are clipped")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_table(plt, result, methods, path):
    summ = result["summary"]
    cols = ["method", "mean supp.\npaper", "median supp.\npaper", "mean supp.\ncoupled",
            "median supp.\ncoupled", "peak ee defl.\ncoupled (mm)", "residual ampl.\ncoupled (mm)",
            "mean plan\ntime", "paper: supp. /\nrun time"]
    rows = []
    for m in methods:
        e = summ[m]
        ref = PAPER.get(m)
        rows.append([LABELS.get(m, m), _pct(e["paper"]["mean_suppression"]),
                     _pct(e["paper"]["median_suppression"]),
                     _pct(e["coupled"]["mean_suppression"]),
                     _pct(e["coupled"]["median_suppression"]),
                     _mm(e["coupled"]["mean_peak_end_effector_deflection"]),
                     _mm(e["coupled"]["mean_residual_amplitude"]),
                     _time(e["planning_time"]["mean"]),
                     f"{_pct(ref[0])} / {ref[1]:g} s" if ref else "-"])
    fig = plt.figure(figsize=(13, 1.0 + 0.45 * len(rows)))
    ax = fig.add_subplot(111)
    ax.axis("off")
    tab = ax.table(cellText=rows, colLabels=cols, loc="center", cellLoc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(8)
    tab.scale(1, 2.2)
    ax.set_title(f"Average performance over {len(result['samples'])} goals (paper Fig. 31)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_loss(plt, csv_path, path) -> str | None:
    """Plot the loss curve; return None on success or the reason it was skipped."""
    if csv_path is None:
        return "no model, so no loss curve"
    if not Path(csv_path).is_file():
        return f"loss curve CSV {csv_path} not found"
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if rows and "step" in rows[0]:  # the general network's learning curve (flexarm train general)
        return _fig_learning_curve(plt, rows, csv_path, path)
    ep, tr, va = [], [], []
    for row in rows:
        ep.append(float(row["epoch"]))
        t = row.get("train", row.get("train_loss"))
        v = row.get("val", row.get("val_loss"))
        if t is None:
            return f"loss curve CSV {csv_path} has no train/train_loss column"
        tr.append(float(t))
        va.append(float(v) if v not in (None, "") else np.nan)
    if not ep:
        return f"loss curve CSV {csv_path} is empty"
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(ep, tr, label="training")
    ax.semilogy(ep, va, label="validation")
    ax.axhline(5e-4, color="k", ls=":", lw=0.8, label="paper: ~5e-4")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised units)")
    ax.set_title("BPNN training loss (paper Fig. 23)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def _fig_learning_curve(plt, rows, csv_path, path) -> str | None:
    """The general network's curve: training log(J/J_qc) cost per step and the validation
    requests' mean J/J_qc and mean min(J/J_qc, 1)."""
    val = [r for r in rows if r.get("val_ratio")]
    if not val:
        return f"learning curve CSV {csv_path} has no validation rows"
    step = [float(r["step"]) for r in val]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(step, [float(r["val_ratio"]) for r in val], label="validation mean J/J_qc")
    ax.plot(step, [float(r["val_clipped_ratio"]) for r in val],
            label="validation mean min(J/J_qc, 1)")
    ax.set_xlabel("step (256 fresh random requests each)")
    ax.set_ylabel("J / J_qc (paper model)")
    ax.set_ylim(0, 1.5)
    ax.set_title("General network: trained on the objective (in place of paper Fig. 23)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def _fig_robustness(plt, result, methods, path, stat: str = "median"):
    """Suppression (``stat``: median or mean over the requests) and mean residual amplitude
    against the stiffness and the payload error, one line per method."""
    rob, summ = result["robustness"], result["summary"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for col, kind in enumerate(("stiffness", "payload")):
        cases = sorted([r["case"] for r in rob.values() if r["case"]["kind"] == kind]
                       + [{"name": "nominal", "error": 0.0}], key=lambda c: c["error"])
        x = [100 * c["error"] for c in cases]
        for m in methods:
            sup, amp = [], []
            for c in cases:
                if c["name"] == "nominal":
                    sup.append(summ[m]["coupled"][f"{stat}_suppression"])
                    amp.append(summ[m]["coupled"]["mean_residual_amplitude"])
                else:
                    sup.append(rob[c["name"]][m][f"coupled_{stat}_suppression"])
                    amp.append(rob[c["name"]][m]["coupled_mean_residual_amplitude"])
            if m != "qc":
                ax[0, col].plot(x, 100 * np.asarray(sup, float), "o-", label=LABELS.get(m, m),
                                color=COLORS.get(m))
            ax[1, col].plot(x, 1000 * np.asarray(amp, float), "o-", label=LABELS.get(m, m),
                            color=COLORS.get(m))
        ax[0, col].set_title(f"{kind} error (simulated arm vs planning model)")
        ax[0, col].set_ylabel(f"{stat} suppression of J vs QC (%)")
        lo = ax[0, col].get_ylim()[0]
        if lo < -100:
            ax[0, col].set_ylim(-100, 105)
            ax[0, col].text(0.01, 0.02, "clipped at -100 %", transform=ax[0, col].transAxes,
                            fontsize=7)
        ax[1, col].set_ylabel("mean residual amplitude (mm)")
        ax[1, col].set_xlabel(f"{kind} error (%)")
        for a in ax[:, col]:
            a.grid(alpha=0.3)
            a.axvline(0, color="k", lw=0.6, alpha=0.4)
    ax[0, 0].legend(fontsize=8)
    ax[1, 0].legend(fontsize=8)
    fig.suptitle("Robustness: coupled simulator on a perturbed arm; plans for the nominal arm "
                 "(the band methods: for the band)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def robustness_lines(result, methods) -> list[str]:
    """The robustness section's table: per method and error case, the coupled simulator's mean
    suppression of J against the quintic on the same perturbed arm, the worst request's, and
    how many plans ring more than the quintic there (coupled / paper model)."""
    rob, summ = result["robustness"], result["summary"]
    if not rob:
        return []
    names = ["nominal"] + sorted(rob, key=lambda k: (rob[k]["case"]["kind"],
                                                     rob[k]["case"]["error"]))
    L = ["Each cell: mean suppression (worst request) [plans worse than QC on the coupled / "
         "paper model], coupled simulator on the perturbed arm against the quintic on it.", "",
         "| method | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    figs = general_figures(result) if result["config"].get("domain") == "general" else {}
    for m in methods:
        if m == "qc":
            continue
        cells = []
        for k in names:
            if k == "nominal":
                e = summ[m]["coupled"]
                w = figs.get(m, {}).get("worse_than_qc", {})
                cells.append(f"{_pct(e['mean_suppression'])} ({_pct(e['min_suppression'])}) "
                             f"[{w.get('coupled', '-')} / {w.get('paper', '-')}]")
            else:
                r = rob[k][m]
                cells.append(f"{_pct(r['coupled_mean_suppression'])} "
                             f"({_pct(r.get('coupled_min_suppression'))}) "
                             f"[{r.get('coupled_worse_than_qc', '-')} / "
                             f"{r.get('paper_worse_than_qc', '-')}]")
        L.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    return L + [""]


# ---------------------------------------------------------------------------- markdown

def targets_table(result, methods) -> list[str]:
    """Markdown lines: one row per requirement (issue 7 targets, the paper's figures, the
    shapers) with the measured value and "met" / "**NOT MET**" / "n/a" (not evaluated, or a
    peer without a finite figure), then the list of misses.  A NaN figure is never "met"."""
    summ = result["summary"]
    lines = ["| requirement (issue 7) | measured | status |", "|---|---|---|"]
    verdicts = []

    def row(req, measured, ok):
        status = "n/a" if ok is None else ("met" if ok else "**NOT MET**")
        lines.append(f"| {req} | {measured} | {status} |")
        return ok

    for m in ("pso", "bpnn"):
        if m not in methods:
            row(f"{m.upper()} mean suppression (paper model / coupled)", "not evaluated", None)
            verdicts.append(f"{m.upper()} was not evaluated in this run.")
            continue
        tp, tc = TARGETS[m]
        p, c = summ[m]["paper"]["mean_suppression"], summ[m]["coupled"]["mean_suppression"]
        ok_p = row(f"{m.upper()} mean suppression, paper model >= {_pct(tp, 0)}", _pct(p), p >= tp)
        ok_c = row(f"{m.upper()} mean suppression, coupled >= {_pct(tc, 0)}", _pct(c), c >= tc)
        ref = PAPER[m][0]
        row(f"{m.upper()} beats the paper's {_pct(ref)} (paper model)", _pct(p), p > ref)
        if not ok_p:
            verdicts.append(f"{m.upper()} misses the paper-model target: {_pct(p)} < {_pct(tp, 0)}.")
        if not ok_c:
            verdicts.append(f"{m.upper()} misses the coupled-simulator target: {_pct(c)} < "
                            f"{_pct(tc, 0)}.")
        if p <= ref:
            verdicts.append(f"{m.upper()} does not beat the paper's {_pct(ref)} "
                            f"(measured {_pct(p)} under the paper model).")
    if "bpnn" in methods:
        t = summ["bpnn"]["planning_time"]["mean"]
        ok = row("BPNN mean planning time < 1 ms (first call, right after the previous "
                 "plan's simulation)", _time(t), t < BPNN_TIME_TARGET)
        if not ok:
            verdicts.append(f"BPNN planning takes {_time(t)} on average as the first call after "
                            "a simulation, not under 1 ms.")
        tr = summ["bpnn"].get("planning_time_repeated", {}).get("median", float("nan"))
        if math.isfinite(tr):
            ok_r = row("BPNN median planning time < 1 ms (the same request planned again at "
                       "once, as benchmarks/bench_planner.py)", _time(tr), tr < BPNN_TIME_TARGET)
            if not ok_r:
                verdicts.append(f"BPNN planning takes {_time(tr)} (median) even when repeated, "
                                "not under 1 ms.")
    for peer in ("zvd", "zvd_mm", "zv_mm", "zv"):
        if peer not in methods:
            continue
        for m in ("pso", "bpnn"):
            if m not in methods:
                continue
            pe = summ[peer]
            feas = (f", {LABELS[peer]} feasible on {pe['feasible']}/{pe['feasible'] + pe['infeasible']}"
                    " goals" if pe["infeasible"] else "")
            for mod in ("paper", "coupled"):
                a = summ[m][mod]["mean_suppression"]
                b = summ[peer][mod]["mean_suppression"]
                ok = (a > b) if _finite(b) else None
                row(f"{m.upper()} beats {LABELS[peer]} ({mod}, mean{feas})",
                    f"{_pct(a)} vs {_pct(b)}", ok)
                if ok is False:
                    verdicts.append(f"{m.upper()} does not beat {LABELS[peer]} under the {mod} "
                                    f"model ({_pct(a)} vs {_pct(b)}).")
            a = summ[m]["coupled"]["mean_residual_amplitude"]
            b = summ[peer]["coupled"]["mean_residual_amplitude"]
            if _finite(b):
                ok = a < b
                row(f"{m.upper()} residual amplitude below {LABELS[peer]} (coupled)",
                    f"{_mm(a)} vs {_mm(b)} mm", ok)
                if not ok:
                    verdicts.append(f"{m.upper()} leaves a larger residual amplitude than "
                                    f"{LABELS[peer]} in the coupled simulator "
                                    f"({_mm(a)} vs {_mm(b)} mm).")
    lines.append("")
    if verdicts:
        lines.append("**Where the targets are not met:**")
        lines.append("")
        lines += [f"- {v}" for v in verdicts]
    else:
        lines.append("All targets evaluated in this run are met.")
    return lines


def _goal_set_lines(result) -> list[str]:
    """The goal set, its seed and the measured held-out distances (docs/evaluation.md)."""
    cfg, held = result["config"], result.get("held_out") or {}
    n = len(result["samples"])
    kind = cfg.get("goal_set", "development")
    what = ("the final set, drawn once and never used for a decision" if kind == "final"
            else "a development set: goals that may have taken part in decisions")
    lines = [f"- Goal set: **{kind}** ({what}; docs/evaluation.md): {n} goals, uniform in the "
             f"joint-limit box, seed {cfg['seed']}, each from rest at 0 to rest in "
             f"{cfg['duration']:g} s."]
    plan, model = held.get("sample_plan"), held.get("model")
    if plan:
        lines.append(f"- Held out, measured: the nearest goal or mirror image lies "
                     f"{plan['min_distance']:.3g} rad (max-norm) from the {plan['requests']} goals "
                     "of the trainer's sample plan"
                     + (f", and {model['min_distance']:.3g} (normalised request features) from "
                        f"the model's {model['requests']} stored training requests" if model
                        else (", the model stores no training requests" if cfg.get("model")
                              else ""))
                     + f"; tolerance {held['tolerance']:g}.")
    return lines


def _shaper_lengths(result, methods) -> list[str]:
    """'ZVD 0.61-0.74 s' for each shaper method: the range over the goals of joint 1's shaper
    length (its first mode at the goal's midpoint configuration, as the method designs it)."""
    from flexarm_planner.physics.arm import ArmParameters
    from flexarm_planner.planning.shapers import first_mode_frequencies, make_shaper

    kinds = [k for k in ("zv", "zvd") if any(m.split("_")[0] == k for m in methods)]
    if not kinds:
        return []
    arm = ArmParameters.from_dict(result["config"]["arm"])
    w = np.array([first_mode_frequencies(arm, 0.5 * np.asarray(s["goal"]))[0]
                  for s in result["samples"]])
    out = []
    for k in kinds:
        lengths = [make_shaper(k, float(x)).length for x in w]
        out.append(f"{k.upper()} {min(lengths):.3g}-{max(lengths):.3g} s")
    return out


def _markdown(result, methods, figures, skipped, command) -> str:
    cfg, summ, rob = result["config"], result["summary"], result["robustness"]
    n = len(result["samples"])
    pso = cfg["pso"]
    L = ["# flexarm evaluation report", ""]
    L.append(f"Generated {result['created']} by `{command}`.")
    L.append("")
    L += _goal_set_lines(result)
    L.append(f"- PSO: {pso['particles']} particles x {pso['iterations']} iterations, "
             f"{pso['polish_iterations']} polish iterations; objective at {cfg['model_dt'] * 1e3:g} ms.")
    prov = result.get("provenance", {})
    L.append(f"- BPNN model: `{_display_path(cfg['model'])}`, sha256 `{prov.get('model_sha256')}`"
             if cfg.get("model") else "- BPNN model: none")
    L.append(f"- Code: git commit `{prov.get('git_commit', 'unknown')}`.")
    L.append(f"- Measured under the paper model (1 ms) and the coupled simulator "
             f"({cfg['sim_dt']:g} s step), both continued {cfg['t_after']:g} s after the motion; "
             "J over the motion only. Suppression = 1 - J / J_QC on the same goal and model.")
    L.append(f"- Arm fingerprint `{cfg['arm_fingerprint']}`; wall time {result['wall_time']:.1f} s.")
    L.append("")
    L.append("## Average performance (paper Fig. 31)")
    L.append("")
    L.append("| method | mean supp. paper | median supp. paper | mean supp. coupled | "
             "median supp. coupled | peak ee defl. coupled (mm) | residual ampl. coupled (mm) | "
             "residual ampl. paper (mm) | mean planning time (first call) | median planning time "
             "(repeated) | QC fallbacks | paper (supp. / time) |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in methods:
        e = summ[m]
        ref = PAPER.get(m)
        feas = "" if not e["infeasible"] else f" ({e['feasible']}/{n} feasible)"
        L.append(f"| {LABELS.get(m, m)}{feas} | {_pct(e['paper']['mean_suppression'])} | "
                 f"{_pct(e['paper']['median_suppression'])} | "
                 f"{_pct(e['coupled']['mean_suppression'])} | "
                 f"{_pct(e['coupled']['median_suppression'])} | "
                 f"{_mm(e['coupled']['mean_peak_end_effector_deflection'])} | "
                 f"{_mm(e['coupled']['mean_residual_amplitude'])} | "
                 f"{_mm(e['paper']['mean_residual_amplitude'])} | "
                 f"{_time(e['planning_time']['mean'])} | "
                 f"{_time(e.get('planning_time_repeated', {}).get('median', float('nan')))} | "
                 f"{e['fell_back_to_qc']} | "
                 + (f"{_pct(ref[0])} / {ref[1]:g} s |" if ref else "- |"))
    L.append("")
    L.append("Residual amplitude: largest end-effector deflection during the "
             f"{cfg['t_after']:g} s after the motion. Planning times are wall times on this "
             "machine (Python), the paper's are MATLAB on a PC. The first call of each plan "
             "comes right after the previous plan's simulation, with the CPU caches full of its "
             "data; the repeated time is the median of the same request planned again "
             f"{REPEAT_TIMING_CALLS} times at once (plans under "
             f"{REPEAT_TIMING_BELOW * 1e3:g} ms only), the planner's own speed.")
    if "bpnn" in methods and summ["bpnn"].get("candidates"):
        L.append("")
        L.append("BPNN plans by the candidate kept (the network's correction, scaled in the line "
                 "search, or a database exemplar's, docs/planning.md): "
                 + ", ".join(f"{c or 'unknown'} {k}" for c, k in summ["bpnn"]["candidates"].items())
                 + ".")
    L.append("")
    L.append("## Targets")
    L.append("")
    L += targets_table(result, methods)
    L.append("")
    if rob:
        L.append("## Robustness (coupled simulator, perturbed arm)")
        L.append("")
        L.append("Suppression of J vs the QC trajectory on the same perturbed arm, mean (median) "
                 "over the goals; the plans were made for the nominal arm. The plot shows the "
                 "median (the shapers' means are dominated by a few goals).")
        L.append("")
        names = ["nominal"] + list(rob)
        L.append("| method | " + " | ".join(names) + " |")
        L.append("|---|" + "---|" * len(names))
        for m in methods:
            if m == "qc":
                continue
            cells = [f"{_pct(summ[m]['coupled']['mean_suppression'])} "
                     f"({_pct(summ[m]['coupled']['median_suppression'])})"]
            cells += [f"{_pct(rob[k][m]['coupled_mean_suppression'])} "
                      f"({_pct(rob[k][m]['coupled_median_suppression'])})" for k in rob]
            L.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
        L.append("")
        L.append("Mean residual amplitude (mm, coupled):")
        L.append("")
        L.append("| method | " + " | ".join(names) + " |")
        L.append("|---|" + "---|" * len(names))
        for m in methods:
            cells = [_mm(summ[m]["coupled"]["mean_residual_amplitude"])]
            cells += [_mm(rob[k][m]["coupled_mean_residual_amplitude"]) for k in rob]
            L.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
        L.append("")
    L.append("## Figures")
    L.append("")
    s = result["samples"][cfg["sample"]]
    L.append(f"Per-sample figures show goal {cfg['sample'] + 1} = "
             f"[{', '.join(f'{x:.3f}' for x in s['goal'])}] rad.")
    L.append("")
    for fname, title in figures:
        L.append(f"### {title}")
        L.append("")
        L.append(f"![{title}]({fname})")
        L.append("")
    if skipped:
        L.append("Skipped figures:")
        L.append("")
        L += [f"- {x}" for x in skipped]
        L.append("")
    L.append("## Notes")
    L.append("")
    notes = list(result.get("notes", []))
    shaper_lengths = _shaper_lengths(result, methods)
    if shaper_lengths:
        notes.append("Input shapers: `zv`/`zvd` shape each joint's quintic with the shaper of "
                     "that joint's decoupled first mode sqrt(k_j / M_jj) at the midpoint "
                     "configuration and compress the quintic so the motion still ends at T; "
                     "`zv_mm`/`zvd_mm` shape every joint with the convolution of all joints' "
                     "shapers (multimode). Length of joint 1's shaper over these goals: "
                     + "; ".join(shaper_lengths) + f" (the motion lasts {cfg['duration']:g} s).")
    L += [f"- {x}" for x in notes]
    L.append("")
    L.append("All numbers are in `results.json`.")
    L.append("")
    return "\n".join(L)


def write_report(result: dict[str, Any], out: str | Path, histories: dict[str, Any] | None = None,
                 command: str = "flexarm evaluate") -> dict[str, Any]:
    """Write README.md, results.json and the figures into ``out``; return
    {"figures": [...], "skipped": [...], "readme": path, "json": path}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    methods = list(result["config"]["methods"])
    if histories is None:
        histories = sample_histories(result)
    figures: list[tuple[str, str]] = []
    skipped: list[str] = []
    for m in methods:
        if m not in histories["methods"]:
            skipped.append(f"{LABELS.get(m, m)}: infeasible for the sample goal, no time histories")
            continue
        pf = PAPER_FIGS.get(m)
        _fig_joints(plt, m, histories["methods"][m], out / f"joints_{m}.png")
        figures.append((f"joints_{m}.png", f"{LABELS.get(m, m)}: joint angles and deflection"
                        + (f" (Fig. {pf[0]})" if pf else "")))
        _fig_end_effector(plt, m, histories["methods"][m], out / f"end_effector_{m}.png")
        figures.append((f"end_effector_{m}.png", f"{LABELS.get(m, m)}: end-effector path and "
                        "deflection" + (f" (Fig. {pf[1]})" if pf else "")))
    _fig_bars(plt, result, methods, out / "fig30_suppression_per_sample.png")
    figures.append(("fig30_suppression_per_sample.png", "Per-sample suppression (Fig. 30)"))
    _fig_table(plt, result, methods, out / "fig31_average_performance.png")
    figures.append(("fig31_average_performance.png", "Average performance (Fig. 31)"))
    why = _fig_loss(plt, loss_csv_path(result["config"].get("model")), out / "fig23_bpnn_loss.png")
    if why is None:
        figures.append(("fig23_bpnn_loss.png", "BPNN training loss (Fig. 23)"))
    else:
        skipped.append(f"BPNN loss curve (Fig. 23): {why}")
    if result["robustness"]:
        _fig_robustness(plt, result, methods, out / "robustness.png")
        figures.append(("robustness.png", "Robustness to stiffness and payload errors"))
    else:
        skipped.append("robustness plot: robustness study not run (--no-robustness)")
    result = dict(result, figures=[f for f, _ in figures], skipped_figures=skipped)
    (out / "results.json").write_text(json.dumps(jsonable(result, strict=True), indent=1))
    (out / "README.md").write_text(_markdown(result, methods, figures, skipped, command))
    return {"figures": [f for f, _ in figures], "skipped": skipped,
            "readme": out / "README.md", "json": out / "results.json"}


# ---------------------------------------------------------------------------- general domain

#: Issue 13 target on the general requests: BPNN's mean suppression at least this share of
#: PSO's on the same requests, under each model.
GENERAL_SHARE_TARGET = 0.95


def general_figures(result: dict[str, Any]) -> dict[str, Any]:
    """The general section's figures as numbers, per method (not qc): BPNN / PSO share of the
    mean suppression per model, count of requests worse than QC per model, fallbacks."""
    summ = result["summary"]
    out: dict[str, Any] = {}
    for m in result["config"]["methods"]:
        if m == "qc":
            continue
        ok = [s["methods"][m] for s in result["samples"] if s["methods"][m]["feasible"]]
        out[m] = {"worse_than_qc": {mod: sum(1 for i in ok if i["suppression"][mod] < -1e-9)
                                    for mod in ("paper", "coupled")},
                  "fallbacks": sum(1 for i in ok if i.get("fallback"))}
    if "bpnn" in summ and "pso" in summ:
        out["bpnn_share_of_pso"] = {
            mod: summ["bpnn"][mod]["mean_suppression"] / summ["pso"][mod]["mean_suppression"]
            for mod in ("paper", "coupled")}
    return out


def _fig_general(plt, result, methods, key, xlabel, path):
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for k, mod in enumerate(("paper", "coupled")):
        for m in methods:
            if m == "qc":
                continue
            pts = [(s[key], 100 * s["methods"][m]["suppression"][mod]) for s in result["samples"]
                   if s["methods"][m]["feasible"]]
            if pts:
                x, y = zip(*pts)
                ax[k].scatter(x, y, s=12, label=LABELS.get(m, m), color=COLORS.get(m), alpha=0.75)
        ax[k].axhline(0, color="k", lw=0.8)
        ax[k].set_xlabel(xlabel)
        ax[k].set_title("paper model" if mod == "paper" else "coupled simulator")
        ax[k].grid(alpha=0.3)
        ax[k].set_ylim(-50, 102)
    ax[0].set_ylabel("suppression of J vs QC (%)")
    ax[0].legend(fontsize=8)
    fig.suptitle(f"General requests: suppression against {xlabel} (points below -50 % clipped)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_general_report(result: dict[str, Any], out: str | Path,
                         command: str = "flexarm evaluate") -> dict[str, Any]:
    """The general-domain section: README.md, results.json and two figures (suppression
    against the duration and against the size of the move) into ``out``, and with a
    robustness study its table (:func:`robustness_lines`) and ``robustness.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    methods = list(result["config"]["methods"])
    _fig_general(plt, result, methods, "duration", "duration (s)", out / "suppression_vs_duration.png")
    _fig_general(plt, result, methods, "move", "size of the move, max |goal - start| (rad)",
                 out / "suppression_vs_move.png")
    figs = general_figures(result)
    summ = result["summary"]
    cfg = result["config"]
    L = ["# General requests: rest-to-rest anywhere in the joint limits, 0.5-2.5 s", "",
         f"Command: `{command}`", "",
         f"Set: {cfg['goal_set']}, seed {cfg['seed']}, {cfg['goals']} requests: start and goal "
         "uniform in the joint limits, duration uniform in [0.5, 2.5] s, drawn from "
         f"`default_rng([{cfg['seed']}, 2])`; requests whose quintic breaks the motor limits "
         "are drawn again (the planner refuses them).  Measured as the paper-domain report: "
         "paper model at 1 ms, coupled simulator at 0.1 ms, both continued 1 s past the stop.",
         "", "| method | supp. paper (mean) | supp. coupled (mean) | worst request paper / "
         "coupled | worse than QC (paper / coupled) | residual ampl. coupled (mm, mean) | plan "
         "time median (first call / repeated) | fallbacks |", "|---|---|---|---|---|---|---|---|"]
    for m in methods:
        e = summ[m]
        f = figs.get(m, {"worse_than_qc": {"paper": 0, "coupled": 0}, "fallbacks": 0})
        L.append(f"| {LABELS.get(m, m)} | {_pct(e['paper']['mean_suppression'])} | "
                 f"{_pct(e['coupled']['mean_suppression'])} | "
                 f"{_pct(e['paper']['min_suppression'])} / {_pct(e['coupled']['min_suppression'])} | "
                 f"{f['worse_than_qc']['paper']} / {f['worse_than_qc']['coupled']} | "
                 f"{_mm(e['coupled']['mean_residual_amplitude'])} | "
                 f"{_time(e['planning_time']['median'])} / "
                 f"{_time(e['planning_time_repeated']['median'])} | {f['fallbacks']} |")
    L.append("")
    if "bpnn_share_of_pso" in figs:
        sh = figs["bpnn_share_of_pso"]
        ok = all(v >= GENERAL_SHARE_TARGET for v in sh.values())
        L.append(f"BPNN's mean suppression as a share of PSO's on the same requests: "
                 f"{100 * sh['paper']:.1f} % (paper model), {100 * sh['coupled']:.1f} % "
                 f"(coupled); target >= {100 * GENERAL_SHARE_TARGET:.0f} % under both: "
                 f"{'MET' if ok else 'NOT MET'}.")
        L.append("")
    if result["robustness"]:
        _fig_robustness(plt, result, methods, out / "robustness.png", stat="mean")
        band = cfg.get("band")
        L += ["## Robustness: plans judged on arms they were not planned for", "",
              "The simulated arm's springs all scaled by 1 + error (stiffness), or its last "
              "link's mass (payload); every method plans for the nominal arm, except the band "
              f"methods (`*_band`), which plan for a stiffness band of +-{100 * band:g} %."
              if band is not None else "", ""]
        L += robustness_lines(result, methods)
        L += ["![robustness](robustness.png)", ""]
    L += ["![suppression vs duration](suppression_vs_duration.png)", "",
          "![suppression vs move size](suppression_vs_move.png)", ""]
    for note in result["notes"]:
        L.append(f"- note: {note}")
    (out / "results.json").write_text(json.dumps(jsonable(dict(result, general=figs),
                                                          strict=True), indent=1))
    (out / "README.md").write_text("\n".join(L) + "\n")
    return {"readme": out / "README.md", "json": out / "results.json", "figures": figs}
