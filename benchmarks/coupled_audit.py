"""Audit of the default planner's bpnn answers on the coupled arm (issue 13: "never worse than
QC on any request"): random requests of the whole domain, far more than a development set
holds, each answer judged against its quintic on the coupled model at a step far finer than the
planner's coupled check (RK4 at 0.5 ms), and the check's own steps (2 and 1 ms) beside it.

    PYTHONPATH=. .venv/bin/python benchmarks/coupled_audit.py [--requests 2000] [--workers 2]
        [--plot docs/coupled_audit.png] [--no-progress]

The requests are drawn by the trainer's own sampler (`trainer.amortized.sample_requests` with
the default `AmortizedSettings`: start and goal uniform in the joint limits, durations in
0.5-2.5 s, 20 % from rest at 0 in 1 s, no quintic beyond the motor limits), worker k of W
drawing requests/W of them from `default_rng([TRAINING_SEED, 5, k])`: a stream of the training
seed, disjoint from the development and final sets (docs/evaluation.md), so an audit decides
nothing about them.  `--requests 24000 --workers 2` is the audit of docs/planning.md ("The
check's blind spot").

Prints the mean suppression of J (coupled judge, and the planner's paper-model J), the answers
that ring more than QC on the coupled arm (by how much, which candidate, how long the move), and
for thresholds of the check's second look (`planner.COUPLED_CHECK_DOUBT`) how many of those a
check at 2 ms with a second look at 1 ms would let through and how many plans it would look at
again.  The plot: each answer's ratio J / J_qc at the check's 2 ms against the judge's.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import THREAD_VARS, cpu_name  # noqa: E402

for _var in THREAD_VARS:
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

from flexarm_planner.evaluation.protocol import TRAINING_SEED  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.planning import safeguards  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_planner.trainer.amortized import AmortizedSettings, sample_requests  # noqa: E402

#: The stream of the training seed the audit draws from (the trainer's batches use
#: default_rng(seed), its validation trainer.amortized.validation_stream(seed)).
STREAM = 5
#: The judge's RK4 step, s, and the check's steps beside it (its first run, its second look).
JUDGE_STEP = 5e-4
CHECK_STEPS = (safeguards.COUPLED_CHECK_STEP, safeguards.COUPLED_CHECK_STEP / 2)
#: The check's steps as the printed lines and the plot name them.
FIRST, SECOND = (f"{1e3 * h:g} ms" for h in CHECK_STEPS)
#: Second-look thresholds whose effect is tabulated.
BANDS = (0.8, 0.7, 0.6, 0.5, 0.4, 0.3)


def _ratios(arm, traj, qc, dt: float) -> float:
    """J / J_qc of the coupled model, RK4 at ``dt``."""
    J = coupled_objective_batch(arm, traj.knot_times, traj.coefficients[None], dt)[0]
    J_qc = coupled_objective_batch(arm, qc.knot_times, qc.coefficients[None], dt)[0]
    return float(J / J_qc)


def audit_part(args: tuple[int, int, bool]) -> dict[str, np.ndarray]:
    """Plan ``count`` requests of worker ``part`` and judge them: per request the ratios at the
    judge's and the check's steps (R, 3), the paper-model ratio, the candidate, the duration."""
    part, count, progress = args
    arm = default_arm()
    batch = sample_requests(arm, np.random.default_rng([TRAINING_SEED, STREAM, part]), count,
                            AmortizedSettings())
    planner = Planner(arm, default_model_path())
    rows, paper, cands, times = [], [], [], []
    bar = None
    if progress and part == 0:
        from tqdm import tqdm  # the bar only: not loaded for a quiet run
        bar = tqdm(total=count, desc="audit (worker 0)", unit="request")
    for i in range(count):
        start, goal, T = batch.start[i], batch.goal[i], float(batch.duration[i])
        t = time.perf_counter()
        res = planner.plan(start, goal, T, "bpnn", seed=i)
        times.append(time.perf_counter() - t)
        qc = qc_trajectory(rest_state(start), rest_state(goal), T)
        rows.append([_ratios(arm, res.trajectory, qc, dt) for dt in (JUDGE_STEP,) + CHECK_STEPS])
        paper.append(res.objective / res.objective_qc if res.objective_qc > 0 else 1.0)
        cands.append(str(res.candidate))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    return {"ratios": np.array(rows), "paper": np.array(paper), "candidate": np.array(cands),
            "duration": batch.duration.copy(), "plan_time": np.array(times)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2,
                    help="processes (each plans requests / workers of its own stream)")
    ap.add_argument("--plot", default=None, metavar="PNG", help=f"scatter of the check's {FIRST} "
                    "ratio against the judge's (default: none)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    if args.requests < 1 or args.workers < 1 or args.requests % args.workers:
        ap.error("--requests must be a positive multiple of --workers")
    per = args.requests // args.workers
    jobs = [(k, per, not args.no_progress) for k in range(args.workers)]
    t0 = time.perf_counter()
    if args.workers == 1:
        parts = [audit_part(jobs[0])]
    else:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            parts = pool.map(audit_part, jobs)
    wall = time.perf_counter() - t0
    d = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    judge, r2, r1 = d["ratios"].T
    print(f"coupled audit: {args.requests} random requests of the domain (training seed "
          f"{TRAINING_SEED}, stream {STREAM}, {args.workers} workers), default planner "
          f"(COUPLED_CHECK_DOUBT {safeguards.COUPLED_CHECK_DOUBT:g}); judge RK4 at "
          f"{1e3 * JUDGE_STEP:g} ms; CPU {cpu_name()}; wall {wall:.0f} s")
    print(f"mean suppression of J: coupled {1 - judge.mean():.2%}, paper model "
          f"{1 - d['paper'].mean():.2%}; plan time median {1e3 * np.median(d['plan_time']):.2f} "
          f"ms ({args.workers} worker{'s' if args.workers > 1 else ''} at once)")
    ring = judge > 1.0 + 1e-9  # (a QC answer is 1 to rounding)
    print(f"answers that ring more than QC on the coupled arm: {int(ring.sum())} "
          f"(> 1 %: {int((judge > 1.01).sum())}, > 20 %: {int((judge > 1.2).sum())})")
    for i in np.argsort(judge)[::-1][:min(10, int(ring.sum()))]:
        print(f"  {judge[i]:.3f} x QC (check's steps: {r2[i]:.3f} at {FIRST}, {r1[i]:.3f} at "
              f"{SECOND})  {d['candidate'][i]}, {d['duration'][i]:.2f} s")
    print(f"the check at {FIRST} with a second look at {SECOND} above a threshold, on these "
          "answers:")
    print(f"  {'threshold':>9} {'looked at again':>15} {'ringing let through':>19}")
    for band in BANDS:
        again = (r2 > band) & (r2 <= 1.0)
        seen = np.where(again, r1, r2)
        print(f"  {band:>9.2f} {again.mean():>15.1%} {int((ring & (seen <= 1.0)).sum()):>19d}")
    print(f"  {SECOND + ' only':>9} {'100.0%':>15} {int((ring & (r1 <= 1.0)).sum()):>19d}")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.5, 5.5))
        ok = np.isfinite(r2) & (r2 > 0) & (judge > 0)
        ax.loglog(judge[ok & ~ring], r2[ok & ~ring], ".", ms=2, alpha=0.3,
                  label="answer calmer than QC")
        ax.loglog(judge[ok & ring], r2[ok & ring], "o", ms=5, color="C3",
                  label="answer ringing more than QC")
        lim = [max(1e-4, float(np.min(judge[ok]))), 3.0]
        ax.plot(lim, lim, "k-", lw=0.6)
        ax.axvline(1.0, color="C3", lw=0.8)
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label=f"check: rings more ({FIRST})")
        ax.axhline(safeguards.COUPLED_CHECK_DOUBT, color="C2", lw=0.8, ls=":",
                   label=f"second look at {SECOND} above")
        ax.set_xlabel(f"J / J_qc, coupled model, RK4 at {1e3 * JUDGE_STEP:g} ms (the judge)")
        ax.set_ylabel(f"J / J_qc, RK4 at {FIRST} (the check's first run)")
        ax.set_title(f"{args.requests} answers of the default planner")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
