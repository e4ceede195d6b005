"""The evaluation report's figures (PNG, matplotlib with the Agg backend, imported only when a
figure is drawn): per method the joint angles and deflections and the end-effector path
(paper Fig. 15-27), the per-sample suppression bars (Fig. 30), the average performance table
(Fig. 31), the training loss or the general network's learning curve (Fig. 23), the
robustness plot and the general section's suppression scatter.  Each ``fig_*`` writes one file.
No ROS imports.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from flexarm_planner.evaluation.report_format import (COLORS, LABELS, PAPER, PAPER_FIGS, fmt_mm,
                                                      fmt_pct, fmt_time)

__all__ = ["pyplot", "fig_joints", "fig_end_effector", "fig_bars", "fig_table", "fig_loss",
           "fig_robustness", "fig_general"]


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib  # heavy to import, and only the figures need it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_joints(plt, m, hist, path):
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


def fig_end_effector(plt, m, hist, path):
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


def fig_bars(plt, result, methods, path):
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


def fig_table(plt, result, methods, path):
    summ = result["summary"]
    cols = ["method", "mean supp.\npaper", "median supp.\npaper", "mean supp.\ncoupled",
            "median supp.\ncoupled", "peak ee defl.\ncoupled (mm)", "residual ampl.\ncoupled (mm)",
            "mean plan\ntime", "paper: supp. /\nrun time"]
    rows = []
    for m in methods:
        e = summ[m]
        ref = PAPER.get(m)
        rows.append([LABELS.get(m, m), fmt_pct(e["paper"]["mean_suppression"]),
                     fmt_pct(e["paper"]["median_suppression"]),
                     fmt_pct(e["coupled"]["mean_suppression"]),
                     fmt_pct(e["coupled"]["median_suppression"]),
                     fmt_mm(e["coupled"]["mean_peak_end_effector_deflection"]),
                     fmt_mm(e["coupled"]["mean_residual_amplitude"]),
                     fmt_time(e["planning_time"]["mean"]),
                     f"{fmt_pct(ref[0])} / {ref[1]:g} s" if ref else "-"])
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


def fig_loss(plt, csv_path, path) -> str | None:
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


def fig_robustness(plt, result, methods, path, stat: str = "median"):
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


def fig_general(plt, result, methods, key, xlabel, path):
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
