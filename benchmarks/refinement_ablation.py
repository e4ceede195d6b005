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

Development set only (never the final seed: docs/evaluation.md).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import flexarm_planner.planning.planner as planner_module  # noqa: E402
from flexarm_planner.evaluation.protocol import check_seed, general_requests  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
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
    print(f"general development requests: {args.requests}, seed {args.seed} stream 2")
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
        return (f"{100 * np.mean(sp):6.1f}% {100 * np.mean(sc):7.1f}% "
                f"{sum(x < 0 for x in sc):15d}"), np.asarray(ts)

    default_damping = planner_module.REFINE_DAMPING, planner_module.LINEARIZED_REFINE_DAMPING
    for item in args.variants.split(","):
        if item == "pso":  # the reference: the default PSO on the same requests
            figures, ts = run(Planner(arm, model=default_model_path()), "pso")
            print(f"{'pso':>5} {'-':>8} {'-':>30} {figures} {np.median(ts):6.2f} s "
                  f"{np.percentile(ts, 99):6.2f} s", flush=True)
            continue
        steps, damping, *rest = item.split(":")
        guard = "noguard" not in rest
        check = "nocheck" not in rest
        blended = next((int(r[1:]) for r in rest if r.startswith("b")),
                       planner_module.BLENDED_STEPS)
        linear_step = next((float(r[1:]) for r in rest if r.startswith("h")),
                           planner_module.LINEAR_STEP)
        rest = [r for r in rest if r not in ("noguard", "nocheck") and r[0] not in "bh"]
        model = rest[0] if rest else planner_module.REFINE_MODEL
        # (the planner reads the damping of its mode's paper steps at each step)
        planner_module.REFINE_DAMPING = planner_module.LINEARIZED_REFINE_DAMPING = float(damping)
        p = Planner(arm, model=model_file, refine=int(steps), refine_model=model,
                    coupled_guard=guard, blended_steps=blended, linear_step=linear_step,
                    coupled_check=check)
        # the label from what the planner derived (blended steps only under linearized, the
        # guard only under paper)
        if p.blended_steps:
            model += f" +{p.blended_steps}@{1e3 * linear_step:g}ms"
        if p.refine_model == "paper" and not p.coupled_guard:
            model += " noguard"
        if p.refine_model == "linearized" and not p.coupled_check:
            model += " nocheck"
        p.plan(starts[0], goals[0], durations[0], "bpnn")
        figures, ts = run(p, "bpnn")
        print(f"{steps:>5} {float(damping):>8g} {model:>30} {figures} "
              f"{1e3 * np.median(ts):6.2f}ms {1e3 * np.percentile(ts, 99):6.2f}ms", flush=True)
    planner_module.REFINE_DAMPING, planner_module.LINEARIZED_REFINE_DAMPING = default_damping
    return 0


if __name__ == "__main__":
    sys.exit(main())
