"""Fastest calm move benchmark (issue 15): prints a table and the mean time saved, asserts nothing.

    .venv/bin/python benchmarks/bench_calm.py [--requests 12] [--tolerance 0.1] [--model both]
                                              [--seed 1515] [--pso 20 15 15]

Requests: ``--requests`` goals drawn uniformly in the joint-limit box by
``numpy.random.default_rng(--seed)``, from rest at zero to rest at the goal, on the default
(paper) arm.  For each:

* ``T_min``: the shortest duration at which the quintic keeps the motor limits (the bound of
  every plan, :func:`~flexarm_planner.physics.limits.shortest_feasible_duration`);
* ``T_qc``: the **baseline**, the shortest QC duration whose residual (the same measure:
  :func:`~flexarm_planner.planning.calm.residual_amplitude`, model ``--model``, 3 s window)
  meets the tolerance, by a dense scan from T_min in steps of 5 ms (QC is cheap; the scan
  also finds dips that a coarse search would miss, so the baseline is not flattered);
* ``T_qc*``: the same found by the calm search itself with method qc (grid ratio 1.1,
  bisection to 10 ms), for comparison with the dense scan;
* ``T_calm``: the fastest calm move's chosen duration with method pso, a modest PSO
  (``--pso`` particles, iterations, polish; default 20 x 15 + 15, not the node's 99 x 80 +
  100, so that the run takes a few minutes on a shared 2-core machine) and the same seed per
  request; its predicted residual and the residual of its plan on the coupled model simulated
  at 0.1 ms (the simulator's step) over the same window.

Saved = 1 - T_calm / T_qc; the target is a mean of at least 25 %.  One thread, one pinned
core; the search times are wall-clock on a loaded machine (indicative only).
"""
from __future__ import annotations

from _common import cpu_name, single_core  # noqa: E402  (benchmarks/ is sys.path[0])

PINNED = single_core()

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402
from flexarm_planner.physics.limits import shortest_feasible_duration  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.planning.calm import (CalmSettings, fastest_calm_move,  # noqa: E402
                                           predicted_residual, residual_amplitude)
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402

SCAN_STEP = 5e-3


def dense_qc(arm, goal, tol, settings, T_min):
    """Shortest QC duration on the grid T_min + k * SCAN_STEP meeting ``tol``; its residual."""
    z = rest_state(np.zeros(arm.n))
    g = rest_state(goal)
    T = T_min
    while T <= settings.max_duration:
        r = predicted_residual(*residual_amplitude(arm, qc_trajectory(z, g, T), settings))
        if r <= tol:
            return T, r
        T = round(T + SCAN_STEP, 9)
    return math.nan, math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=12)
    ap.add_argument("--tolerance", type=float, default=0.1, help="m")
    ap.add_argument("--model", default="both", choices=("paper", "both"))
    ap.add_argument("--seed", type=int, default=1515)
    ap.add_argument("--pso", type=int, nargs=3, default=(20, 15, 15),
                    metavar=("PARTICLES", "ITERATIONS", "POLISH"))
    args = ap.parse_args()

    arm = default_arm()
    settings = CalmSettings(model=args.model)
    pso = PsoSettings(particles=args.pso[0], iterations=args.pso[1], polish_iterations=args.pso[2])
    planner = Planner(arm, pso=pso)
    planner.warm_up(["qc", "pso"])
    rng = np.random.default_rng(args.seed)
    goals = rng.uniform(arm.lower, arm.upper, size=(args.requests, arm.n))
    print(f"fastest calm move vs the shortest calm quintic: {args.requests} goals (seed "
          f"{args.seed}) from rest at 0, tolerance {args.tolerance:g} m, residual model "
          f"{args.model}, window {settings.window:g} s; pso {pso.particles} x {pso.iterations} "
          f"+ {pso.polish_iterations} polish; {cpu_name()}, pinned: {PINNED}")
    print(f"{'goal [rad]':>24} {'T_min':>6} {'T_qc':>6} {'T_qc*':>6} {'T_calm':>6} "
          f"{'saved':>6} {'res_calm':>8} {'sim/tol':>7} {'evals':>5} {'search':>7}")
    saved, sim_ratio, t_search, qc_gap = [], [], [], []
    for i, goal in enumerate(goals):
        z = np.zeros(arm.n)
        T_min = shortest_feasible_duration(arm, rest_state(z), rest_state(goal))
        T_qc, _ = dense_qc(arm, goal, args.tolerance, settings, T_min)
        qc = fastest_calm_move(planner, z, goal, "qc", args.tolerance, settings=settings)
        t = time.perf_counter()
        calm = fastest_calm_move(planner, z, goal, "pso", args.tolerance, seed=i + 1,
                                 settings=settings)
        t_search.append(time.perf_counter() - t)
        g = "[" + " ".join(f"{x:+.2f}" for x in goal) + "]"
        if not (calm.met and math.isfinite(T_qc)):
            print(f"{g:>24} {T_min:6.3f} {T_qc:6.3f} {qc.duration:6.3f}  {calm.status.value}")
            continue
        sim = simulate(arm, calm.plan.trajectory, 1e-4, t_after=settings.window).metrics()[
            "residual_amplitude"]
        s = 1.0 - calm.duration / T_qc
        saved.append(s)
        sim_ratio.append(sim / args.tolerance)
        qc_gap.append(qc.duration / T_qc - 1.0)
        print(f"{g:>24} {T_min:6.3f} {T_qc:6.3f} {qc.duration:6.3f} {calm.duration:6.3f} "
              f"{100 * s:5.1f}% {calm.residual:8.4f} {sim / args.tolerance:7.3f} "
              f"{len(calm.durations):5d} {t_search[-1]:6.1f}s")
    saved = np.array(saved)
    print(f"requests answered by both: {len(saved)} of {args.requests}")
    if len(saved):
        print(f"time saved by the calm move (pso) against the shortest calm quintic: mean "
              f"{100 * saved.mean():.1f} % (median {100 * np.median(saved):.1f} %, min "
              f"{100 * saved.min():.1f} %, max {100 * saved.max():.1f} %); target >= 25 %")
        print(f"coupled simulation (0.1 ms) of the calm plans: residual / tolerance max "
              f"{max(sim_ratio):.4f}, mean {np.mean(sim_ratio):.4f}")
        print(f"the calm search with qc against the dense QC scan: duration longer by mean "
              f"{100 * np.mean(qc_gap):.1f} %, max {100 * max(qc_gap):.1f} % (dips the grid "
              f"misses)")
        print(f"calm search (pso) wall time per request: mean {np.mean(t_search):.1f} s, max "
              f"{max(t_search):.1f} s")


if __name__ == "__main__":
    main()
