"""Where a ``bpnn`` plan's time goes (issue 13's time target): the default planner plans
general development requests on one pinned core, each compiled kernel's calls timed, and the
script prints per plan the calls, milliseconds and share of the plan time of every kernel
(what each is for in the plan: the ``ROLE`` table below) and of the Python around them.

    PYTHONPATH=. .venv/bin/python benchmarks/plan_profile.py [--requests 200] [--seed 2020]
        [--repeats 1]

The kernels' own time is measured around each call of
:class:`flexarm_planner.physics.precompiled.OnlineKernel` (the ahead-of-time copies when the
extension is loaded, as the header says), so the Python share includes the timer's own cost
(about 0.3 us per call).  Development set only (never the final seed: docs/evaluation.md).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import cpu_name, single_core  # noqa: E402

PINNED = single_core()

import numpy as np  # noqa: E402

from flexarm_planner.evaluation.protocol import (DEVELOPMENT_SEED, check_seed,  # noqa: E402
                                                  general_requests)
from flexarm_planner.physics import precompiled  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402

#: What each kernel does in a default ``bpnn`` plan (docs/planning.md).
ROLE = {
    "score_kernel": "J of candidates (paper model at the scoring step) + joint limits",
    "motion_peaks_kernel": "motor-limit check of candidates",
    "gauss_newton_kernel": "paper-model refinement steps",
    "blended_gauss_newton_kernel": "blended refinement steps (linearised coupled model)",
    "linear_objective_kernel": "linearised coupled J of QC and of blended candidates",
    "coupled_objective_kernel": "the coupled check (RK4 at 2 ms, 1 ms in doubt)",
    "x0_kernel": "X0 (the quintic's via-points)",
    "nearest_rows_kernel": "nearest database exemplars",
    "quintic_kernel": "quintic coefficients",
    "rigid_batch_kernel": "inverse dynamics (the request's QC motor-limit check)",
    "sample_kernel": "trajectory samples (the request's QC joint-limit check)",
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--seed", type=int, default=DEVELOPMENT_SEED)
    ap.add_argument("--repeats", type=int, default=1, help="timed passes over the requests")
    args = ap.parse_args()
    check_seed(args.seed, "development")
    arm = default_arm()
    starts, goals, durations = general_requests(arm, args.requests, args.seed)
    planner = Planner(arm, default_model_path())
    planner.warm_up(("bpnn",))
    for i, (s, g, d) in enumerate(zip(starts, goals, durations)):  # every kernel loaded once
        planner.plan(s, g, d, "bpnn", seed=i)

    spent: dict[str, float] = {}
    calls: dict[str, int] = {}
    untimed = precompiled.OnlineKernel.__call__

    def timed(kernel, *a, **kw):
        t = time.perf_counter()
        try:
            return untimed(kernel, *a, **kw)
        finally:
            spent[kernel.name] = spent.get(kernel.name, 0.0) + time.perf_counter() - t
            calls[kernel.name] = calls.get(kernel.name, 0) + 1

    plan_times = []
    precompiled.OnlineKernel.__call__ = timed
    try:
        for _ in range(args.repeats):
            for i, (s, g, d) in enumerate(zip(starts, goals, durations)):
                t = time.perf_counter()
                planner.plan(s, g, d, "bpnn", seed=i)
                plan_times.append(time.perf_counter() - t)
    finally:
        precompiled.OnlineKernel.__call__ = untimed
    plans = len(plan_times)
    total = float(np.sum(plan_times))
    print(f"bpnn plan profile: {args.requests} general development requests (seed {args.seed} "
          f"stream 2) x {args.repeats}, default planner; CPU {cpu_name()}, pinned: {PINNED}; "
          f"kernels: {precompiled.summary()}")
    print(f"plan time: median {1e3 * np.median(plan_times):.2f} ms, p99 "
          f"{1e3 * np.percentile(plan_times, 99):.2f} ms, mean {1e3 * total / plans:.2f} ms")
    print(f"  {'part':<28} {'calls/plan':>10} {'ms/plan':>8} {'share':>6}  role")
    for name in sorted(spent, key=spent.get, reverse=True):
        print(f"  {name:<28} {calls[name] / plans:>10.2f} {1e3 * spent[name] / plans:>8.3f} "
              f"{spent[name] / total:>6.1%}  {ROLE.get(name, '')}")
    rest = total - sum(spent.values())
    print(f"  {'Python around the kernels':<28} {'':>10} {1e3 * rest / plans:>8.3f} "
          f"{rest / total:>6.1%}  validation, network, selection, trajectory")
    return 0


if __name__ == "__main__":
    sys.exit(main())
