"""``flexarm evaluate``: the paper's comparison (Sec. IV.D) plus input-shaping peers and a
robustness study; writes a report folder (README.md, results.json, PNG figures).

    flexarm evaluate [--goals 20] [--seed 2020] [--model PATH] [--methods qc,pso,bpnn,zv,zvd,zv_mm]
                     [--pso-particles 99 --pso-iterations 80 --pso-polish 100] [--out report/]
                     [--robustness | --no-robustness] [--factors -0.2 -0.1 0.1 0.2] [--workers 2]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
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
    from flexarm_planner.evaluation.protocol import DEFAULT_FACTORS, DEFAULT_METHODS, EVAL_SEED

    parser.add_argument("--goals", type=int, default=20, help="number of random goals (default 20)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED,
                        help=f"seed of the goals (default {EVAL_SEED}; 0 is the trainer's and refused)")
    parser.add_argument("--duration", type=float, default=1.0, help="motion duration, s (default 1)")
    parser.add_argument("--model", default=None,
                        help="BPNN model file (default models/default.npz; bpnn is skipped with a "
                             "note when the default is absent)")
    parser.add_argument("--methods", type=_methods, default=DEFAULT_METHODS,
                        help="comma-separated methods (default " + ",".join(DEFAULT_METHODS)
                             + "; also zvd_mm); qc is always included")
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
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sample", type=int, default=1,
                        help="goal number (1-based) shown in the per-sample figures (default 1)")
    parser.add_argument("--arm", default=None, help="arm parameters YAML (default: the paper's arm)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:

    from flexarm_planner.physics.arm import ArmParameterError, default_arm, load_arm
    from flexarm_planner.planning.bpnn import BpnnModel, ModelFileError
    from flexarm_planner.evaluation.protocol import EvaluationConfig, run_evaluation, sample_histories
    from flexarm_planner.resources import default_model_path
    from flexarm_planner.planning.pso import PsoSettings
    from flexarm_planner.evaluation.report import write_report

    def err(msg: str) -> int:
        print(f"flexarm evaluate: {msg}", file=sys.stderr)
        return 2

    try:
        arm = load_arm(args.arm) if args.arm else default_arm()
    except ArmParameterError as exc:
        return err(str(exc))
    methods = tuple(args.methods)
    model = None
    if "bpnn" in methods:
        path = Path(args.model) if args.model else default_model_path()
        if path.is_file():
            try:
                BpnnModel.load(path, arm)
            except ModelFileError as exc:
                return err(str(exc))
            model = str(path)
        elif args.model:
            return err(f"model file not found: {path}")
        else:
            print(f"flexarm evaluate: no model at {path}: bpnn is skipped (train one with "
                  "`flexarm train`)", file=sys.stderr)
    pso_kw = {k: v for k, v in (("particles", args.pso_particles),
                                ("iterations", args.pso_iterations),
                                ("polish_iterations", args.pso_polish)) if v is not None}
    try:
        pso = dataclasses.replace(PsoSettings(), **pso_kw)
        config = EvaluationConfig(goals=args.goals, seed=args.seed, duration=args.duration,
                                  methods=methods, model=model, pso=pso,
                                  robustness=args.robustness, factors=args.factors,
                                  workers=args.workers, sample=args.sample - 1, arm=arm)
    except ValueError as exc:
        return err(str(exc))
    try:
        result = run_evaluation(config, progress=not args.no_progress,
                                log=lambda s: print(s, file=sys.stderr))
    except ValueError as exc:
        return err(str(exc))
    command = "flexarm evaluate " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "evaluate" else "flexarm evaluate"
    info = write_report(result, args.out, sample_histories(result), command=command.strip())
    summ = result["summary"]
    print(f"{'method':<8} {'supp. paper':>12} {'supp. coupled':>14} {'resid. ampl.':>13} "
          f"{'plan time (first, mean)':>23} {'(repeated, median)':>18}")
    for m in result["config"]["methods"]:
        e = summ[m]
        print(f"{m:<8} {100 * e['paper']['mean_suppression']:>11.1f}% "
              f"{100 * e['coupled']['mean_suppression']:>13.1f}% "
              f"{1000 * e['coupled']['mean_residual_amplitude']:>10.1f} mm "
              f"{e['planning_time']['mean']:>22.4f}s "
              + (f"{rep:>17.4f}s" if math.isfinite(rep := e['planning_time_repeated']['median'])
                 else f"{'-':>18}"))
    for note in result["notes"]:
        print(f"note: {note}")
    print(f"report: {info['readme']} ({len(info['figures'])} figures, results.json)")
    return 0
