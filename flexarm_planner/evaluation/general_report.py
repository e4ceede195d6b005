"""The evaluation report's general section (``flexarm evaluate --domain general``, issue 13):
rest-to-rest requests anywhere in the joint limits.  :func:`write_general_report` writes its
README.md (the table, the BPNN / PSO share against :data:`GENERAL_SHARE_TARGET`, the robustness
table of :func:`robustness_lines`), results.json and the figures; :func:`general_figures`
holds its figures as numbers.  No ROS imports.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flexarm_planner.evaluation.figures import fig_general, fig_robustness, pyplot
from flexarm_planner.evaluation.report_format import LABELS, fmt_mm, fmt_pct, fmt_time
from flexarm_planner.serialization import jsonable

__all__ = ["GENERAL_SHARE_TARGET", "general_figures", "robustness_lines", "write_general_report"]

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
                cells.append(f"{fmt_pct(e['mean_suppression'])} ({fmt_pct(e['min_suppression'])}) "
                             f"[{w.get('coupled', '-')} / {w.get('paper', '-')}]")
            else:
                r = rob[k][m]
                cells.append(f"{fmt_pct(r['coupled_mean_suppression'])} "
                             f"({fmt_pct(r.get('coupled_min_suppression'))}) "
                             f"[{r.get('coupled_worse_than_qc', '-')} / "
                             f"{r.get('paper_worse_than_qc', '-')}]")
        L.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    return L + [""]


def write_general_report(result: dict[str, Any], out: str | Path,
                         command: str = "flexarm evaluate") -> dict[str, Any]:
    """The general-domain section: README.md, results.json and two figures (suppression
    against the duration and against the size of the move) into ``out``, and with a
    robustness study its table (:func:`robustness_lines`) and ``robustness.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plt = pyplot()
    methods = list(result["config"]["methods"])
    fig_general(plt, result, methods, "duration", "duration (s)", out / "suppression_vs_duration.png")
    fig_general(plt, result, methods, "move", "size of the move, max |goal - start| (rad)",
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
        L.append(f"| {LABELS.get(m, m)} | {fmt_pct(e['paper']['mean_suppression'])} | "
                 f"{fmt_pct(e['coupled']['mean_suppression'])} | "
                 f"{fmt_pct(e['paper']['min_suppression'])} / "
                 f"{fmt_pct(e['coupled']['min_suppression'])} | "
                 f"{f['worse_than_qc']['paper']} / {f['worse_than_qc']['coupled']} | "
                 f"{fmt_mm(e['coupled']['mean_residual_amplitude'])} | "
                 f"{fmt_time(e['planning_time']['median'])} / "
                 f"{fmt_time(e['planning_time_repeated']['median'])} | {f['fallbacks']} |")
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
        fig_robustness(plt, result, methods, out / "robustness.png", stat="mean")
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
