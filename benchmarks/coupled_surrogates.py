"""Which cheap model of the vibration tracks the coupled model (issue 13: the bpnn plans are
refined on the paper's model and lose on the coupled simulator)?  Prints, over general
development requests, for QC and the shipped planner's bpnn plan of each: J of each model
against the coupled model's (RK4 at 0.2 ms), the mean suppression each model predicts, and
how well its per-request suppression correlates with the coupled model's.

    PYTHONPATH=. .venv/bin/python benchmarks/coupled_surrogates.py [--requests 12] [--seed 2020]

Models: ``paper`` (the planner's: the fast stepper at 1 ms), ``rk4@4ms`` (the coupled model at
the PSO polish's 4 ms step), and the linearisations of physics/linearized.py (``mass``: full
mass matrix; ``full``: with G_theta, G_omega), RK4 at 0.2 ms.  Development sets only (never the
final seed: docs/evaluation.md).  About 15 s per request.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.evaluation.protocol import check_seed, general_requests  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402
from flexarm_planner.physics.linearized import linearized_objective  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402

MODELS = ("coupled", "paper", "rk4@4ms", "mass", "full")


def objectives(arm, tr) -> list[float]:
    """J of ``tr`` under each of MODELS, in order."""
    c = tr.coefficients[None]
    return [coupled_objective_batch(arm, tr.knot_times, c, 2e-4)[0],
            objective_batch(arm, tr.knot_times, c, 1e-3)[0],
            coupled_objective_batch(arm, tr.knot_times, c, 4e-3)[0],
            linearized_objective(arm, tr, "mass", 2e-4),
            linearized_objective(arm, tr, "full", 2e-4)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=12)
    ap.add_argument("--seed", type=int, default=2020)
    args = ap.parse_args()
    check_seed(args.seed, "development")
    arm = default_arm()
    starts, goals, durations = general_requests(arm, args.requests, args.seed)
    planner = Planner(arm, model=default_model_path())
    t0 = time.perf_counter()
    rows = []
    print(f"general development requests: {args.requests}, seed {args.seed} stream 2")
    print("suppression of the bpnn plan against QC under " + " / ".join(MODELS))
    for s, g, d in zip(starts, goals, durations):
        qc = qc_trajectory(rest_state(s), rest_state(g), d)
        plan = planner.plan(s, g, d, "bpnn").trajectory
        row = np.array([objectives(arm, qc), objectives(arm, plan)])  # (2, models)
        rows.append(row)
        supp = 1 - row[1] / row[0]
        print(f"  T {d:4.2f} s, largest move {np.max(np.abs(g - s)):4.2f} rad: "
              + " / ".join(f"{100 * x:+6.1f} %" for x in supp), flush=True)
    R = np.array(rows)  # (requests, QC|plan, models)
    supp = 1 - R[:, 1] / R[:, 0]
    print(f"\n{'model':>8} {'|J/J_c - 1| median':>19} {'p90':>7} {'max':>7} "
          f"{'mean suppression':>17} {'corr with coupled':>18}")
    for m, name in enumerate(MODELS):
        err = np.abs(R[:, :, m] / R[:, :, 0] - 1).ravel()
        corr = np.corrcoef(supp[:, m], supp[:, 0])[0, 1]
        print(f"{name:>8} {np.median(err):19.3f} {np.percentile(err, 90):7.3f} {err.max():7.3f} "
              f"{100 * supp[:, m].mean():16.1f}% {corr:18.3f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
