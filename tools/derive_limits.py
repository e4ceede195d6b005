#!/usr/bin/env python3
"""Derive the paper arm's default motor limits from the shipped PSO database.

The paper gives no velocity, acceleration or torque limits.  The defaults in
``config/arm.yaml`` and ``ArmParameters`` are chosen so that every motion the paper plans
(1 s, from rest at 0 to a goal at rest) keeps them with margin, whether it is planned by PSO
(the 643 via-point plans of models/pso_database.npz, which the shipped network learned) or is
its quintic (QC) baseline:

    limit_i = round_up_2_significant_digits(MARGIN * max over the 2 x 643 plans of peak_i)

with the peaks of |theta'|, |theta''| and of the rigid inverse-dynamics torque
|tau| = |M(theta) theta'' + c(theta, theta')| (paper eq. 15-27) on a dense sample
(``--samples`` per quintic segment; the sampling error against 1024 samples per segment is
printed too).  The script prints the peaks, where they occur, the chosen limits and the
headroom of the database plans under them.

    .venv/bin/python tools/derive_limits.py [--database models/pso_database.npz] [--margin 1.25]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexarm_planner.physics.arm import MOTION_LIMIT_FIELDS, default_arm  # noqa: E402
from flexarm_planner.physics.limits import LIMIT_SAMPLES, QUANTITIES, UNITS, motion_peaks  # noqa: E402
from flexarm_planner.physics.trajectory import quintic_coefficients  # noqa: E402
from flexarm_planner.planning.qc import via_point_coefficients  # noqa: E402


def round_up(x: float, digits: int = 2) -> float:
    """x rounded up to ``digits`` significant digits."""
    if x <= 0:
        return 0.0
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10.0**e - 1e-9) * 10.0**e


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", default=str(ROOT / "models" / "pso_database.npz"))
    ap.add_argument("--margin", type=float, default=1.25)
    ap.add_argument("--samples", type=int, default=LIMIT_SAMPLES, help="samples per quintic segment")
    args = ap.parse_args(argv)

    # the peaks do not depend on the limits: measure them on the paper arm without any
    arm = dataclasses.replace(default_arm(), **{f: (math.inf,) * 3 for f in MOTION_LIMIT_FIELDS})
    db = np.load(args.database, allow_pickle=False)
    starts, goals, durations = db["starts"], db["goals"], db["durations"]
    via = db["via_points"]
    print(f"database {args.database}: {len(durations)} plans, durations "
          f"{durations.min():g}..{durations.max():g} s, start positions "
          f"{np.abs(starts[..., 0]).max():g} rad max, boundary rates "
          f"{np.abs(np.concatenate([starts[..., 1:], goals[..., 1:]])).max():g}")
    if not np.all(durations == durations[0]):
        raise SystemExit("expected one duration for the whole database")
    T = float(durations[0])
    times, c_pso = via_point_coefficients(starts[:, None], goals[:, None], via, T)
    qc_times = np.array([0.0, T])
    c_qc = quintic_coefficients(qc_times, np.stack([starts, goals], axis=1))

    peaks = {}
    for name, kt, c in (("pso", times, c_pso), ("qc", qc_times, c_qc)):
        p, _ = motion_peaks(arm, kt, c, args.samples)
        fine, _ = motion_peaks(arm, kt, c, 1024)
        err = np.max((fine - p) / np.maximum(fine, 1e-12))
        peaks[name] = p
        print(f"\n{name.upper()} plans: peak over the database per joint "
              f"({args.samples} samples per segment; largest shortfall against 1024 samples: "
              f"{100 * err:.3f} %)")
        for q, (quantity, unit) in enumerate(zip(QUANTITIES, UNITS)):
            worst = p[:, q, :].max(axis=0)
            where = p[:, q, :].argmax(axis=0)
            goal_txt = ", ".join(f"plan {w} goal {np.round(goals[w, :, 0], 3).tolist()}"
                                 for w in where)
            print(f"  {quantity:12s} [{', '.join(f'{v:9.4g}' for v in worst)}] {unit:7s} "
                  f"(median [{', '.join(f'{v:.3g}' for v in np.median(p[:, q, :], axis=0))}]; "
                  f"at {goal_txt})")

    both = np.maximum(peaks["pso"].max(axis=0), peaks["qc"].max(axis=0))       # (3, n)
    limits = np.vectorize(round_up)(args.margin * both)
    print(f"\nchosen limits = round up to 2 significant digits ({args.margin:g} x the larger "
          "of the PSO and QC peaks):")
    for q, (field, unit) in enumerate(zip(MOTION_LIMIT_FIELDS, UNITS)):
        print(f"  {field:20s}: [{', '.join(f'{v:g}' for v in limits[q])}]  # {unit}")
    for name in ("pso", "qc"):
        ratio = np.max(peaks[name] / limits, axis=(-2, -1))
        print(f"{name.upper()} plans under these limits: largest peak/limit {ratio.max():.3f} "
              f"(median {np.median(ratio):.3f}), {int(np.sum(ratio > 1))} violate")
    # the shortest 1 s-plan duration scale: how much faster a database QC could go
    r_qc = peaks["qc"] / limits
    t_min = np.maximum(np.max(r_qc[:, 0], axis=-1) * T, np.sqrt(np.max(r_qc[:, 1:], axis=(1, 2))) * T)
    t_min = t_min[t_min > 0]  # the move to the start itself takes no time
    print(f"shortest feasible QC duration of the database moves: {t_min.min():.3f}..{t_min.max():.3f} s "
          f"(median {np.median(t_min):.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
