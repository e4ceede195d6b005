"""``flexarm train``: the offline trainer (PSO database, BPNN fit, export).

    flexarm train database --db models/pso_database.sqlite [--workers N | --scheduler ADDR]
    flexarm train fit      --db models/pso_database.npz --model models/default.npz
    flexarm train all      (database, then fit)
    flexarm train export   --db models/pso_database.sqlite --out pso_database.npz
    flexarm train general  --model models/default.npz   (the shipped general model)

``python -m flexarm_planner.trainer ...`` is the same command.  Heavy imports
(numba, torch, dask, matplotlib) happen inside :func:`run`.  See docs/training.md.

The options shared by the actions are :mod:`.train_options`', the ``general`` action (its
options and the two-stage recipe) :mod:`.train_general`'s.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from flexarm_planner.cli.train_general import add_general_options, run_general
from flexarm_planner.cli.train_options import (DEFAULT_DB, DEFAULT_FIT_DB, DEFAULT_MODEL,
                                               DEFAULT_REPORT, PSO_OPTIONS, add_arm,
                                               add_database_options, add_db, add_fit_options,
                                               arm_from_args)
from flexarm_planner.trainer.settings import FitSettings

__all__ = ["DEFAULT_DB", "DEFAULT_FIT_DB", "DEFAULT_MODEL", "DEFAULT_REPORT", "add_arguments",
           "command_line", "training_seed_refusal", "run"]

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    p = sub.add_parser("database", help="run the PSO searches into the database (resumable)",
                       description="Run one PSO search per sample of the plan and store each "
                                   "finished sample in the SQLite database. Killing it at any "
                                   "moment and rerunning the same command resumes.")
    add_db(p)
    add_arm(p)
    add_database_options(p)
    p = sub.add_parser("fit", help="train the BPNN on a database and write the model",
                       description="Train the BPNN on a PSO database (SQLite or its .npz "
                                   "export; default the committed export of the shipped "
                                   "database); write the model file, the loss curve (CSV, PNG) "
                                   "and a training report.")
    add_db(p, DEFAULT_FIT_DB)
    add_arm(p)
    add_fit_options(p)
    p = sub.add_parser("all", help="database, then fit",
                       description="Build (or resume) the PSO database, then fit the model.")
    add_db(p)
    add_arm(p)
    add_database_options(p)
    add_fit_options(p)
    p = sub.add_parser("export", help="export a database to .npz",
                       description="Write every stored sample as arrays into a .npz file.")
    add_db(p)
    p.add_argument("--out", required=True, metavar="X.npz", help="output .npz file")
    p = sub.add_parser("general", help="train the general model on the objective (shipped model)",
                       description="Train the general network (rest-to-rest requests anywhere "
                                   "in the joint limits, durations 0.5-2.5 s) on the J of its "
                                   "own plans over fresh random requests (docs/training.md). "
                                   "Checkpoints every 100 steps; killing it and rerunning the "
                                   "same command resumes.")
    add_general_options(p)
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
    for name, _t, _h in PSO_OPTIONS:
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


def _err(msg: str) -> None:
    print(f"flexarm train: error: {msg}", file=sys.stderr, flush=True)


def _database(args: argparse.Namespace, command: str) -> int:
    from flexarm_planner.trainer.database import build_database

    summary = build_database(args.db, arm_from_args(args), _plan(args), _pso_settings(args),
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
    fs = fit_database(args.db, args.model, arm=arm_from_args(args) if args.arm else None,
                      settings=settings, command=command, report=report, extra_dbs=args.extra_db)
    for line in fs.lines():
        print(line, flush=True)
    if report is not None:
        print(f"training report: {report}", flush=True)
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
            return run_general(args, command)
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
