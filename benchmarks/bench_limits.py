#!/usr/bin/env python3
"""Cost of the motor-limit checks (issue 15) in an online bpnn plan, measured in one run.

Prints, on 300 random goals (seed 0, from rest at 0, 1 s) with the shipped model: the median
time of the request's quintic check (`Planner._check_qc_limits`: quintic, dense check), of the
selection step's check of 5 candidates (`limit_ratio`), and of a whole bpnn plan, and the checks'
share of the plan.

    .venv/bin/python benchmarks/bench_limits.py
"""
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_name, single_core  # noqa: E402

PINNED = single_core()

import numpy as np  # noqa: E402

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.limits import limit_ratio  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402


def median_time(fn, items, repeats=3):
    best = []
    for _ in range(repeats):
        times = []
        for x in items:
            t = time.perf_counter()
            fn(x)
            times.append(time.perf_counter() - t)
        best.append(np.median(times))
    return float(min(best))


def main() -> int:
    print(f"CPU {cpu_name()}, pinned: {PINNED}")
    arm = default_arm()
    planner = Planner(arm, model=ROOT / "models" / "default.npz")
    goals = np.random.default_rng(0).uniform(-2.0, 2.0, (300, 3))
    reqs = [planner.request([0.0, 0.0, 0.0], g, 1.0, "bpnn") for g in goals]
    plans = [planner.plan_request(r) for r in reqs]  # also warms the compiled kernels
    via = [p for p in plans if len(p.trajectory.knot_times) == 5]  # not the QC answers
    coeffs = [np.stack([p.trajectory.coefficients] * 5) for p in via]
    times = via[0].trajectory.knot_times
    t_qc = median_time(planner._check_qc_limits, reqs)
    t_sel = median_time(lambda c: limit_ratio(arm, times, c), coeffs)
    t_plan = median_time(planner.plan_request, reqs)
    print(f"quintic check per request: {t_qc * 1e6:.1f} us")
    print(f"selection check of 5 candidates: {t_sel * 1e6:.1f} us")
    print(f"whole bpnn plan (checks included): {t_plan * 1e6:.1f} us")
    print(f"share of the checks in a bpnn plan: {100 * (t_qc + t_sel) / t_plan:.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
