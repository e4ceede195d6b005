"""How the BPNN's validation MSE target (issue 5: <= 5e-4) scales with the database: prints a
table, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/mse_learning_curve.py [--db models/pso_database.npz]
        [--extra-db MORE.sqlite ...]

The targets are the fit's (AD / motion_scale, min-max to [-1, 1]; database plus mirror
images).  A fixed 10 % of the samples is held out, drawn by mirror group as the fit's split; an exact interpolant (scipy
``RBFInterpolator``, linear kernel, on the goal angles) is fitted to nested subsets of the
rest.  It passes through every training sample, so its validation error measures how much
the targets vary between neighbouring goals, a floor no smooth regressor fitted to the same
samples can be expected to beat by much.  The log-log slope extrapolates the samples the
5e-4 target would need.  A second database for more points on the curve (600 random goals,
same PSO settings; about 20 min on 2 cores):

    flexarm train database --grid 0 --random 600 --seed 1 --db /tmp/extra600.sqlite
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics.arm import ArmParameters  # noqa: E402
from flexarm_planner.planning.bpnn import MinMax  # noqa: E402
from flexarm_planner.trainer.train import (mirror_augment, mirror_groups,  # noqa: E402
                                           validation_split)
from flexarm_planner.planning.qc import motion_scale  # noqa: E402
from flexarm_planner.planning.qc import x0_via_points  # noqa: E402
from flexarm_planner.trainer.database import load_database  # noqa: E402

TARGET = 5e-4


def _load(path: str) -> dict:
    """starts, goals, durations, via_points and meta of an SQLite database or its .npz export."""
    if path.endswith(".npz"):
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in ("starts", "goals", "durations", "via_points")}
            data["meta"] = json.loads(str(z["meta"]))["meta"]
        return data
    return load_database(path)


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=str(root / "models" / "pso_database.npz"))
    ap.add_argument("--extra-db", action="append", default=[], metavar="PATH")
    args = ap.parse_args()
    dbs = [_load(p) for p in [args.db, *args.extra_db]]
    for p, d in zip(args.extra_db, dbs[1:]):
        if d["meta"]["pso_hash"] != dbs[0]["meta"]["pso_hash"]:
            print(f"{p} was built with other PSO settings than {args.db}")
            return 1
    arm = ArmParameters.from_dict(dbs[0]["meta"]["arm"])
    s, g, T, v = mirror_augment(arm, *(np.concatenate([d[k] for d in dbs])
                                       for k in ("starts", "goals", "durations", "via_points")))
    S = len(g)
    targets = np.stack([((v[i] - x0_via_points(s[i], g[i], T[i], v.shape[1]))
                         / motion_scale(s[i], g[i], T[i], v.shape[1])).ravel() for i in range(S)])
    Y = MinMax.fit(targets).forward(targets)
    X = g[:, :, 0]
    # held out by mirror group, as the fit draws its split (a mirror twin is never on the
    # other side); the rest in a seeded order for the nested subsets
    val, pool = validation_split(S, 0.1, 0, mirror_groups(s, g, T))
    pool = np.random.default_rng(0).permutation(pool)
    from scipy.interpolate import RBFInterpolator

    sizes = [n for n in (125, 250, 500, 1000, 2000, 4000) if n < len(pool)] + [len(pool)]
    print(f"{S} samples (database(s) plus mirror images), {len(val)} held out")
    print(f"{'training samples':>16s}  {'validation MSE':>14s}")
    rows = []
    for n in sizes:
        f = RBFInterpolator(X[pool[:n]], Y[pool[:n]], kernel="linear")
        mse = float(np.mean((f(X[val]) - Y[val]) ** 2))
        rows.append((n, mse))
        print(f"{n:16d}  {mse:14.3e}")
    n, mse = np.asarray(rows).T
    slope = np.polyfit(np.log(n), np.log(mse), 1)[0]
    print(f"log-log slope {slope:.2f}: the {TARGET:g} target at that rate needs about "
          f"{n[-1] * (TARGET / mse[-1]) ** (1 / slope):.2g} training samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
