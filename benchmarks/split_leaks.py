"""How many validation requests of the fit have their mirror image in the training split,
with the split drawn per sample (before issue 17) and by mirror group (now).

    .venv/bin/python benchmarks/split_leaks.py [--db models/pso_database.npz] [--seed 0]

Same augmentation and split as `flexarm train fit` (database plus mirror images, fraction 0.1).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics.arm import ArmParameters  # noqa: E402
from flexarm_planner.trainer.train import (mirror_augment, mirror_groups,  # noqa: E402
                                           validation_split)
from flexarm_planner.trainer.database import load_database  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default="models/pso_database.npz")
    ap.add_argument("--seed", type=int, default=0, help="the fit's --fit-seed (default 0)")
    ap.add_argument("--validation", type=float, default=0.1)
    args = ap.parse_args()
    data = load_database(args.db)
    arm = ArmParameters.from_dict(data["meta"]["arm"])
    s, g, d, _v = mirror_augment(arm, data["starts"], data["goals"], data["durations"],
                                 data["via_points"])
    groups = mirror_groups(s, g, d)
    print(f"{len(g)} requests ({data['index'].size} in the database), {groups.max() + 1} mirror "
          "groups")
    for label, grp in (("per sample", None), ("by mirror group", groups)):
        val, train = validation_split(len(g), args.validation, args.seed, grp)
        twins = np.isin(groups[val], groups[train])
        print(f"split {label}: {val.size} validation requests, {int(twins.sum())} of them have "
              "their mirror image (or a repeat) in the training split")
    return 0


if __name__ == "__main__":
    sys.exit(main())
