"""``flexarm train``: the offline trainer (PSO database, BPNN fit, export).

    flexarm train database --db models/pso_database.sqlite [--workers N | --scheduler ADDR]
    flexarm train fit      --db models/pso_database.npz --model models/default.npz
    flexarm train all      (database, then fit)
    flexarm train export   --db models/pso_database.sqlite --out pso_database.npz
    flexarm train general  --model models/default.npz   (the shipped general model)

``python -m flexarm_planner.trainer ...`` is the same command.  Heavy imports
(numba, torch, dask, matplotlib) happen inside :func:`run`.  See docs/training.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
from pathlib import Path

from flexarm_planner.trainer.settings import FitSettings

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.

DEFAULT_DB = "models/pso_database.sqlite"
#: what ``fit`` reads by default: the committed export of the shipped database
DEFAULT_FIT_DB = "models/pso_database.npz"
DEFAULT_MODEL = "models/default.npz"
DEFAULT_REPORT = "models/default_training.md"

# PSO options: (option name, PsoSettings field, type, help).  Defaults come from PsoSettings.
_PSO_OPTIONS = [
    ("particles", int, "swarm size (paper: 99)"),
    ("iterations", int, "PSO iterations (paper: 80)"),
    ("inertia", float, "inertia w (paper: 0.7298)"),
    ("cognitive", float, "cognitive factor c1 (paper: 1.49618)"),
    ("social", float, "social factor c2 (paper: 1.49618)"),
    ("velocity_clamp", float, "v_max as a fraction of the box width"),
    ("init_spread", float, "initial spread as a fraction of the box half-width"),
    ("theta_span", float, "search box half-width of via angles (x displacement)"),
    ("omega_span", float, "search box half-width of via velocities (x displacement / T)"),
    ("alpha_span", float, "search box half-width of via accelerations (x displacement / T^2)"),
    ("min_scale", float, "smallest displacement scale of the box, rad"),
    ("n_via", int, "via-points per joint (N = 3)"),
    ("dt", float, "objective resolution, s"),
    ("patience", int, "stop after this many iterations without improvement"),
    ("tolerance", float, "relative improvement counted by --patience"),
    ("polish_iterations", int, "L-BFGS-B polish iterations after the swarm (0: plain PSO)"),
    ("polish_objective", str, "what the polish minimises: paper, coupled or both"),
    ("paper_weight", float, "weight of the paper model's J in the 'both' polish objective"),
    ("coupled_dt", float, "RK4 step of the coupled objective, s"),
    ("regularization", float, "Tikhonov pull of the polish towards X0 (box-normalised)"),
    ("limit_penalty", float, "polish's weight of the squared joint-limit excursion, per rad^2"),
]


def _add_db(p: argparse.ArgumentParser, default: str = DEFAULT_DB) -> None:
    p.add_argument("--db", default=default, metavar="PATH",
                   help=f"PSO database: SQLite, or for fit also its .npz export "
                        f"(default: {default})")


def _add_arm(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", metavar="YAML", default=None,
                   help="arm parameters file (default: the paper's arm, = config/arm.yaml)")


def _add_database_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("sample plan (stored in the database; a rerun must match)")
    g.add_argument("--grid", type=int, default=7, metavar="G",
                   help="grid goals per joint, G^n in all (default: 7, the paper's 7^3; 0: none)")
    g.add_argument("--random", type=int, default=300, metavar="R",
                   help="uniform random goals after the grid (default: 300)")
    g.add_argument("--goal-lower", type=float, nargs="+", metavar="RAD",
                   help="goal box lower corner, 1 or n values (default: joint lower limits)")
    g.add_argument("--goal-upper", type=float, nargs="+", metavar="RAD",
                   help="goal box upper corner (default: joint upper limits)")
    g.add_argument("--duration", type=float, nargs="+", default=[1.0], metavar="S",
                   help="motion duration, or MIN MAX for a uniform range (default: 1)")
    g.add_argument("--start-lower", type=float, nargs="+", metavar="RAD",
                   help="start position range lower corner (default: 0)")
    g.add_argument("--start-upper", type=float, nargs="+", metavar="RAD",
                   help="start position range upper corner (default: = --start-lower)")
    g.add_argument("--seed", type=int, default=0,
                   help="seed of the random goals/starts/durations and of every PSO (default: 0)")
    g = p.add_argument_group("PSO settings (default: the paper's; stored in the database)")
    for name, typ, help_ in _PSO_OPTIONS:
        g.add_argument("--" + name.replace("_", "-"), dest="pso_" + name, type=typ, default=None,
                       metavar={int: "N", float: "X"}.get(typ, "S"), help=help_)
    g.add_argument("--pso", action="append", default=[], metavar="FIELD=VALUE",
                   help="any other PsoSettings field (VALUE parsed as JSON, else a string); "
                        "repeatable")
    g = p.add_argument_group("execution (not part of the database identity)")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: os.cpu_count(); 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the searches on this Dask distributed scheduler "
                        "(e.g. tcp://10.0.0.5:8786) instead of local processes")
    g.add_argument("--limit", type=int, default=None, metavar="K",
                   help="only the first K samples of the plan (partial run, resumable)")


def _add_fit_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default=DEFAULT_MODEL, metavar="OUT",
                   help=f"model file to write (default: {DEFAULT_MODEL}); the loss curve goes "
                        f"next to it as OUT_loss.csv / OUT_loss.png")
    p.add_argument("--report", default=None, metavar="MD",
                   help="training report (default: OUT_training.md next to the model, "
                        f"i.e. {DEFAULT_REPORT} for the default model; 'none': no report)")
    g = p.add_argument_group("fit")
    d = FitSettings()  # the library's defaults: one set for both
    g.add_argument("--hidden", type=int, default=d.hidden,
                   help=f"hidden tanh units (default: {d.hidden})")
    g.add_argument("--epochs", type=int, default=d.epochs, help=f"epochs (default: {d.epochs})")
    g.add_argument("--batch-size", type=int, default=d.batch_size,
                   help=f"mini-batch size (default: {d.batch_size})")
    g.add_argument("--learning-rate", type=float, default=d.learning_rate,
                   help=f"Adam step (default: {d.learning_rate:g})")
    g.add_argument("--weight-decay", type=float, default=d.weight_decay,
                   help=f"Adam weight decay (default: {d.weight_decay:g})")
    g.add_argument("--validation", type=float, default=d.validation_fraction, metavar="FRACTION",
                   help=f"validation fraction (default: {d.validation_fraction:g})")
    g.add_argument("--fit-seed", type=int, default=d.seed,
                   help=f"seed of the split and weights (default: {d.seed})")
    g.add_argument("--max-seconds", type=float, default=None,
                   help="stop the fit after this many seconds (best weights so far are kept)")
    g.add_argument("--threads", type=int, default=d.threads, metavar="T",
                   help=f"torch threads for the fit (default: {d.threads}, fastest for this "
                        "small network; 0: torch's default)")
    g.add_argument("--log-every", type=int, default=d.log_every, metavar="E",
                   help=f"print the losses every E epochs (default: {d.log_every}; 0: never)")
    g.add_argument("--finetune-steps", type=int, default=d.finetune_steps, metavar="K",
                   help="after the MSE fit, K steps fine-tuning the network on the objective "
                        f"(paper + coupled J) of its own plans (default: {d.finetune_steps}; "
                        "0: the paper's MSE fit only)")
    g.add_argument("--extra-db", action="append", default=[], metavar="PATH",
                   help="another PSO database (same arm and PSO settings) whose samples are "
                        "added to the fit; repeatable")
    g.add_argument("--no-exemplars", action="store_true",
                   help="do not store the training samples in the model as database exemplars "
                        "(the planner then scores the network's correction alone)")
    g.add_argument("--no-mirror", action="store_true",
                   help="do not add the mirror image (theta -> -theta) of each sample, which "
                        "the arm's symmetry makes exact (default: add them)")
    g.add_argument("--finetune-batch", type=int, default=d.finetune_batch, metavar="B",
                   help=f"requests per fine-tuning step (default: {d.finetune_batch})")
    g.add_argument("--finetune-learning-rate", type=float, default=d.finetune_learning_rate,
                   metavar="LR", help="Adam step of the fine-tuning (default: "
                                      f"{d.finetune_learning_rate:g})")
    g.add_argument("--finetune-workers", type=int, default=d.finetune_workers, metavar="W",
                   help="threads evaluating the objective during the fine-tuning (default: "
                        f"{d.finetune_workers}, the number of cores)")


#: The recipe of the shipped model (models/default_training.md, general_one_head_training.md):
#: a one-head stage, then an eight-head stage from it at a lower learning rate.
RECIPE_STAGE1_STEPS = 2500
RECIPE_STAGE2_STEPS = 1500
RECIPE_STAGE2_HEADS = 8
RECIPE_STAGE2_LEARNING_RATE = 3e-4


def _add_general_options(p: argparse.ArgumentParser) -> None:
    from_ = "AmortizedSettings"
    p.add_argument("--model", default=DEFAULT_MODEL, metavar="OUT",
                   help=f"model file to write (default: {DEFAULT_MODEL}); the checkpoint is "
                        "OUT.ckpt, the learning curve OUT_loss.csv / OUT_loss.png, the report "
                        "OUT_training.md")
    _add_arm(p)
    g = p.add_argument_group(f"training (defaults: {from_}; stored in the checkpoint and model)")
    g.add_argument("--steps", type=int, default=None, metavar="K", help="optimiser steps (default: 5000)")
    g.add_argument("--batch-size", type=int, default=None, metavar="B",
                   help="fresh random requests per step (default: 256)")
    g.add_argument("--learning-rate", type=float, default=None, metavar="LR",
                   help="Adam's initial step, cosine-annealed (default: 1e-3)")
    g.add_argument("--hidden", type=int, default=None, metavar="H", help="hidden tanh units (default: 256)")
    g.add_argument("--loss", choices=("log", "ratio"), default=None,
                   help="per-request fit term: log(J/J_qc) or J/J_qc (default: log)")
    g.add_argument("--objective-steps", type=int, default=None, metavar="S",
                   help="grid steps per motion of the paper objective (default: 160)")
    g.add_argument("--paper-slice", type=float, default=None, metavar="FRACTION",
                   help="share of each batch from rest at 0 in 1 s (default: 0.2)")
    g.add_argument("--coupled-weight", type=float, default=None, metavar="C",
                   help="weight of the linearised coupled model in the fit term, (1 - C) "
                        "J/J_qc (paper) + C J_lin/J_lin,qc (default: 0, the paper model "
                        "alone; 0.4 is the planner's blend)")
    g.add_argument("--linear-step", type=float, default=None, metavar="S",
                   help="longest exact step of the linearised model, s (default: 0.01)")
    g.add_argument("--heads", type=int, default=None, metavar="H",
                   help="plans the network proposes per request, trained winner-takes-all; the "
                        "planner scores each (default: 1; the shipped model: 8, from a one-head "
                        "model with --init)")
    g.add_argument("--head-epsilon", type=float, default=None, metavar="E",
                   help="share of a request's cost carried by its losing heads (default: 0.05)")
    g.add_argument("--head-spread", type=float, default=None, metavar="S",
                   help="noise the heads beyond the first start with, in units of the first "
                        "head's weight spread (default: 0.5)")
    g.add_argument("--seed", type=int, default=None, help="seed of the requests and weights (default: 0)")
    g = p.add_argument_group("execution (not part of the model's identity)")
    g.add_argument("--exemplars", default=DEFAULT_FIT_DB, metavar="DB",
                   help="PSO database whose samples the model keeps as exemplars, scored "
                        f"beside the network (default: {DEFAULT_FIT_DB}; 'none': none)")
    g.add_argument("--threads", type=int, default=0, metavar="T",
                   help="torch threads (default: 0, torch's default = the cores); a resumed run "
                        "reproduces an uninterrupted one on the same thread count")
    g.add_argument("--max-minutes", type=float, default=None, metavar="M",
                   help="stop after M minutes of this run, checkpointed; rerun to resume")
    g.add_argument("--restart", action="store_true",
                   help="ignore an existing checkpoint and start afresh")
    g.add_argument("--init", default=None, metavar="MODEL",
                   help="start from this general model's weights (a second training stage, "
                        "e.g. --learning-rate 3e-4); its sha256 is recorded; implies "
                        "--stages 1")
    g = p.add_argument_group("the recipe (the shipped model's stages, for any arm)")
    g.add_argument("--stages", type=int, choices=(1, 2), default=None,
                   help="2 (default without --init): stage 1, one head (--steps, default "
                        f"{RECIPE_STAGE1_STEPS}), into OUT_stage1.npz; then stage 2 from it "
                        f"with --stage2-heads heads, --stage2-steps steps at "
                        "--stage2-learning-rate, into OUT. 1: the one stage the options give")
    g.add_argument("--stage2-steps", type=int, default=RECIPE_STAGE2_STEPS, metavar="K",
                   help=f"steps of stage 2 (default {RECIPE_STAGE2_STEPS})")
    g.add_argument("--stage2-heads", type=int, default=RECIPE_STAGE2_HEADS, metavar="H",
                   help=f"heads of stage 2 (default {RECIPE_STAGE2_HEADS})")
    g.add_argument("--stage2-learning-rate", type=float, default=RECIPE_STAGE2_LEARNING_RATE,
                   metavar="LR", help="learning rate of stage 2 (default "
                                      f"{RECIPE_STAGE2_LEARNING_RATE:g})")
    g.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="checkpoint file (default: OUT.ckpt)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    p = sub.add_parser("database", help="run the PSO searches into the database (resumable)",
                       description="Run one PSO search per sample of the plan and store each "
                                   "finished sample in the SQLite database. Killing it at any "
                                   "moment and rerunning the same command resumes.")
    _add_db(p)
    _add_arm(p)
    _add_database_options(p)
    p = sub.add_parser("fit", help="train the BPNN on a database and write the model",
                       description="Train the BPNN on a PSO database (SQLite or its .npz "
                                   "export; default the committed export of the shipped "
                                   "database); write the model file, the loss curve (CSV, PNG) "
                                   "and a training report.")
    _add_db(p, DEFAULT_FIT_DB)
    _add_arm(p)
    _add_fit_options(p)
    p = sub.add_parser("all", help="database, then fit",
                       description="Build (or resume) the PSO database, then fit the model.")
    _add_db(p)
    _add_arm(p)
    _add_database_options(p)
    _add_fit_options(p)
    p = sub.add_parser("export", help="export a database to .npz",
                       description="Write every stored sample as arrays into a .npz file.")
    _add_db(p)
    p.add_argument("--out", required=True, metavar="X.npz", help="output .npz file")
    p = sub.add_parser("general", help="train the general model on the objective (shipped model)",
                       description="Train the general network (rest-to-rest requests anywhere "
                                   "in the joint limits, durations 0.5-2.5 s) on the J of its "
                                   "own plans over fresh random requests (docs/training.md). "
                                   "Checkpoints every 100 steps; killing it and rerunning the "
                                   "same command resumes.")
    _add_general_options(p)
    for action in ("database", "fit", "all", "export", "general"):
        sub.choices[action].add_argument("--no-progress", action="store_true",
                                         default=argparse.SUPPRESS, help="no progress bar")


def command_line() -> str:
    """The command line of this process, as the user would retype it."""
    argv = list(sys.argv)
    prog = Path(argv[0]).name if argv else ""
    if prog == "__main__.py" and "trainer" in argv[0]:
        return "python -m flexarm_planner.trainer " + shlex.join(argv[1:])
    if prog in ("flexarm", "cli.py", "__main__.py") or (len(argv) > 1 and argv[1] == "train"):
        return "flexarm " + shlex.join(argv[1:])
    return shlex.join(argv)


def _pso_settings(args: argparse.Namespace):
    from flexarm_planner.planning.pso import PsoSettings

    fields = {f.name for f in dataclasses.fields(PsoSettings)}
    kw = {}
    for item in getattr(args, "pso", []) or []:
        name, sep, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in fields:
            raise ValueError(f"--pso {item!r}: expected FIELD=VALUE with FIELD one of "
                             f"{sorted(fields)}")
        try:
            kw[name] = json.loads(value)
        except json.JSONDecodeError:
            kw[name] = value
    for name, _t, _h in _PSO_OPTIONS:
        v = getattr(args, "pso_" + name)
        if v is None:
            continue
        if name not in fields:
            raise ValueError(f"--{name.replace('_', '-')}: this flexarm's PsoSettings has no "
                             f"field {name!r}")
        kw[name] = v
    return PsoSettings(**kw)


def _plan(args: argparse.Namespace):
    from flexarm_planner.trainer.database import SamplePlan

    d = list(args.duration)
    if len(d) not in (1, 2):
        raise ValueError("--duration takes 1 value or MIN MAX")
    return SamplePlan(grid_points=args.grid, random_goals=args.random,
                      goal_lower=tuple(args.goal_lower) if args.goal_lower else None,
                      goal_upper=tuple(args.goal_upper) if args.goal_upper else None,
                      duration_min=d[0], duration_max=d[-1],
                      start_lower=tuple(args.start_lower) if args.start_lower else None,
                      start_upper=tuple(args.start_upper) if args.start_upper else None,
                      seed=args.seed)


def _arm(args: argparse.Namespace):
    from flexarm_planner.physics.arm import default_arm, load_arm

    return load_arm(args.arm) if args.arm else default_arm()


def _err(msg: str) -> None:
    print(f"flexarm train: error: {msg}", file=sys.stderr, flush=True)


def _database(args: argparse.Namespace, command: str) -> int:
    from flexarm_planner.trainer.database import build_database

    summary = build_database(args.db, _arm(args), _plan(args), _pso_settings(args),
                             workers=args.workers, scheduler=args.scheduler, limit=args.limit,
                             progress=not args.no_progress, command=command)
    for line in summary.lines():
        print(line, flush=True)
    if summary.failed:
        _err(f"{summary.failed} sample(s) failed (see above); rerun to retry them")
        return 1
    return 0


def _fit(args: argparse.Namespace, command: str) -> int:
    from flexarm_planner.trainer.fit import fit_database

    report = args.report
    if report is None:
        m = Path(args.model)
        report = m.with_name((m.name[:-4] if m.name.endswith(".npz") else m.name) + "_training.md")
    elif report.lower() == "none":
        report = None
    settings = FitSettings(
        hidden=args.hidden, epochs=args.epochs, batch_size=args.batch_size,
        learning_rate=args.learning_rate, weight_decay=args.weight_decay,
        validation_fraction=args.validation, seed=args.fit_seed, max_seconds=args.max_seconds,
        log_every=args.log_every, threads=args.threads or None,
        finetune_steps=args.finetune_steps, finetune_batch=args.finetune_batch,
        finetune_learning_rate=args.finetune_learning_rate,
        finetune_workers=args.finetune_workers, mirror=not args.no_mirror,
        exemplars=not args.no_exemplars)
    fs = fit_database(args.db, args.model, arm=_arm(args) if args.arm else None,
                      settings=settings, command=command, report=report, extra_dbs=args.extra_db)
    for line in fs.lines():
        print(line, flush=True)
    if report is not None:
        print(f"training report: {report}", flush=True)
    return 0


def _exemplars_for(args: argparse.Namespace, arm):
    """The exemplar database's samples (with their mirror images) when it was built for
    ``arm``, else None (said on stdout: a database of another arm cannot serve)."""
    from flexarm_planner.trainer.database import load_database
    from flexarm_planner.trainer.train import mirror_augment

    if str(args.exemplars).lower() == "none":
        return None
    db = load_database(args.exemplars)
    meta = db.get("meta") or {}
    built_for = meta.get("arm_fingerprint") if isinstance(meta, dict) else None
    if db["goals"].shape[-2] != arm.n or (built_for and built_for != arm.fingerprint()):
        print(f"exemplars: {args.exemplars} was built for another arm; training without "
              "exemplars (build a database for this arm with `flexarm train database --arm`)",
              flush=True)
        return None
    # with their mirror images (exact by the arm's symmetry, as the network is)
    st, gl, du, via = mirror_augment(arm, db["starts"], db["goals"], db["durations"],
                                     db["via_points"])
    return {"start": st[..., 0], "goal": gl[..., 0], "duration": du, "via_points": via}


def _general_stage(args, arm, settings, model_path, init, exemplars, max_seconds, *, command,
                   label):
    """One run of train_general with a progress bar; (model or None when stopped, info)."""
    from flexarm_planner.trainer.amortized import train_general

    bar = None
    if not args.no_progress:
        from tqdm import tqdm  # the progress bar only

        bar = tqdm(total=settings.steps, unit="step", file=sys.stderr, desc=label)

    def progress(step: int, figures: dict) -> None:
        if bar is not None:
            bar.n = step
            bar.set_postfix({k: f"{v:.3f}" for k, v in figures.items()}, refresh=False)
            bar.refresh()
        elif "val_cost" in figures:
            print(f"{label} step {step}: " + ", ".join(f"{k} {v:.4f}" for k, v in figures.items()),
                  flush=True)

    try:
        return train_general(arm, model_path, settings, resume=not args.restart,
                             max_seconds=max_seconds, exemplars=exemplars, progress=progress,
                             command=command, init=init,
                             checkpoint=args.checkpoint if args.stages == 1 else None)
    finally:
        if bar is not None:
            bar.close()


def _general(args: argparse.Namespace, command: str) -> int:
    import time

    import torch

    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.trainer.amortized import AmortizedSettings, write_general_outputs

    overrides = {"steps": args.steps, "batch_size": args.batch_size,
                 "learning_rate": args.learning_rate, "hidden": args.hidden, "loss": args.loss,
                 "objective_steps": args.objective_steps,
                 "paper_slice_fraction": args.paper_slice, "seed": args.seed,
                 "coupled_weight": args.coupled_weight, "linear_step": args.linear_step,
                 "heads": args.heads, "head_epsilon": args.head_epsilon,
                 "head_spread": args.head_spread}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.stages is None:
        args.stages = 1 if args.init else 2
    if args.stages == 2 and args.init:
        raise ValueError("--init starts one stage: give it with --stages 1 (the recipe's second "
                         "stage starts from its own first)")
    if args.threads:
        torch.set_num_threads(args.threads)
    arm = _arm(args)
    exemplars = _exemplars_for(args, arm)
    budget = None if args.max_minutes is None else 60.0 * args.max_minutes
    t0 = time.monotonic()

    def left():
        return None if budget is None else max(0.0, budget - (time.monotonic() - t0))

    def stopped(info, settings) -> int:
        print(f"stopped at step {info['stopped_at']} of {settings.steps} (checkpoint "
              f"{info['checkpoint']}); rerun the same command to resume", flush=True)
        return 0

    if args.stages == 1:
        settings = AmortizedSettings(**overrides)
        model, info = _general_stage(args, arm, settings, args.model, args.init, exemplars,
                                     left(), command=command, label="train general")
        if model is None:
            return stopped(info, settings)
        for line in write_general_outputs(args.model, model, info):
            print(line, flush=True)
        return 0
    out = Path(args.model)
    stage1_path = out.with_name((out.name[:-4] if out.name.endswith(".npz") else out.name)
                                + "_stage1.npz")
    first = AmortizedSettings(**{"steps": RECIPE_STAGE1_STEPS, "heads": 1, **overrides})
    second = dataclasses.replace(first, heads=args.stage2_heads, steps=args.stage2_steps,
                                 learning_rate=args.stage2_learning_rate)
    print(f"recipe for arm {arm.fingerprint()} ({arm.n} joints): stage 1, {first.heads} head, "
          f"{first.steps} steps -> {stage1_path}; stage 2, {second.heads} heads, "
          f"{second.steps} steps at learning rate {second.learning_rate:g} -> {out}", flush=True)
    if stage1_path.is_file() and not args.restart:
        BpnnModel.load(stage1_path, arm)  # a stage 1 of another arm is refused, not reused
        print(f"stage 1: {stage1_path} is there (trained for this arm): going on with stage 2",
              flush=True)
    else:
        model, info = _general_stage(args, arm, first, stage1_path, None, exemplars, left(),
                                     command=command, label="stage 1/2")
        if model is None:
            return stopped(info, first)
        for line in write_general_outputs(stage1_path, model, info):
            print(line, flush=True)
    if left() == 0.0:
        print("the time budget is spent after stage 1: rerun the same command for stage 2",
              flush=True)
        return 0
    model, info = _general_stage(args, arm, second, out, str(stage1_path), exemplars, left(),
                                 command=command, label="stage 2/2")
    if model is None:
        return stopped(info, second)
    for line in write_general_outputs(out, model, info):
        print(line, flush=True)
    print(f"wall time of this run {time.monotonic() - t0:.0f} s", flush=True)
    return 0


def training_seed_refusal(seed: int) -> str | None:
    """Why ``seed`` may not seed a training run (None: it may): out of [0, 2^32) (numpy would
    fold it onto another stream), or an evaluation seed, a development or the final set's, whose
    requests must stay out of training (docs/evaluation.md)."""
    from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEEDS, FINAL_SEED

    if not 0 <= seed < 2 ** 32:
        return f"--seed must be in [0, 2^32), got {seed}"
    if seed == FINAL_SEED:
        return (f"--seed {seed} is the final evaluation set's seed (FINAL_SEED): a trainer may "
                "not draw from it; choose another seed")
    if seed in DEVELOPMENT_SEEDS:
        return (f"--seed {seed} is a development set's seed (DEVELOPMENT_SEEDS "
                f"{', '.join(map(str, DEVELOPMENT_SEEDS))}): its requests must stay out of "
                "training; choose another seed")
    return None


def run(args: argparse.Namespace) -> int:
    from flexarm_planner.physics.arm import ArmParameterError
    from flexarm_planner.planning.bpnn import ModelFileError
    from flexarm_planner.trainer.database import DatabaseError, export_npz

    action = getattr(args, "action", None)
    if action is None:
        _err("choose an action: database, fit, all, export or general (flexarm train --help)")
        return 2
    command = getattr(args, "command_line", None) or command_line()
    seed = getattr(args, "seed", None)
    if seed is not None:
        why = training_seed_refusal(seed)
        if why:
            _err(why)
            return 2
    try:
        if action == "database":
            return _database(args, command)
        if action == "fit":
            return _fit(args, command)
        if action == "all":
            rc = _database(args, command)
            return rc if rc else _fit(args, command)
        if action == "general":
            return _general(args, command)
        if action == "export":
            count = export_npz(args.db, args.out)
            print(f"exported {count} samples from {args.db} to {args.out}", flush=True)
            return 0
    except (DatabaseError, ModelFileError, ArmParameterError) as exc:
        _err(str(exc))
        return 1
    except ValueError as exc:
        _err(str(exc))
        return 2
    _err(f"unknown action {action!r}")
    return 2
