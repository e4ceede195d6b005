"""The options ``flexarm train``'s actions share: the database, arm, sample plan, PSO and fit
options (:func:`add_db`, :func:`add_arm`, :func:`add_database_options`, :func:`add_fit_options`),
their defaults (:data:`DEFAULT_DB`, :data:`DEFAULT_MODEL`, ...), the PSO options' table
(:data:`PSO_OPTIONS`) and the arm they name (:func:`arm_from_args`).  The ``general`` action's
options are :mod:`.train_general`'s.
"""
from __future__ import annotations

import argparse

from flexarm_planner.trainer.settings import FitSettings

__all__ = ["DEFAULT_DB", "DEFAULT_FIT_DB", "DEFAULT_MODEL", "DEFAULT_REPORT", "PSO_OPTIONS",
           "add_db", "add_arm", "add_database_options", "add_fit_options", "arm_from_args"]

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.

DEFAULT_DB = "models/pso_database.sqlite"
#: what ``fit`` reads by default: the committed export of the shipped database
DEFAULT_FIT_DB = "models/pso_database.npz"
DEFAULT_MODEL = "models/default.npz"
DEFAULT_REPORT = "models/default_training.md"

# PSO options: (option name, PsoSettings field, type, help).  Defaults come from PsoSettings.
PSO_OPTIONS = [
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


def add_db(p: argparse.ArgumentParser, default: str = DEFAULT_DB) -> None:
    p.add_argument("--db", default=default, metavar="PATH",
                   help=f"PSO database: SQLite, or for fit also its .npz export "
                        f"(default: {default})")


def add_arm(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", metavar="YAML", default=None,
                   help="arm parameters file (default: the paper's arm, = config/arm.yaml)")


def add_database_options(p: argparse.ArgumentParser) -> None:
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
    for name, typ, help_ in PSO_OPTIONS:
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


def add_fit_options(p: argparse.ArgumentParser) -> None:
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


def arm_from_args(args: argparse.Namespace):
    """The arm of ``--arm`` (the paper's arm without it)."""
    from flexarm_planner.physics.arm import default_arm, load_arm

    return load_arm(args.arm) if args.arm else default_arm()
