"""Online refinement ablation (issue 13): bpnn plans with 0-3 Gauss-Newton steps (their
damping, what they minimise: planner.REFINE_MODELS, the blended steps and the linearised
model's step), on general development requests;
prints mean suppression under the paper model (1 ms) and the coupled model (RK4 at 0.5 ms), the
requests worse than QC on the coupled model, and the plan time (median, p99) in process.

    PYTHONPATH=. .venv/bin/python benchmarks/refinement_ablation.py [--requests 40] [--seed 2020]
        [--variants 3:0.1:paper,5:0.01,5:0.01:nocheck,2:0.1:linearized:b2:h0.01,pso]
        (STEPS:DAMPING[:MODEL][:bB][:hH][:noguard][:nocheck]: STEPS paper-model steps at
        Levenberg-Marquardt damping DAMPING (planner.LINEARIZED_REFINE_DAMPING when blended
        steps follow, else planner.REFINE_DAMPING), then, with MODEL linearized (the default),
        B blended steps (default planner.BLENDED_STEPS) at exact steps of at most H s (default
        planner.LINEAR_STEP); noguard: paper without the coupled guard; nocheck: linearized
        without the coupled check; pso: the default PSO, for reference)
        [--model FILE]   (another general model for the bpnn variants; default: the shipped one)
        [--plot FILE]    (mean suppression under both models against the median plan time, one
                         point per variant; with the pso variant in the run, its level and 95 %
                         of it, the issue's share target, as lines)

Pinned to one core with one thread (benchmarks/_common.py), as bench_planner.py.  Development
set only (never the final seed: docs/evaluation.md).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _common import cpu_name, single_core  # noqa: E402  (benchmarks/ is sys.path[0])

PINNED = single_core()

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import flexarm_planner.planning.refinement as refinement  # noqa: E402  (its dampings are set)
from flexarm_planner.evaluation.protocol import check_seed, general_requests  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.planning.settings import BLENDED_STEPS, LINEAR_STEP, REFINE_MODEL  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=40)
    ap.add_argument("--seed", type=int, default=2020)
    ap.add_argument("--variants", default="0:0.1:b0,3:0.1:paper,5:0.01:nocheck,5:0.01",
                    help="comma-separated STEPS:DAMPING[:MODEL][:bB][:hH][:noguard][:nocheck], "
                         "MODEL one of planner.REFINE_MODELS (default planner.REFINE_MODEL), B "
                         "blended steps, H the linearised model's step (s); noguard: without "
                         "the planner's coupled guard (paper); nocheck: without its coupled "
                         "check (linearized)")
    ap.add_argument("--model", default=None, metavar="FILE",
                    help="model file of the bpnn variants (default: the shipped model)")
    ap.add_argument("--plot", default=None, metavar="FILE",
                    help="suppression against the median plan time, one point per variant")
    args = ap.parse_args()
    check_seed(args.seed, "development")
    model_file = args.model or default_model_path()
    print(f"model: {model_file}")
    arm = default_arm()
    starts, goals, durations = general_requests(arm, args.requests, args.seed)

    def J(traj, coupled):
        c = traj.coefficients[None]
        if coupled:
            return coupled_objective_batch(arm, traj.knot_times, c, dt=5e-4)[0]
        return objective_batch(arm, traj.knot_times, c, dt=1e-3)[0]

    qcs = [qc_trajectory(rest_state(s), rest_state(g), d) for s, g, d in
           zip(starts, goals, durations)]
    jq = [(J(q, False), J(q, True)) for q in qcs]
    print(f"general development requests: {args.requests}, seed {args.seed} stream 2; CPU "
          f"{cpu_name()}, pinned: {PINNED}")
    print(f"{'steps':>5} {'damping':>8} {'model':>30} {'paper':>7} {'coupled':>8} "
          f"{'worse (coupled)':>15} {'median':>8} {'p99':>8}")
    def run(p, method):
        """Mean suppressions, coupled losses and plan times of ``p`` on every request."""
        sp, sc, ts = [], [], []
        for i, ((s, g, d), (a, b)) in enumerate(zip(zip(starts, goals, durations), jq)):
            t = time.perf_counter()
            r = p.plan(s, g, d, method, seed=i)
            ts.append(time.perf_counter() - t)
            sp.append(1 - J(r.trajectory, False) / a)
            sc.append(1 - J(r.trajectory, True) / b)
        means = float(np.mean(sp)), float(np.mean(sc))
        return (f"{100 * means[0]:6.1f}% {100 * means[1]:7.1f}% "
                f"{sum(x < 0 for x in sc):15d}"), np.asarray(ts), means

    points = []  # (label, median plan time s, mean paper suppression, mean coupled suppression)
    reference = None  # PSO's means, when the pso variant is in the run

    default_damping = refinement.REFINE_DAMPING, refinement.LINEARIZED_REFINE_DAMPING
    for item in args.variants.split(","):
        if item == "pso":  # the reference: the default PSO on the same requests
            figures, ts, reference = run(Planner(arm, model=default_model_path()), "pso")
            print(f"{'pso':>5} {'-':>8} {'-':>30} {figures} {np.median(ts):6.2f} s "
                  f"{np.percentile(ts, 99):6.2f} s", flush=True)
            continue
        steps, damping, *rest = item.split(":")
        guard = "noguard" not in rest
        check = "nocheck" not in rest
        blended = next((int(r[1:]) for r in rest if r.startswith("b")),
                       BLENDED_STEPS)
        linear_step = next((float(r[1:]) for r in rest if r.startswith("h")),
                           LINEAR_STEP)
        rest = [r for r in rest if r not in ("noguard", "nocheck") and r[0] not in "bh"]
        model = rest[0] if rest else REFINE_MODEL
        # (the planner reads the damping of its mode's paper steps at each step)
        refinement.REFINE_DAMPING = refinement.LINEARIZED_REFINE_DAMPING = float(damping)
        # each refinement's own knobs only (PlannerSettings refuses the other one's)
        own = (dict(coupled_guard=guard) if model == "paper" else
               dict(coupled_check=check, blended_steps=blended))
        p = Planner(arm, model=model_file, refine=int(steps), refine_model=model,
                    linear_step=linear_step, **own)
        # the label from what the planner derived (blended steps only under linearized, the
        # guard only under paper)
        if p.blended_steps:
            model += f" +{p.blended_steps}@{1e3 * linear_step:g}ms"
        if p.refine_model == "paper" and not p.coupled_guard:
            model += " noguard"
        if p.refine_model == "linearized" and not p.coupled_check:
            model += " nocheck"
        p.plan(starts[0], goals[0], durations[0], "bpnn")
        figures, ts, means = run(p, "bpnn")
        print(f"{steps:>5} {float(damping):>8g} {model:>30} {figures} "
              f"{1e3 * np.median(ts):6.2f}ms {1e3 * np.percentile(ts, 99):6.2f}ms", flush=True)
        if not (p.refine or p.blended_steps):  # (no step, so no coupled check either)
            label = "the network's first round only"
        elif p.refine_model == "linearized":
            label = (f"{steps} paper + {p.blended_steps} blended steps"
                     + ("" if p.coupled_check else ", no check"))
        else:
            label = f"{steps} paper steps ({model})"
        points.append((label, float(np.median(ts)), *means))
    refinement.REFINE_DAMPING, refinement.LINEARIZED_REFINE_DAMPING = default_damping
    if reference is not None:
        print("share of PSO's mean suppression (paper / coupled): " + ", ".join(
            f"{label}: {100 * a / reference[0]:.1f} / {100 * b / reference[1]:.1f} %"
            for label, _, a, b in points))
    if args.plot and points:
        plot_trade(points, reference, args)
    return 0


def plot_trade(points: list, reference: tuple[float, float] | None, args) -> None:
    """The variants' mean suppression under both models against their median plan time (log
    axis), the issue's time target, and PSO's level with 95 % of it when it was measured."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    t = np.array([p[1] for p in points]) * 1e3
    for col, (name, marker) in enumerate((("paper model", "o"), ("coupled model", "s")), 2):
        y = 100 * np.array([p[col] for p in points])
        ax.semilogx(t, y, marker, color=f"C{col - 2}", label=f"bpnn variant, {name}")
        if reference is not None:
            ax.axhline(100 * reference[col - 2], color=f"C{col - 2}", lw=0.8,
                       label=f"PSO, {name}")
            ax.axhline(95 * reference[col - 2], color=f"C{col - 2}", lw=0.8, ls="--",
                       label=f"95 % of PSO, {name}")
    # numbers at the points, their variants in a box: the labels of close points would overlap
    for k, (_, ms, a, b) in enumerate(points, 1):
        for y in (a, b):
            ax.annotate(str(k), (ms * 1e3, 100 * y), fontsize=8, xytext=(5, -3),
                        textcoords="offset points")
    ax.text(0.02, 0.02, "\n".join(f"{k}: {p[0]}" for k, p in enumerate(points, 1)),
            transform=ax.transAxes, fontsize=7, va="bottom",
            bbox=dict(boxstyle="round", fc="white", alpha=0.8))
    ax.axvline(1.0, color="k", lw=0.8, ls=":", label="median target, 1 ms")
    ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xticks([1, 2, 3, 5, 10, 20])
    ax.set_xlabel("median bpnn plan time, ms (one pinned core)")
    ax.set_ylabel("mean J suppression vs QC, %")
    ax.set_title(f"{args.requests} general development requests (seed {args.seed})")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=110)
    plt.close(fig)
    print(f"plot: {args.plot}")


if __name__ == "__main__":
    sys.exit(main())
