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
The figures are drawn by :mod:`.figures`, the general section (:func:`write_general_report`)
is :mod:`.general_report`'s, the labels and number formats :mod:`.report_format`'s.
No ROS imports.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_planner.evaluation.figures import (fig_bars, fig_end_effector, fig_joints, fig_loss,
                                                fig_robustness, fig_table, pyplot)
from flexarm_planner.evaluation.general_report import general_figures, write_general_report
from flexarm_planner.evaluation.protocol import (REPEAT_TIMING_BELOW, REPEAT_TIMING_CALLS,
                                                 sample_histories)
from flexarm_planner.evaluation.report_format import (LABELS, PAPER, PAPER_FIGS, display_path,
                                                      fmt_mm, fmt_pct, fmt_time, is_finite)
from flexarm_planner.serialization import jsonable

__all__ = ["write_report", "write_general_report", "general_figures", "loss_csv_path", "PAPER",
           "TARGETS", "figure_names", "targets_table"]

#: Issue 7 targets: (paper model, coupled) mean suppression; BPNN planning time.
TARGETS = {"pso": (0.85, 0.80), "bpnn": (0.75, 0.70)}
BPNN_TIME_TARGET = 1e-3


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
        ok_p = row(f"{m.upper()} mean suppression, paper model >= {fmt_pct(tp, 0)}", fmt_pct(p),
                   p >= tp)
        ok_c = row(f"{m.upper()} mean suppression, coupled >= {fmt_pct(tc, 0)}", fmt_pct(c),
                   c >= tc)
        ref = PAPER[m][0]
        row(f"{m.upper()} beats the paper's {fmt_pct(ref)} (paper model)", fmt_pct(p), p > ref)
        if not ok_p:
            verdicts.append(f"{m.upper()} misses the paper-model target: {fmt_pct(p)} < "
                            f"{fmt_pct(tp, 0)}.")
        if not ok_c:
            verdicts.append(f"{m.upper()} misses the coupled-simulator target: {fmt_pct(c)} < "
                            f"{fmt_pct(tc, 0)}.")
        if p <= ref:
            verdicts.append(f"{m.upper()} does not beat the paper's {fmt_pct(ref)} "
                            f"(measured {fmt_pct(p)} under the paper model).")
    if "bpnn" in methods:
        t = summ["bpnn"]["planning_time"]["mean"]
        ok = row("BPNN mean planning time < 1 ms (first call, right after the previous "
                 "plan's simulation)", fmt_time(t), t < BPNN_TIME_TARGET)
        if not ok:
            verdicts.append(f"BPNN planning takes {fmt_time(t)} on average as the first call after "
                            "a simulation, not under 1 ms.")
        tr = summ["bpnn"].get("planning_time_repeated", {}).get("median", float("nan"))
        if math.isfinite(tr):
            ok_r = row("BPNN median planning time < 1 ms (the same request planned again at "
                       "once, as benchmarks/bench_planner.py)", fmt_time(tr), tr < BPNN_TIME_TARGET)
            if not ok_r:
                verdicts.append(f"BPNN planning takes {fmt_time(tr)} (median) even when repeated, "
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
                ok = (a > b) if is_finite(b) else None
                row(f"{m.upper()} beats {LABELS[peer]} ({mod}, mean{feas})",
                    f"{fmt_pct(a)} vs {fmt_pct(b)}", ok)
                if ok is False:
                    verdicts.append(f"{m.upper()} does not beat {LABELS[peer]} under the {mod} "
                                    f"model ({fmt_pct(a)} vs {fmt_pct(b)}).")
            a = summ[m]["coupled"]["mean_residual_amplitude"]
            b = summ[peer]["coupled"]["mean_residual_amplitude"]
            if is_finite(b):
                ok = a < b
                row(f"{m.upper()} residual amplitude below {LABELS[peer]} (coupled)",
                    f"{fmt_mm(a)} vs {fmt_mm(b)} mm", ok)
                if not ok:
                    verdicts.append(f"{m.upper()} leaves a larger residual amplitude than "
                                    f"{LABELS[peer]} in the coupled simulator "
                                    f"({fmt_mm(a)} vs {fmt_mm(b)} mm).")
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
    L.append(f"- BPNN model: `{display_path(cfg['model'])}`, sha256 `{prov.get('model_sha256')}`"
             if cfg.get("model") else "- BPNN model: none")
    if cfg.get("payload_model"):
        L.append(f"- BPNN payload model (requests carrying a payload): "
                 f"`{display_path(cfg['payload_model'])}`, sha256 "
                 f"`{prov.get('payload_model_sha256')}`")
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
        L.append(f"| {LABELS.get(m, m)}{feas} | {fmt_pct(e['paper']['mean_suppression'])} | "
                 f"{fmt_pct(e['paper']['median_suppression'])} | "
                 f"{fmt_pct(e['coupled']['mean_suppression'])} | "
                 f"{fmt_pct(e['coupled']['median_suppression'])} | "
                 f"{fmt_mm(e['coupled']['mean_peak_end_effector_deflection'])} | "
                 f"{fmt_mm(e['coupled']['mean_residual_amplitude'])} | "
                 f"{fmt_mm(e['paper']['mean_residual_amplitude'])} | "
                 f"{fmt_time(e['planning_time']['mean'])} | "
                 f"{fmt_time(e.get('planning_time_repeated', {}).get('median', float('nan')))} | "
                 f"{e['fell_back_to_qc']} | "
                 + (f"{fmt_pct(ref[0])} / {ref[1]:g} s |" if ref else "- |"))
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
            cells = [f"{fmt_pct(summ[m]['coupled']['mean_suppression'])} "
                     f"({fmt_pct(summ[m]['coupled']['median_suppression'])})"]
            cells += [f"{fmt_pct(rob[k][m]['coupled_mean_suppression'])} "
                      f"({fmt_pct(rob[k][m]['coupled_median_suppression'])})" for k in rob]
            L.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
        L.append("")
        L.append("Mean residual amplitude (mm, coupled):")
        L.append("")
        L.append("| method | " + " | ".join(names) + " |")
        L.append("|---|" + "---|" * len(names))
        for m in methods:
            cells = [fmt_mm(summ[m]["coupled"]["mean_residual_amplitude"])]
            cells += [fmt_mm(rob[k][m]["coupled_mean_residual_amplitude"]) for k in rob]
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
    plt = pyplot()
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
        fig_joints(plt, m, histories["methods"][m], out / f"joints_{m}.png")
        figures.append((f"joints_{m}.png", f"{LABELS.get(m, m)}: joint angles and deflection"
                        + (f" (Fig. {pf[0]})" if pf else "")))
        fig_end_effector(plt, m, histories["methods"][m], out / f"end_effector_{m}.png")
        figures.append((f"end_effector_{m}.png", f"{LABELS.get(m, m)}: end-effector path and "
                        "deflection" + (f" (Fig. {pf[1]})" if pf else "")))
    fig_bars(plt, result, methods, out / "fig30_suppression_per_sample.png")
    figures.append(("fig30_suppression_per_sample.png", "Per-sample suppression (Fig. 30)"))
    fig_table(plt, result, methods, out / "fig31_average_performance.png")
    figures.append(("fig31_average_performance.png", "Average performance (Fig. 31)"))
    why = fig_loss(plt, loss_csv_path(result["config"].get("model")), out / "fig23_bpnn_loss.png")
    if why is None:
        figures.append(("fig23_bpnn_loss.png", "BPNN training loss (Fig. 23)"))
    else:
        skipped.append(f"BPNN loss curve (Fig. 23): {why}")
    if result["robustness"]:
        fig_robustness(plt, result, methods, out / "robustness.png")
        figures.append(("robustness.png", "Robustness to stiffness and payload errors"))
    else:
        skipped.append("robustness plot: robustness study not run (--no-robustness)")
    result = dict(result, figures=[f for f, _ in figures], skipped_figures=skipped)
    (out / "results.json").write_text(json.dumps(jsonable(result, strict=True), indent=1))
    (out / "README.md").write_text(_markdown(result, methods, figures, skipped, command))
    return {"figures": [f for f, _ in figures], "skipped": skipped,
            "readme": out / "README.md", "json": out / "results.json"}
