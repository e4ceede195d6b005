"""Physics-core benchmark (issue 3, Performance): prints figures, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_physics.py [--quick]

Pinned to one core with one thread; compiled kernels are warmed up first.
  1. J of the paper's model (fast stepper, objective_batch) for 99 random via-point
     trajectories of 1 s at 1 ms: median and p90 (target: median <= 25 ms).
  2. One full PSO search, median of 5: the paper's plain PSO (99 particles x 80 iterations,
     no local polish; the issue expects about 2 s, the paper took 24480 s), and pso_search
     with the project's current defaults (which may add a polish stage), for information.
  3. Coupled simulation (RK4) of 1 s of motion at the simulator step 1e-4 s, as a
     real-time factor (target >= 20x).
  4. The coupled check's J (coupled_objective_batch, RK4 at 2 ms: what a bpnn plan's check
     runs for the plan and its quintic) of the same 99 trajectories, per trajectory (info).
"""
from __future__ import annotations

import os

# One thread everywhere, set before numpy/numba are imported.
from _common import cpu_name as _cpu_name, print_table, single_core  # noqa: E402  (benchmarks/ is sys.path[0])

PINNED = single_core()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


import numba  # noqa: E402

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings, pso_search  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory, via_point_coefficients, x0_via_points  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch, simulate  # noqa: E402
from flexarm_sim.simulator import CoupledSimulator  # noqa: E402

SIM_STEP = 1e-4




