"""Which candidates the online ``bpnn`` plan should score: prints a table, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/exemplar_ablation.py [--seed 7] [--goals 100]
        [--model models/default.npz]

For each held-out goal (``evaluation_goals``; never use the report's seed 2020 to decide) the
same candidates the planner builds are scored in one batch: the network's correction at
scale 1, 0.75 and 0.5 and the corrections of the k nearest database exemplars
(``BpnnModel.exemplar_via_points``).  Each row keeps the best feasible candidate of its set
that is below QC (as ``Planner.plan`` does) and reports the mean suppression of J vs QC
under the paper's model and the coupled model, both at 4 ms (the planner's scoring step;
``flexarm evaluate`` re-measures at 1 ms and 0.1 ms).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.planning.bpnn import BpnnModel  # noqa: E402
from flexarm_planner.evaluation.protocol import evaluation_goals  # noqa: E402
from flexarm_planner.planning.request import validate_request  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_planner.physics.trajectory import limit_violation  # noqa: E402
from flexarm_planner.planning.qc import via_point_coefficients  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402

NET = [1, 2, 3]  # candidate indices: 0 is X0 (QC), 1-3 the network x 1, 0.75, 0.5, 4.. exemplars
ROWS = {
    "network x 1, 0.75, 0.5 (exemplars=0)": NET,
    "+ nearest exemplar": NET + [4],
    "+ 2 nearest (the default)": NET + [4, 5],
    "+ 3 nearest": NET + [4, 5, 6],
    "+ 4 nearest": NET + [4, 5, 6, 7],
    "3 nearest exemplars alone": [4, 5, 6],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7, help="seed of the goals (default 7)")
    ap.add_argument("--goals", type=int, default=100, help="number of goals (default 100)")
    ap.add_argument("--model", default=str(default_model_path()), help="BPNN model file")
    args = ap.parse_args()
    arm = default_arm()
    model = BpnnModel.load(args.model, arm)
    if model.n_exemplars < 4:
        print(f"{args.model} holds {model.n_exemplars} exemplars; this needs at least 4")
        return 1
    result = {name: [] for name in ROWS}
    for g in evaluation_goals(arm, args.goals, args.seed):
        req = validate_request(arm, np.zeros(arm.n), g, 1.0, "bpnn", n_via=model.n_via)
        start, goal, T, x0 = req.start, req.goal, req.duration, req.x0
        via = model.predict_via_points(req.features, x0, req.scale)
        cands = np.concatenate([x0[None], [x0 + f * (via - x0) for f in (1.0, 0.75, 0.5)],
                                model.nearest_via_points(req.features, x0, req.scale, 4)])
        times, coeffs = via_point_coefficients(start, goal, cands, T)
        Jp = objective_batch(arm, times, coeffs, 4e-3)
        Jc = coupled_objective_batch(arm, times, coeffs, 4e-3)
        ok = np.concatenate([[True], limit_violation(arm, coeffs[1:], T) == 0.0])
        score = np.where(ok, Jp, np.inf)
        for name, idx in ROWS.items():
            idx = [0] + idx  # QC is always a candidate (the planner's fallback)
            best = idx[int(np.argmin(score[idx]))]
            result[name].append((1 - Jp[best] / Jp[0], 1 - Jc[best] / Jc[0]))
    print(f"model {args.model}, {args.goals} goals of seed {args.seed}; mean suppression of J "
          f"vs QC, both models at 4 ms")
    print(f"{'candidates':40s} {'paper':>8s} {'coupled':>8s}")
    for name, rows in result.items():
        r = 100 * np.asarray(rows)
        print(f"{name:40s} {r[:, 0].mean():7.1f}% {r[:, 1].mean():7.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
