"""Which cheap model of the vibration tracks the coupled model (issue 13: the bpnn plans are
refined on the paper's model and lose on the coupled simulator)?  Prints, over general
development requests, for QC and the shipped planner's bpnn plan of each: J of each model
against the coupled model's (RK4 at 0.2 ms), the mean suppression each model predicts, and
how well its per-request suppression correlates with the coupled model's.

    PYTHONPATH=. .venv/bin/python benchmarks/coupled_surrogates.py [--requests 12] [--seed 2020]
        [--selection 40]

With ``--selection N`` also part 2, an experiment on N requests: the refinement's iterates
(the planner with 0, 1, 2 Gauss-Newton steps) and QC, one chosen per request by each policy:
``gn2`` / ``gn3`` (today's answer: the last step), ``oracle`` (least blended cost 0.6 J/J_qc
paper + 0.4 J/J_qc coupled among the iterates no worse than QC under both; the coupled J at
0.2 ms, an upper bound of any selection), ``linear`` (the same with the full linearisation at
1 ms for the coupled J), ``linear guard`` (the last iterate no worse than QC under the full
linearisation); mean suppression under the paper model (1 ms) and the coupled one (0.2 ms), and
how many answers are worse than QC on the coupled model.

With ``--optimise N`` also part 3, an experiment on N requests: from the shipped planner's bpnn
plan, L-BFGS-B (forward-difference gradients, ``--iterations`` iterations; variables the
correction divided by the motion scale; joint limits as a penalty 1e4 x excursion^2) on the
paper model's J/J_qc alone and on the blended cost 0.6 paper + 0.4 full linearisation (1 ms),
against the default PSO's plan of the same request: mean suppression under the paper model and
the coupled model (0.2 ms), and how many results break the motor limits.  What optimising the
surrogate would be worth, before building it into the planner.

Models: ``paper`` (the planner's: the fast stepper at 1 ms), ``rk4@4ms`` (the coupled model at
the PSO polish's 4 ms step), the linearisations of physics/reference.py (``mass``: full
mass matrix; ``full``: with G_theta, G_omega), RK4 at 0.2 ms, and ``full`` as the planner
computes it (``ex@10ms``, ``ex@5ms``: linear_objective_kernel, exact steps with the matrices
frozen per step, at most 10 or 5 ms; the last column is the error against ``full``).
Development sets only (never the final seed: docs/evaluation.md).  About 15 s per request.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.evaluation.protocol import check_seed, general_requests  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402
from flexarm_planner.physics.kernels import linear_objective_kernel  # noqa: E402
from flexarm_planner.physics.limits import limit_ratio  # noqa: E402
from flexarm_planner.physics.reference import linearized_objective  # noqa: E402
from flexarm_planner.physics.trajectory import limit_violation, rest_state  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch  # noqa: E402
from flexarm_planner.planning.planner import Planner, linear_per_segment  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory, via_point_trajectory  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402

MODELS = ("coupled", "paper", "rk4@4ms", "mass", "full", "ex@10ms", "ex@5ms")
#: the compiled linearisation the planner's linearised refinement uses, at these longest
#: exact steps, s (planner.LINEAR_STEP)
EXACT_STEPS = (1e-2, 5e-3)


def objectives(arm, tr) -> list[float]:
    """J of ``tr`` under each of MODELS, in order."""
    c = tr.coefficients[None]
    return [coupled_objective_batch(arm, tr.knot_times, c, 2e-4)[0],
            objective_batch(arm, tr.knot_times, c, 1e-3)[0],
            coupled_objective_batch(arm, tr.knot_times, c, 4e-3)[0],
            linearized_objective(arm, tr, "mass", 2e-4),
            linearized_objective(arm, tr, "full", 2e-4)] + [
                exact_linear(arm, tr, dt) for dt in EXACT_STEPS]


def exact_linear(arm, tr, dt: float) -> float:
    """J of the full linearisation by linear_objective_kernel (frozen matrices per step,
    exact steps), a whole number of steps of at most ``dt`` s per segment."""
    K = len(tr.knot_times) - 1
    steps = K * linear_per_segment(tr.duration, K, dt)
    J = np.empty(1)
    linear_objective_kernel(tr.knot_times, tr.coefficients[None], tr.duration / steps, steps,
                            arm.arrays(), J)
    return float(J[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=12)
    ap.add_argument("--seed", type=int, default=2020)
    ap.add_argument("--selection", type=int, default=0, metavar="N",
                    help="also part 2 on N requests (0: skip)")
    ap.add_argument("--optimise", type=int, default=0, metavar="N",
                    help="also part 3 on N requests (0: skip)")
    ap.add_argument("--iterations", type=int, default=15, help="L-BFGS-B iterations of part 3")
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
          f"{'mean suppression':>17} {'corr with coupled':>18} {'|J/J_full - 1| max':>19}")
    for m, name in enumerate(MODELS):
        err = np.abs(R[:, :, m] / R[:, :, 0] - 1).ravel()
        corr = np.corrcoef(supp[:, m], supp[:, 0])[0, 1]
        full = np.abs(R[:, :, m] / R[:, :, MODELS.index("full")] - 1).max()
        print(f"{name:>8} {np.median(err):19.3f} {np.percentile(err, 90):7.3f} {err.max():7.3f} "
              f"{100 * supp[:, m].mean():16.1f}% {corr:18.3f} {full:19.4f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    if args.selection:
        selection(arm, args.selection, args.seed)
    if args.optimise:
        optimise(arm, args.optimise, args.seed, args.iterations)
    return 0


def optimise(arm, count: int, seed: int, iterations: int, paper_weight: float = 0.6) -> None:
    """Part 3 (module docstring): optimising the paper model against the blended surrogate."""
    starts, goals, durations = general_requests(arm, count, seed)
    planner = Planner(arm, model=default_model_path())
    rows = {k: [] for k in ("bpnn (shipped)", "+ L-BFGS-B, paper", "+ L-BFGS-B, blend", "pso")}
    t0 = time.perf_counter()
    for r, (s, g, d) in enumerate(zip(starts, goals, durations)):
        s3, g3 = rest_state(s), rest_state(g)
        qc = qc_trajectory(s3, g3, d)
        Pq = objective_batch(arm, qc.knot_times, qc.coefficients[None], 1e-3)[0]
        Cq = coupled_objective_batch(arm, qc.knot_times, qc.coefficients[None], 2e-4)[0]
        Lq = linearized_objective(arm, qc, "full", 1e-3)
        req = planner.request(s, g, d, "bpnn")
        x0, scale = np.asarray(req.x0), np.asarray(req.scale)
        shipped = planner.plan(s, g, d, "bpnn").trajectory
        via = shipped.via_points if len(shipped.via_points) else x0  # QC answered: from X0
        start_x = ((via - x0) / scale).ravel()

        def trajectory(x):
            return via_point_trajectory(s3, g3, x0 + x.reshape(x0.shape) * scale, d)

        def cost(x, blend):
            tr = trajectory(x)
            c = tr.coefficients[None]
            f = objective_batch(arm, tr.knot_times, c, 1e-3)[0] / Pq
            if blend:
                f = paper_weight * f + (1 - paper_weight) * linearized_objective(
                    arm, tr, "full", 1e-3) / Lq
            return f + 1e4 * limit_violation(arm, tr.coefficients, d)[()] ** 2

        def measure(tr):
            c = tr.coefficients[None]
            return (1 - objective_batch(arm, tr.knot_times, c, 1e-3)[0] / Pq,
                    1 - coupled_objective_batch(arm, tr.knot_times, c, 2e-4)[0] / Cq,
                    bool(limit_ratio(arm, tr.knot_times, c)[0] > 1.0))

        rows["bpnn (shipped)"].append(measure(shipped))
        for name, blend in (("+ L-BFGS-B, paper", False), ("+ L-BFGS-B, blend", True)):
            res = minimize(cost, start_x, args=(blend,), method="L-BFGS-B",
                           options=dict(maxiter=iterations, eps=1e-4))
            rows[name].append(measure(trajectory(res.x)))
        rows["pso"].append(measure(planner.plan(s, g, d, "pso", seed=r).trajectory))
        print(f"  request {r + 1}/{count} ({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"\n3. optimising from the bpnn plan, {count} requests (seed {seed} stream 2), "
          f"{iterations} L-BFGS-B iterations")
    print(f"{'plan':>18} {'paper':>7} {'coupled':>8} {'beyond the motor limits':>24}")
    for name, v in rows.items():
        v = np.array(v, dtype=float)
        print(f"{name:>18} {100 * v[:, 0].mean():6.1f}% {100 * v[:, 1].mean():7.1f}% "
              f"{int(v[:, 2].sum()):24d}")


def selection(arm, count: int, seed: int, paper_weight: float = 0.6) -> None:
    """Part 2 (module docstring): choosing among the refinement's iterates."""
    starts, goals, durations = general_requests(arm, count, seed)
    # the paper model's iterates gn0..gn3 (no blended step, no guard: what is chosen among)
    planners = [Planner(arm, model=default_model_path(), refine=k, refine_model="paper",
                        coupled_guard=False) for k in (0, 1, 2, 3)]
    picked = {k: [] for k in ("gn2", "gn3", "oracle", "linear", "linear guard")}
    for s, g, d in zip(starts, goals, durations):
        trs = [qc_trajectory(rest_state(s), rest_state(g), d)]
        trs += [p.plan(s, g, d, "bpnn").trajectory for p in planners]  # QC, gn0..gn3
        P = np.array([objective_batch(arm, t.knot_times, t.coefficients[None], 1e-3)[0]
                      for t in trs])
        C = np.array([coupled_objective_batch(arm, t.knot_times, t.coefficients[None], 2e-4)[0]
                      for t in trs])
        L = np.array([linearized_objective(arm, t, "full", 1e-3) for t in trs])

        def blend(Jc):
            ok = [i for i in (1, 2, 3) if Jc[i] <= Jc[0] and P[i] <= P[0]]
            if not ok:
                return 0
            return ok[int(np.argmin([paper_weight * P[i] / P[0]
                                     + (1 - paper_weight) * Jc[i] / Jc[0] for i in ok]))]

        guard = next((i for i in (3, 2, 1) if L[i] <= L[0]), 0)
        for name, i in (("gn2", 3), ("gn3", 4), ("oracle", blend(C)), ("linear", blend(L)),
                        ("linear guard", guard)):
            picked[name].append((1 - P[i] / P[0], 1 - C[i] / C[0]))
    print(f"\n2. choosing among the refinement's iterates, {count} requests (seed {seed} stream 2)")
    print(f"{'policy':>13} {'paper':>7} {'coupled':>8} {'worse than QC (coupled)':>24}")
    for name, v in picked.items():
        v = np.array(v)
        print(f"{name:>13} {100 * v[:, 0].mean():6.1f}% {100 * v[:, 1].mean():7.1f}% "
              f"{int(np.sum(v[:, 1] < 0)):24d}")


if __name__ == "__main__":
    sys.exit(main())
