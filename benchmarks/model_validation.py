"""How a general model's own plans (the network alone, no refinement) score on the trainer's
validation requests (issue 13): mean J/J_qc under the paper model and under the coupled model
linearised about the plan, plain and clipped at 1 (the planner answers QC when a plan is
worse), and the blended training cost; to compare a model with the one it was trained from.

    PYTHONPATH=. .venv/bin/python benchmarks/model_validation.py [MODEL ...]
        [--coupled-weight 0.4] [--linear-step 0.01]

The validation requests are the trainer's (AmortizedSettings.validation_size of the seed's
own stream, :func:`~flexarm_planner.trainer.amortized.train_general`), so the figures match
the ``val_*`` figures a training prints at the same settings.  Development figures only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics import differentiable as dm  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.planning.bpnn import BpnnModel  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_planner.trainer import amortized as am  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", help="general model files (default: the shipped one)")
    ap.add_argument("--coupled-weight", type=float, default=0.4)
    ap.add_argument("--linear-step", type=float, default=1e-2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    arm = default_arm()
    tarm = dm.TorchArm.from_arm(arm)
    settings = am.AmortizedSettings(coupled_weight=args.coupled_weight,
                                    linear_step=args.linear_step)
    validation = am.sample_requests(arm, am.validation_stream(settings.seed),
                                    settings.validation_size, settings, tarm)
    norm = am.input_normalisation(arm, settings)
    print(f"{settings.validation_size} validation requests (seed {settings.seed}, am.validation_stream); "
          f"blend {1 - args.coupled_weight:g} paper + {args.coupled_weight:g} linearised")
    print(f"{'model':>40} {'paper':>7} {'clipped':>8} {'linear':>7} {'clipped':>8} {'cost':>8}")
    for path in args.models or [str(default_model_path())]:
        model = BpnnModel.load(path, arm)
        net = am.GeneralNetwork(arm.n, settings.n_via, model.W1.shape[1], settings.phase_features,
                                model.heads)
        am.load_weights(net, model, settings, path)
        with torch.no_grad():
            cost, parts = am.plan_cost(net, arm, tarm, norm, validation, settings)
        r, lin = parts["ratio"], parts["linear_ratio"]
        print(f"{path[-40:]:>40} {r.mean():7.4f} {np.minimum(r, 1).mean():8.4f} "
              f"{lin.mean():7.4f} {np.minimum(lin, 1).mean():8.4f} {float(cost.mean()):8.4f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
