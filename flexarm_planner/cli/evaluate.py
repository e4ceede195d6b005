"""``flexarm evaluate``: the paper's comparison (Sec. IV.D) plus input-shaping peers and a
robustness study; writes a report folder (README.md, results.json, PNG figures).

    flexarm evaluate [--set final|development] [--goals 20] [--seed S] [--model PATH]
                     [--payload-model PATH|none]
                     [--methods qc,pso,bpnn,zv,zvd,zv_mm]
                     [--pso-particles 99 --pso-iterations 80 --pso-polish 100] [--out report/]
                     [--robustness | --no-robustness] [--factors -0.2 -0.1 0.1 0.2] [--workers 2]
                     [--general 100]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.


def _methods(text: str) -> tuple[str, ...]:
    from flexarm_planner.evaluation.protocol import ALL_METHODS

    out = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [m for m in out if m not in ALL_METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown method(s) {bad}; choose from "
                                         f"{', '.join(ALL_METHODS)}")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flexarm_planner.evaluation.families import RequestFamily
    from flexarm_planner.evaluation.protocol import (ALL_METHODS, DEFAULT_BAND, DEFAULT_FACTORS,
                                                     DEFAULT_METHODS, DEVELOPMENT_SEEDS,
                                                     FINAL_SEED, TRAINING_SEEDS)

    family_names = [f.value for f in RequestFamily if f is not RequestFamily.UNIFORM]

    parser.add_argument("--set", dest="goal_set", choices=("final", "development"), default=None,
                        help="which goal set (docs/evaluation.md): final = seed "
                             f"{FINAL_SEED}, never used for a decision; development = any "
                             "other seed, for decisions (default: final without --seed, "
                             "development with it)")
    parser.add_argument("--goals", type=int, default=20, help="number of random goals (default 20)")
    parser.add_argument("--seed", type=int, default=None,
                        help=f"seed of the goals (default: the final set's, {FINAL_SEED}); "
                             f"development seeds used so far: "
                             f"{', '.join(map(str, DEVELOPMENT_SEEDS))}; the trainer's "
                             f"{', '.join(map(str, TRAINING_SEEDS))} are refused")
    parser.add_argument("--duration", type=float, default=1.0, help="motion duration, s (default 1)")
    parser.add_argument("--model", default=None,
                        help="BPNN model file (default models/default.npz; bpnn is skipped with a "
                             "note when the default is absent)")
    parser.add_argument("--payload-model", default=None, metavar="PATH",
                        help="BPNN model file of the bpnn requests carrying a payload (the "
                             "planner's payload_model; payload 0 keeps --model), recorded in "
                             "results.json (default: the shipped "
                             "models/general_families_payload.npz when the default model is "
                             "used and it exists for the arm; none: no payload model)")
    parser.add_argument("--methods", type=_methods, default=DEFAULT_METHODS,
                        help="comma-separated methods (default " + ",".join(DEFAULT_METHODS)
                             + "; also " + ",".join(m for m in ALL_METHODS
                                                    if m not in DEFAULT_METHODS)
                             + "); qc is always included")
    parser.add_argument("--pso-particles", type=int, default=None, help="PSO swarm size (99)")
    parser.add_argument("--pso-iterations", type=int, default=None, help="PSO iterations (80)")
    parser.add_argument("--pso-polish", type=int, default=None,
                        help="PSO L-BFGS-B polish iterations (default: PsoSettings, 100)")
    parser.add_argument("--out", default="report", help="report folder (default report/)")
    parser.add_argument("--robustness", action=argparse.BooleanOptionalAction, default=True,
                        help="stiffness/payload robustness study (default on)")
    parser.add_argument("--factors", type=float, nargs="+", default=DEFAULT_FACTORS,
                        metavar="E",
                        help="relative errors of the robustness study (default -0.2 -0.1 0.1 0.2)")
    parser.add_argument("--band", type=float, default=DEFAULT_BAND, metavar="U",
                        help="relative stiffness uncertainty the methods pso_band and bpnn_band "
                             f"plan for (default {DEFAULT_BAND:g}: +-{100 * DEFAULT_BAND:g} %%)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sample", type=int, default=1,
                        help="goal number (1-based) shown in the per-sample figures (default 1)")
    parser.add_argument("--arm", default=None, help="arm parameters YAML (default: the paper's arm)")
    parser.add_argument("--general", type=int, default=100, metavar="N",
                        help="also N rest-to-rest requests of the general domain (start and goal "
                             "anywhere in the joint limits, 0.5-2.5 s; same set and seed, their "
                             "own random stream), reported in OUT/general/ (default 100; 0: none)")
    parser.add_argument("--families", type=int, default=0, metavar="N",
                        help="also N requests of each request family of the general domain "
                             "besides the uniform one (goals or starts at and near a joint "
                             "limit, short moves, single-joint moves, short and long "
                             "durations; evaluation.families), each family from its own stream "
                             "of the same set and seed, reported in OUT/families/FAMILY/ and "
                             "summed up in one table (default 0: none)")
    parser.add_argument("--family", action="append", default=None, metavar="NAME",
                        choices=family_names,
                        help="with --families: only this family (repeat for several; "
                             f"{', '.join(family_names)}; default: every one)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--look-log", default=None, metavar="MD",
                        help="the log of looks at the final set that a final-set evaluation "
                             "appends its row to (default: docs/evaluation.md of the source "
                             "checkout, none for an installed package)")


def run(args: argparse.Namespace) -> int:

    from flexarm_planner.physics.arm import ArmParameterError, default_arm, load_arm
    from flexarm_planner.planning.bpnn import (BpnnModel, ModelFileError, shipped_model_for,
                                               shipped_payload_model_for)
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.evaluation.protocol import (FINAL_SEED, EvaluationConfig, run_evaluation,
                                                     uses_model,
                                                     sample_histories)
    from flexarm_planner.provenance import command_line, git_commit
    from flexarm_planner.resources import (SHIPPED, default_model_path,
                                           default_payload_model_path, payload_model_choice)
    from flexarm_planner.planning.pso import PsoSettings
    from flexarm_planner.evaluation.report import write_general_report, write_report

    def err(msg: str) -> int:
        print(f"flexarm evaluate: {msg}", file=sys.stderr)
        return 2

    try:
        arm = load_arm(args.arm) if args.arm else default_arm()
    except ArmParameterError as exc:
        return err(str(exc))
    methods = tuple(args.methods)
    model = None
    if uses_model(methods) and args.model:
        try:
            BpnnModel.load(args.model, arm)
        except ModelFileError as exc:
            return err(str(exc))
        model = str(args.model)
    elif uses_model(methods):  # the shipped model, where it is for this arm
        try:
            shipped, why = shipped_model_for(arm, default_model_path())
        except ModelFileError as exc:
            return err(str(exc))
        if shipped is None:
            print(f"flexarm evaluate: {why}: bpnn is skipped", file=sys.stderr)
        else:
            model = str(default_model_path())
    payload_model = None
    choice = payload_model_choice(args.model, args.payload_model) if model is not None else None
    if choice == SHIPPED:
        try:  # the shipped one beside the shipped model, where it is for this arm
            shipped, _ = shipped_payload_model_for(arm, default_payload_model_path())
        except ModelFileError as exc:
            return err(str(exc))
        payload_model = str(default_payload_model_path()) if shipped is not None else None
    elif choice is not None:
        try:  # loaded and checked as the planner does (its arm, a payload range above 0 kg)
            Planner(arm, payload_model=choice)
        except ModelFileError as exc:
            return err(str(exc))
        payload_model = str(choice)
    pso_kw = {k: v for k, v in (("particles", args.pso_particles),
                                ("iterations", args.pso_iterations),
                                ("polish_iterations", args.pso_polish)) if v is not None}
    try:
        pso = dataclasses.replace(PsoSettings(), **pso_kw)
        goal_set = args.goal_set or ("final" if args.seed is None else "development")
        seed = FINAL_SEED if args.seed is None and goal_set == "final" else args.seed
        if seed is None:
            return err("a development set needs --seed (the development seeds are listed in "
                       "docs/evaluation.md)")
        config = EvaluationConfig(goals=args.goals, seed=seed, goal_set=goal_set,
                                  duration=args.duration,
                                  methods=methods, model=model, pso=pso,
                                  payload_model=payload_model,
                                  robustness=args.robustness, factors=args.factors,
                                  workers=args.workers, sample=args.sample - 1, arm=arm,
                                  band=args.band)
    except ValueError as exc:
        return err(str(exc))
    command = command_line(getattr(args, "argv", None) or sys.argv[1:])
    # the commit before anything is written: the reports below are tracked files (report/),
    # so a commit read after the first one is written would say -dirty
    commit = git_commit()
    try:
        result = run_evaluation(config, progress=not args.no_progress,
                                log=lambda s: print(s, file=sys.stderr), command=command,
                                commit=commit)
    except (ValueError, ModelFileError) as exc:
        return err(str(exc))
    held = result["held_out"]
    print(f"goal set: {config.goal_set}, seed {config.seed}, {config.goals} goals; held out: "
          f"minimum distance of a goal or its mirror to the trainer's sample plan "
          f"{held['sample_plan']['min_distance']:.4g} rad ({held['sample_plan']['requests']} "
          "goals)" + (f", to the model's stored training requests "
                      f"{held['model']['min_distance']:.4g} (normalised; "
                      f"{held['model']['requests']} requests)" if held["model"] else
                      ", the model stores no training requests" if model else "")
          + f"; tolerance {held['tolerance']:g}")
    info = write_report(result, args.out, sample_histories(result), command=command)
    _print_table(result, result["config"]["methods"])
    for note in result["notes"]:
        print(f"note: {note}")
    print(f"report: {info['readme']} ({len(info['figures'])} figures, results.json)")
    if args.general > 0:
        general = dataclasses.replace(config, domain="general", goals=args.general, sample=0)
        try:
            gres = run_evaluation(general, progress=not args.no_progress,
                                  log=lambda s: print(s, file=sys.stderr), command=command,
                                  commit=commit)
        except (ValueError, ModelFileError) as exc:
            return err(str(exc))
        ginfo = write_general_report(gres, Path(args.out) / "general", command=command)
        print(f"general requests ({args.general}, seed {config.seed}, stream 2):")
        _print_table(gres, gres["config"]["methods"])
        share = ginfo["figures"].get("bpnn_share_of_pso")
        if share:
            print(f"BPNN / PSO mean suppression: {100 * share['paper']:.1f} % (paper), "
                  f"{100 * share['coupled']:.1f} % (coupled)")
        print(f"general report: {ginfo['readme']}")
    if args.families > 0:
        rc = _families(args, config, command, commit)
        if rc:
            return rc
    if config.goal_set == "final":
        _log_look(args, result, ginfo["figures"].get("bpnn_share_of_pso")
                  if args.general > 0 else None)
    return 0


def _families(args, config, command, commit) -> int:
    """The general planner per request family (issue 34): one general report per family and
    a table of them."""
    from flexarm_planner.evaluation.families import RequestFamily
    from flexarm_planner.evaluation.protocol import run_evaluation
    from flexarm_planner.evaluation.report import write_general_report
    from flexarm_planner.planning.bpnn import ModelFileError

    rows = []
    for family in RequestFamily:
        if family is RequestFamily.UNIFORM or (args.family and family.value not in args.family):
            continue
        cfg = dataclasses.replace(config, domain="general", family=family.value,
                                  goals=args.families, robustness=False, sample=0)
        try:
            res = run_evaluation(cfg, progress=not args.no_progress,
                                 log=lambda s: print(s, file=sys.stderr), command=command,
                                 commit=commit)
        except (ValueError, ModelFileError) as exc:
            print(f"flexarm evaluate: family {family.value}: {exc}", file=sys.stderr)
            return 2
        info = write_general_report(res, Path(args.out) / "families" / family.value,
                                    command=command)
        rows.append((family.value, res, info["figures"].get("bpnn_share_of_pso")))
    methods = [m for m in ("pso", "bpnn") if m in config.methods]
    print(f"request families ({args.families} requests each, seed {config.seed}; mean "
          "suppression paper / coupled; worse: plans worse than QC under either model; "
          "clipped: answers with a clipping warning):")
    head = "".join(f" {m + ' (paper / coupled)':>22}" for m in methods)
    print(f"{'family':<16}{head} {'BPNN / PSO':>18} {'worse':>6} {'clipped':>8}")
    for name, res, share in rows:
        cells = "".join(
            f" {100 * res['summary'][m]['paper']['mean_suppression']:9.1f} / "
            f"{100 * res['summary'][m]['coupled']['mean_suppression']:5.1f} %" for m in methods)
        share_text = (f"{100 * share['paper']:6.1f} / {100 * share['coupled']:5.1f} %" if share
                      else f"{'-':>16}")
        worse = clipped = 0
        if "bpnn" in methods:
            for smp in res["samples"]:
                b = smp["methods"]["bpnn"]
                if b["feasible"]:
                    worse += int(any(b[mod]["J"] > smp["methods"]["qc"][mod]["J"]
                                     for mod in ("paper", "coupled")))
                    clipped += int(any("clipped" in w for w in b["warnings"]))
        print(f"{name:<16}{cells} {share_text:>18} {worse:>6} {clipped:>8}")
    return 0


def _log_look(args, result, share) -> None:
    """Append this final-set evaluation to the log of looks (docs/evaluation.md)."""
    from flexarm_planner.evaluation.looks import append_look, look_row
    from flexarm_planner.resources import SOURCE_ROOT

    log = Path(args.look_log) if args.look_log else SOURCE_ROOT / "docs" / "evaluation.md"
    if not log.is_file():
        print(f"flexarm evaluate: no log of looks at {log}: this look is not recorded",
              file=sys.stderr)
        return
    append_look(log, look_row(result, share))
    print(f"look at the final set recorded in {log}: write there what was decided after it")


def _print_table(result, methods) -> None:
    summ = result["summary"]
    print(f"{'method':<8} {'supp. paper':>12} {'supp. coupled':>14} {'resid. ampl.':>13} "
          f"{'plan time (first, mean)':>23} {'(repeated, median)':>18}")
    for m in methods:
        e = summ[m]
        rep = e["planning_time_repeated"]["median"]
        print(f"{m:<8} {100 * e['paper']['mean_suppression']:>11.1f}% "
              f"{100 * e['coupled']['mean_suppression']:>13.1f}% "
              f"{1000 * e['coupled']['mean_residual_amplitude']:>10.1f} mm "
              f"{e['planning_time']['mean']:>22.4f}s "
              + (f"{rep:>17.4f}s" if math.isfinite(rep) else f"{'-':>18}"))
