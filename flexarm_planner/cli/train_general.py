"""``flexarm train general``: the general network's options and its two-stage recipe (the
shipped model's: a one-head stage, then an eight-head stage from it at a lower learning rate,
:data:`RECIPE_STAGE1_STEPS` ...), each stage a run of
:func:`~flexarm_planner.trainer.amortized.train_general` with a progress bar
(:func:`general_stage`), the exemplars from the PSO database (:func:`exemplars_for`).
See docs/training.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from flexarm_planner.cli.train_options import DEFAULT_FIT_DB, DEFAULT_MODEL, add_arm, arm_from_args

__all__ = ["RECIPE_STAGE1_STEPS", "RECIPE_STAGE2_STEPS", "RECIPE_STAGE2_HEADS",
           "RECIPE_STAGE2_LEARNING_RATE", "add_general_options", "exemplars_for",
           "general_stage", "run_general"]

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.

#: The recipe of the shipped model (models/default_training.md, general_one_head_training.md):
#: a one-head stage, then an eight-head stage from it at a lower learning rate.
RECIPE_STAGE1_STEPS = 2500
RECIPE_STAGE2_STEPS = 1500
RECIPE_STAGE2_HEADS = 8
RECIPE_STAGE2_LEARNING_RATE = 3e-4


def add_general_options(p: argparse.ArgumentParser) -> None:
    from_ = "AmortizedSettings"
    p.add_argument("--model", default=DEFAULT_MODEL, metavar="OUT",
                   help=f"model file to write (default: {DEFAULT_MODEL}); the checkpoint is "
                        "OUT.ckpt, the learning curve OUT_loss.csv / OUT_loss.png, the report "
                        "OUT_training.md")
    add_arm(p)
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
    g.add_argument("--family-fraction", type=float, default=None, metavar="FRACTION",
                   help="share of each batch from the request families besides the uniform "
                        "one: goals and starts at and near the joint limits, short, "
                        "single-joint, short and long moves (default: 0.5; 0: uniform only)")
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
    g.add_argument("--payload-upper", type=float, default=None, metavar="KG",
                   help="tip payloads of the training requests, kg besides the arm file's: "
                        "each request carries one drawn uniformly in [0, KG], the network reads "
                        "it as an input, and the model declares the payload range [0, KG], so "
                        "that bpnn plans payloads inside it with the network (default: 0, no "
                        "payload input, as the shipped model; 250 is the paper arm's last link "
                        "mass; --init models/default.npz starts the payload's weights at 0)")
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


def exemplars_for(args: argparse.Namespace, arm):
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


def general_stage(args, arm, settings, model_path, init, exemplars, max_seconds, *, command,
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


def run_general(args: argparse.Namespace, command: str) -> int:
    """``flexarm train general``: the recipe's two stages, or the one stage the options give."""
    import time

    import torch

    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.trainer.amortized import AmortizedSettings, write_general_outputs

    overrides = {"steps": args.steps, "batch_size": args.batch_size,
                 "learning_rate": args.learning_rate, "hidden": args.hidden, "loss": args.loss,
                 "objective_steps": args.objective_steps,
                 "paper_slice_fraction": args.paper_slice,
                 "family_fraction": args.family_fraction, "seed": args.seed,
                 "coupled_weight": args.coupled_weight, "linear_step": args.linear_step,
                 "heads": args.heads, "head_epsilon": args.head_epsilon,
                 "head_spread": args.head_spread, "payload_upper": args.payload_upper}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.stages is None:
        args.stages = 1 if args.init else 2
    if args.stages == 2 and args.init:
        raise ValueError("--init starts one stage: give it with --stages 1 (the recipe's second "
                         "stage starts from its own first)")
    if args.threads:
        torch.set_num_threads(args.threads)
    arm = arm_from_args(args)
    exemplars = exemplars_for(args, arm)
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
        model, info = general_stage(args, arm, settings, args.model, args.init, exemplars,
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
        model, info = general_stage(args, arm, first, stage1_path, None, exemplars, left(),
                                     command=command, label="stage 1/2")
        if model is None:
            return stopped(info, first)
        for line in write_general_outputs(stage1_path, model, info):
            print(line, flush=True)
    if left() == 0.0:
        print("the time budget is spent after stage 1: rerun the same command for stage 2",
              flush=True)
        return 0
    model, info = general_stage(args, arm, second, out, str(stage1_path), exemplars, left(),
                                 command=command, label="stage 2/2")
    if model is None:
        return stopped(info, second)
    for line in write_general_outputs(out, model, info):
        print(line, flush=True)
    print(f"wall time of this run {time.monotonic() - t0:.0f} s", flush=True)
    return 0