def _times(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    ap.add_argument("--accuracy", action="store_true",
                    help="also print the solver accuracy table of docs/physics.md")
    args = ap.parse_args()
    reps_batch, reps_pso, reps_sim = (5, 1, 3) if args.quick else (50, 5, 10)

    arm = default_arm()
    start, goal = rest_state([0.0, 0.0, 0.0]), rest_state([1.5, -1.0, 2.0])
    duration = 1.0
    rng = np.random.default_rng(0)
    x0 = x0_via_points(start, goal, duration)
    via = x0 + rng.normal(scale=[0.05, 0.2, 1.5], size=(99,) + x0.shape)
    times, coeffs = via_point_coefficients(start, goal, via, duration)
    qc = qc_trajectory(start, goal, duration)

    # Warm-up: compile (or load from cache) every kernel used below.
    objective_batch(arm, times, coeffs[:2], dt=1e-3)
    pso_search(arm, start, goal, duration, PsoSettings(particles=4, iterations=1), seed=0)
    CoupledSimulator(arm, dt=SIM_STEP).step(10)
    simulate(arm, qc, dt=SIM_STEP, record_every=10)
    coupled_objective_batch(arm, times, coeffs[:2], 2e-3)

    # 1. Batched objective.
    tb = _times(lambda: objective_batch(arm, times, coeffs, dt=1e-3), reps_batch)
    batch_med, batch_p90 = np.median(tb), np.percentile(tb, 90)

    # 2. Full PSO search: the paper's plain 99 x 80 swarm, and the current defaults.
    def pso_stats(settings):
        results = []

        def one_pso():
            results.append(pso_search(arm, start, goal, duration, settings, seed=len(results)))

        t = _times(one_pso, reps_pso)
        return (np.median(t), np.median([r.suppression for r in results]),
                int(np.median([r.evaluations for r in results])))

    fields = {f.name for f in dataclasses.fields(PsoSettings)}
    plain = PsoSettings(**({"polish_iterations": 0} if "polish_iterations" in fields else {}))
    pso_med, supp, evals = pso_stats(plain)
    pso_def_med, supp_def, evals_def = pso_stats(PsoSettings())

    # 3. Coupled simulation, 1 s of motion at the simulator step.
    def stateful():
        sim = CoupledSimulator(arm, dt=SIM_STEP)
        sim.set_trajectory(qc)
        sim.step(int(round(duration / SIM_STEP)))

    ts = _times(stateful, reps_sim)
    tr = _times(lambda: simulate(arm, qc, dt=SIM_STEP, record_every=10), reps_sim)
    rtf_step = duration / np.median(ts)
    rtf_rec = duration / np.median(tr)

    # 4. The coupled check's J.
    tc = _times(lambda: coupled_objective_batch(arm, times, coeffs, 2e-3), reps_sim)

    print("flexarm physics benchmark")
    print(f"  CPU: {_cpu_name()}; pinned: {PINNED}; NUMBA_NUM_THREADS="
          f"{os.environ['NUMBA_NUM_THREADS']}; python {sys.version.split()[0]}, "
          f"numpy {np.__version__}, numba {numba.__version__}")
    print(f"  repeats: objective_batch {reps_batch}, pso {reps_pso}, coupled {reps_sim}")
    print()
    rows = [
        ("objective_batch, 99 traj x 1 s @ 1 ms, median", f"{batch_med * 1e3:8.2f} ms",
         "<= 25 ms", batch_med <= 25e-3),
        ("objective_batch, 99 traj x 1 s @ 1 ms, p90", f"{batch_p90 * 1e3:8.2f} ms", "(info)", None),
        ("  per trajectory (median)", f"{batch_med / 99 * 1e6:8.1f} us", "(info)", None),
        (f"pso_search paper PSO (99 x 80, {evals} evals), median", f"{pso_med:8.2f} s",
         "~2 s (<= 2.5 s)", pso_med <= 2.5),
        ("  its suppression vs QC (median)", f"{supp * 100:8.1f} %", "(info)", None),
        (f"pso_search current defaults ({evals_def} evals), median", f"{pso_def_med:8.2f} s",
         "(info)", None),
        ("  its suppression vs QC (median)", f"{supp_def * 100:8.1f} %", "(info)", None),
        ("coupled RK4, 1 s motion @ 1e-4 s, CoupledSimulator.step",
         f"{rtf_step:8.1f} x RT", ">= 20x", rtf_step >= 20),
        ("coupled RK4, 1 s motion @ 1e-4 s, simulate (recorded 1 kHz)",
         f"{rtf_rec:8.1f} x RT", ">= 20x", rtf_rec >= 20),
        ("coupled check's J, 99 traj x 1 s @ 2 ms, per trajectory (median)",
         f"{np.median(tc) / 99 * 1e6:8.1f} us", "(info)", None),
    ]
    print_table(rows, target_width=16)
    if args.accuracy:
        accuracy(arm, start, goal, x0)
    return 0


def accuracy(arm, start, goal, x0) -> None:
    """Relative error of J of each solver against DOP853 (the figures in docs/physics.md)."""
    from flexarm_planner.planning.qc import via_point_trajectory
    from flexarm_planner.physics.reference import (exact_objective, reference_response,
                                                   simulate_reference, theorem2_response)
    from flexarm_planner.physics.vibration import paper_response

    rng = np.random.default_rng(7)  # the via-point case of test/test_vibration.py
    via = via_point_trajectory(start, goal, x0 + rng.normal(scale=[0.05, 0.15, 1.0],
                                                            size=x0.shape), 1.0)
    qc = qc_trajectory(start, goal, 1.0)
    print()
    print("  accuracy: relative error of J vs DOP853 (rtol 1e-11) of the same ODE")
    print(f"  {'case':<5} {'J reference':>12}  {'solver':<10} {'2 ms':>9} {'1 ms':>9} {'0.5 ms':>9}"
          f"  order")
    for name, traj in (("qc", qc), ("via", via)):
        J_ref = exact_objective(reference_response(arm, traj))
        for solver, label in ((paper_response, "fast"), (theorem2_response, "theorem2")):
            e = [abs(solver(arm, traj, dt=dt).J - J_ref) / J_ref for dt in (2e-3, 1e-3, 5e-4)]
            print(f"  {name:<5} {J_ref:12.2f}  {label:<10} {e[0]:9.2e} {e[1]:9.2e} {e[2]:9.2e}"
                  f"  {np.log2(e[0] / e[2]) / 2:5.2f}")
    rk4 = simulate(arm, qc, dt=SIM_STEP, record_every=10)
    ref = simulate_reference(arm, qc)
    print(f"  coupled qc: RK4 @ 1e-4 J = {rk4.J:.2f}, DOP853 J = {ref.J:.2f}, "
          f"relative difference {abs(rk4.J - ref.J) / ref.J:.1e}")


if __name__ == "__main__":
    sys.exit(main())
