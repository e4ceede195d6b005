"""Planner benchmark (issue 7): prints a table, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_planner.py [--quick] [--goals 20] [--model PATH]
        [--refine-model linearized|paper]   (the bpnn planner's refinement; default the planner's)

Pinned to one core with one thread; compiled kernels are warmed up first.
  1. One PSO search, paper settings (99 particles x 80 iterations) at 1 ms, with the planner's
     default L-BFGS-B polish (``PsoSettings().polish_iterations``, printed) and without (the
     paper's plain PSO): median of 5.
     Target: <= 3 s.
  2. Mean suppression of J vs QC over the development goals (20, seed 2020) with ``pso`` through
     the Planner (which answers QC when a plan leaves the joint limits), under the paper model
     and in the coupled simulator (1e-4 s); also the raw search result before that check.
     Target: >= 80 % under the paper model.
  3. One BPNN plan in process (Planner.plan(method="bpnn"): validation, network, J of the plan
     and of QC), median over 200 calls.  Uses models/default.npz if present, else trains a tiny
     model on a few short PSO searches (says so; its suppression means nothing).
     Target: median < 1 ms.
  4. General requests (issue 13; development set, seed 2020, stream 2: rest-to-rest, start and
     goal anywhere in the joint limits, 0.5-2.5 s): one BPNN plan in process over 300
     requests, median and p99; how many left the network path (fallbacks; target 0).
     Targets: median <= 1 ms, p99 <= 3 ms.  With ``--baseline-tree DIR`` (another checkout of
     the project with its kernels compiled, e.g. the planner when an issue was filed), the same
     300 requests are also planned by that tree's planner and shipped model in a subprocess,
     alternating with this tree's (two runs each); each run's median is printed and the ratio
     of their means (issue 34: at most 1.1).
  5. The first plan of a fresh process (a subprocess: import, then load the model and plan
     one general request, as the CLI does); target < 50 ms beyond the import.  Median of 3
     processes, and of 3 with FLEXARM_PRECOMPILED=0 (numba's copies of the kernels only, the
     baseline: physics/precompiled.py), alternating.
  6. Suppression on general requests (``--general-goals``, default 20): BPNN against PSO on
     the same requests, paper model (1 ms) and coupled simulator (1e-4 s); target: BPNN's mean
     >= 95 % of PSO's under both (the held-out figure is ``flexarm evaluate``'s).
  7. Request families (issue 34; ``--family-requests``, default 40, 0: skip): per family of
     ``evaluation.families`` (development seed 2020), BPNN's median and p99 plan time, its
     fallbacks and its answers with a warning (targets 0; a clipping warning no longer exists:
     via-points stay inside the limits by construction).  Suppression per family against PSO
     is ``flexarm evaluate --families N``'s.
  8. The robustness band (issue 33; ``--band-requests``, default 40, 0: skip): the same general
     requests planned nominally and with a +-20 % stiffness band (``RobustnessBand(0.2)``),
     alternating, three rounds; each one's median over the best round.  Target: the band plan's
     median at most 2 x the nominal plan's, both measured in this run.  What the band buys is
     ``flexarm evaluate --methods qc,bpnn,bpnn_band``'s robustness section (docs/uncertainty.md).
"""
from __future__ import annotations

import os

from _common import cpu_name as _cpu_name, print_table, single_core  # noqa: E402  (benchmarks/ is sys.path[0])

PINNED = single_core()

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.evaluation.families import RequestFamily, family_requests  # noqa: E402
from flexarm_planner.evaluation.protocol import (DEVELOPMENT_SEED, evaluation_goals,  # noqa: E402
                                                 general_requests)
from flexarm_planner.planning.band import RobustnessBand  # noqa: E402
from flexarm_planner.planning.planner import REFINE_MODEL, REFINE_MODELS, Planner  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings, pso_search  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import paper_response  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402




def _tiny_model(arm, path: Path) -> Path:
    from flexarm_planner.trainer.train import train_bpnn

    rng = np.random.default_rng(7)
    goals = rng.uniform(arm.lower, arm.upper, size=(12, arm.n))
    starts = np.stack([rest_state(np.zeros(arm.n))] * len(goals))
    ends = np.stack([rest_state(g) for g in goals])
    short = PsoSettings(particles=20, iterations=10, polish_iterations=5)
    via = np.stack([pso_search(arm, s, g, 1.0, short, seed=i).via_points
                    for i, (s, g) in enumerate(zip(starts, ends))])
    z = np.zeros((arm.n, 3))
    lo, hi = z.copy(), z.copy()
    lo[:, 0], hi[:, 0] = arm.lower, arm.upper
    domain = {"start_lower": z, "start_upper": z, "goal_lower": lo, "goal_upper": hi,
              "duration_lower": 1.0, "duration_upper": 1.0}
    model, _ = train_bpnn(arm, starts, ends, np.ones(len(goals)), via, epochs=100, domain=domain)
    model.save(path)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and goals (smoke run)")
    ap.add_argument("--goals", type=int, default=None, help="goals for the suppression figure (20)")
    ap.add_argument("--model", default=None, help="BPNN model (default models/default.npz)")
    ap.add_argument("--general-goals", type=int, default=None,
                    help="general requests for the suppression figure of part 6 (20; 0: skip)")
    ap.add_argument("--refine-model", choices=REFINE_MODELS, default=REFINE_MODEL,
                    help="refinement of the bpnn plans (parts 3-6; default: the planner's, "
                         f"{REFINE_MODEL}), to compare with the other in one session")
    ap.add_argument("--family-requests", type=int, default=40,
                    help="requests per request family for part 7 (40; 0: skip)")
    ap.add_argument("--band-requests", type=int, default=40,
                    help="general requests for part 8, the robustness band's plan time (40; 0: "
                         "skip)")
    ap.add_argument("--baseline-tree", type=Path, default=None,
                    help="another checkout (kernels compiled) whose planner and models/default.npz "
                         "plan part 4's requests too, alternating, for the ratio of the medians")
    ap.add_argument("--skip-paper", action="store_true",
                    help="skip parts 1-2 (the paper-domain PSO figures, several minutes)")
    args = ap.parse_args()
    reps_pso, n_goals, reps_bpnn = (1, 3, 50) if args.quick else (5, 20, 200)
    if args.goals:
        n_goals = args.goals
    arm = default_arm()
    start, goal = rest_state(np.zeros(3)), rest_state([1.5, -1.0, 2.0])

    # warm-up
    pso_search(arm, start, goal, 1.0, PsoSettings(particles=4, iterations=1, polish_iterations=1))
    qc = qc_trajectory(start, goal, 1.0)
    paper_response(arm, qc)
    simulate(arm, qc, dt=1e-4, record_every=10)

    rows = []
    goals = evaluation_goals(arm, n_goals, DEVELOPMENT_SEED)
    if not args.skip_paper:
        rows += _paper_parts(arm, start, goal, reps_pso, goals, n_goals)
    rows += _bpnn_parts(arm, args, goals, reps_bpnn)

    print("flexarm planner benchmark")
    print(f"  CPU: {_cpu_name()}; pinned: {PINNED}; NUMBA_NUM_THREADS="
          f"{os.environ['NUMBA_NUM_THREADS']}; python {sys.version.split()[0]}")
    print()
    print_table(rows)
    return 0


def _paper_parts(arm, start, goal, reps_pso, goals, n_goals) -> list:
    # 1. PSO search time, paper settings
    rows = []
    for label, settings in ((f"99 x 80 + {PsoSettings().polish_iterations} polish (planner default)", PsoSettings()),
                            ("99 x 80, no polish (paper's plain PSO)",
                             PsoSettings(polish_iterations=0))):
        times, supp = [], []
        for i in range(reps_pso):
            t = time.perf_counter()
            r = pso_search(arm, start, goal, 1.0, settings, seed=i)
            times.append(time.perf_counter() - t)
            supp.append(r.suppression)
        med = float(np.median(times))
        rows.append((f"PSO search {label}, median of {reps_pso}", f"{med:8.2f} s", "<= 3 s",
                     med <= 3.0))
        rows.append(("  its suppression on [1.5, -1, 2] (median)", f"{100 * np.median(supp):8.1f} %",
                     "(info)", None))

    # 2. PSO suppression over the evaluation goals
    planner = Planner(arm)
    sp, sc, raw, fallbacks = [], [], [], 0
    t_all = time.perf_counter()
    for i, g in enumerate(goals):
        res = planner.plan(np.zeros(3), g, 1.0, "pso", seed=DEVELOPMENT_SEED + i)
        fallbacks += res.fallback
        q = qc_trajectory(rest_state(np.zeros(3)), rest_state(g), 1.0)
        jq_p, jq_c = paper_response(arm, q).J, simulate(arm, q, dt=1e-4, record_every=10).J
        sp.append(1 - paper_response(arm, res.trajectory).J / jq_p)
        sc.append(1 - simulate(arm, res.trajectory, dt=1e-4, record_every=10).J / jq_c)
        r = pso_search(arm, rest_state(np.zeros(3)), rest_state(g), 1.0, seed=DEVELOPMENT_SEED + i)
        raw.append(r.suppression)
    t_all = time.perf_counter() - t_all
    rows += [
        (f"PSO (planner) mean suppression, paper model, {n_goals} goals",
         f"{100 * np.mean(sp):8.1f} %", ">= 80 %", np.mean(sp) >= 0.80),
        ("  median", f"{100 * np.median(sp):8.1f} %", "(info)", None),
        ("PSO (planner) mean suppression, coupled simulator", f"{100 * np.mean(sc):8.1f} %",
         "(info; issue: >= 80 %)", None),
        ("  goals answered with QC (plan left the joint limits)", f"{fallbacks:8d}", "(info)", None),
        ("raw pso_search mean suppression, paper model", f"{100 * np.mean(raw):8.1f} %",
         "(info)", None),
        ("  wall time of part 2", f"{t_all:8.1f} s", "(info)", None),
    ]
    return rows


def _bpnn_parts(arm, args, goals, reps_bpnn) -> list:
    rows = []
    # 3. BPNN plan time
    path = Path(args.model) if args.model else default_model_path()
    note = f"model {path}"
    tmp = None
    if not path.is_file():
        tmp = tempfile.TemporaryDirectory()
        path = _tiny_model(arm, Path(tmp.name) / "tiny.npz")
        note = "no models/default.npz: a TINY model trained here (timing only)"
    bp = Planner(arm, model=path, refine_model=args.refine_model)
    g = goals[0]
    bp.plan(np.zeros(3), g, 1.0, "bpnn")
    ts, inner = [], []
    for i in range(reps_bpnn):
        gi = goals[i % len(goals)]
        t = time.perf_counter()
        r = bp.plan(np.zeros(3), gi, 1.0, "bpnn")
        ts.append(time.perf_counter() - t)
        inner.append(r.planning_time)
    med = float(np.median(ts))
    rows += [(f"BPNN plan in process, median of {reps_bpnn}", f"{med * 1e3:8.3f} ms", "< 1 ms",
              med < 1e-3),
             ("  p90", f"{np.percentile(ts, 90) * 1e3:8.3f} ms", "(info)", None),
             (f"  ({note})", "", "", None)]
    rows += _general_parts(arm, bp, path, args, reps_bpnn)
    if tmp is not None:
        tmp.cleanup()
    return rows


FRESH_PROCESS = """
import sys, time
t0 = time.perf_counter()
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner
t1 = time.perf_counter()
p = Planner(default_arm(), model=sys.argv[1], refine_model=sys.argv[2])
r = p.plan([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn")
t2 = time.perf_counter()
from flexarm_planner.physics import precompiled
print(t1 - t0, t2 - t1, r.planning_time, int(r.fallback), precompiled.STATUS.value)
"""


#: Part 4 in another tree (``--baseline-tree``): its planner and shipped model plan the general
#: development requests once each; prints the median plan time, s.  Uses only what every
#: version of the project has had since the general planner.
BASELINE_PART4 = """
import sys, time
import numpy as np
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner
from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED, general_requests
arm = default_arm()
bp = Planner(arm, model="models/default.npz")
starts, ends, durs = general_requests(arm, int(sys.argv[1]), DEVELOPMENT_SEED)
bp.plan(starts[0], ends[0], durs[0], "bpnn")
ts = []
for s, g, d in zip(starts, ends, durs):
    t = time.perf_counter()
    bp.plan(s, g, d, "bpnn")
    ts.append(time.perf_counter() - t)
print(float(np.median(ts)))
"""


def _plan_times(bp, starts, ends, durs) -> tuple[list[float], int]:
    """Each general request planned once by ``bp``: (wall times s, fallbacks)."""
    ts, fallbacks = [], 0
    for s, g, d in zip(starts, ends, durs):
        t = time.perf_counter()
        r = bp.plan(s, g, d, "bpnn")
        ts.append(time.perf_counter() - t)
        fallbacks += bool(r.fallback)
    return ts, fallbacks


def _baseline_rows(bp, starts, ends, durs, tree: Path, first: float) -> list:
    """Part 4 against ``tree``'s planner: this tree's run (median ``first`` s), then the
    baseline's, this tree's and the baseline's again, in a subprocess for the baseline (same
    pinned core, one thread)."""
    import subprocess

    tree = tree.resolve()
    env = dict(os.environ, PYTHONPATH=str(tree))
    ours, theirs = [first], []
    for k in range(2):
        out = subprocess.run([sys.executable, "-c", BASELINE_PART4, str(len(durs))],
                             capture_output=True, text=True, env=env, cwd=tree, check=True)
        theirs.append(float(out.stdout.split()[-1]))
        if k == 0:
            ours.append(float(np.median(_plan_times(bp, starts, ends, durs)[0])))
    ratio = float(np.mean(ours) / np.mean(theirs))
    return [(f"  baseline {tree.name}: its medians, alternating with this tree's "
             f"({', '.join(f'{1e3 * x:.3f}' for x in ours)} ms)",
             ", ".join(f"{1e3 * x:.3f}" for x in theirs) + " ms", "(info)", None),
            ("  this tree / baseline, mean of the medians", f"{ratio:8.3f} x", "<= 1.1 x",
             ratio <= 1.1)]


def _general_parts(arm, bp, path, args, reps) -> list:
    import subprocess

    rows = []
    if bp.model.inputs != "general":
        return [("general requests: skipped (the model is not a general one)", "", "", None)]
    # 4. in-process plan time on general requests
    count = 300 if reps >= 200 else 60
    starts, ends, durs = general_requests(arm, count, DEVELOPMENT_SEED)
    bp.plan(starts[0], ends[0], durs[0], "bpnn")
    ts, fallbacks = _plan_times(bp, starts, ends, durs)
    med, p99 = float(np.median(ts)), float(np.percentile(ts, 99))
    rows += [(f"BPNN plan, general requests, median of {count}", f"{med * 1e3:8.3f} ms",
              "<= 1 ms", med <= 1e-3),
             ("  p99", f"{p99 * 1e3:8.3f} ms", "<= 3 ms", p99 <= 3e-3),
             ("  plans that left the network path (fallbacks)", f"{fallbacks:8d}", "0",
              fallbacks == 0)]
    if args.baseline_tree is not None:
        rows += _baseline_rows(bp, starts, ends, durs, args.baseline_tree, med)
    # 5. fresh process
    runs = {"1": [], "0": []}
    status = {}
    for _ in range(3):
        for flag in runs:
            env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]),
                       FLEXARM_PRECOMPILED=flag)
            out = subprocess.run([sys.executable, "-c", FRESH_PROCESS, str(path),
                                  args.refine_model], capture_output=True, text=True, env=env,
                                 check=True).stdout.split()
            runs[flag].append((float(out[0]), float(out[1])))
            status[flag] = out[4]
    imp, first = np.median(runs["1"], axis=0)
    first_jit = float(np.median([r[1] for r in runs["0"]]))
    rows += [("first plan of a fresh process beyond the import (load + plan), median of 3",
              f"{first * 1e3:8.1f} ms", "< 50 ms", first < 0.05),
             (f"  kernels: ahead-of-time extension {status['1']}", "", "", None),
             ("  baseline, numba's copies only (FLEXARM_PRECOMPILED=0)",
              f"{first_jit * 1e3:8.1f} ms", f"x{first_jit / first:.0f}", None),
             ("  the import itself", f"{imp * 1e3:8.1f} ms", "(info)", None)]
    rows += _family_parts(arm, bp, args.family_requests)
    rows += _band_parts(arm, bp, args.band_requests)
    # 6. suppression against PSO on general requests
    n = 20 if args.general_goals is None else args.general_goals
    if n > 0:
        pso = Planner(arm)
        sb, sp = {"paper": [], "coupled": []}, {"paper": [], "coupled": []}
        for i, (s, g, d) in enumerate(zip(starts[:n], ends[:n], durs[:n])):
            q = qc_trajectory(rest_state(s), rest_state(g), d)
            jq = {"paper": paper_response(arm, q).J,
                  "coupled": simulate(arm, q, dt=1e-4, record_every=10).J}
            for res, out_ in ((bp.plan(s, g, d, "bpnn"), sb),
                              (pso.plan(s, g, d, "pso", seed=i), sp)):
                out_["paper"].append(1 - paper_response(arm, res.trajectory).J / jq["paper"])
                out_["coupled"].append(1 - simulate(arm, res.trajectory, dt=1e-4,
                                                    record_every=10).J / jq["coupled"])
        for mod in ("paper", "coupled"):
            b, p = float(np.mean(sb[mod])), float(np.mean(sp[mod]))
            rows += [(f"general ({n} requests), {mod}: BPNN / PSO mean suppression",
                      f"{100 * b:5.1f}/{100 * p:4.1f}", "", None),
                     ("  BPNN's share of PSO's", f"{100 * b / p:8.1f} %", ">= 95 %", b >= 0.95 * p)]
    return rows


def _family_parts(arm, bp, count: int) -> list:
    # 7. plan time, fallbacks and warnings per request family
    rows = []
    for family in RequestFamily:
        if family is RequestFamily.UNIFORM or count <= 0:
            continue
        starts, ends, durs = family_requests(arm, family, count, DEVELOPMENT_SEED)
        ts, fallbacks, warned = [], 0, 0
        for s, g, d in zip(starts, ends, durs):
            t = time.perf_counter()
            r = bp.plan(s, g, d, "bpnn")
            ts.append(time.perf_counter() - t)
            fallbacks += bool(r.fallback)
            warned += bool(r.warnings)
        rows += [(f"family {family.value}: BPNN plan, median / p99 of {count}",
                  f"{np.median(ts) * 1e3:5.1f}/{np.percentile(ts, 99) * 1e3:5.1f}", "ms (info)",
                  None),
                 ("  fallbacks, answers with a warning", f"{fallbacks:5d}/{warned:5d}", "0 / 0",
                  fallbacks == 0 and warned == 0)]
    return rows


def _band_parts(arm, bp, count: int) -> list:
    # 8. a +-20 % stiffness band's plan time against the nominal plan's, in the same run
    if count <= 0:
        return []
    starts, ends, durs = general_requests(arm, count, DEVELOPMENT_SEED)
    band = RobustnessBand(stiffness_uncertainty=0.2)
    bp.plan(starts[0], ends[0], durs[0], "bpnn", band=band)
    nominal, banded = [], []
    for _ in range(3):
        tn, tb = [], []
        for s, g, d in zip(starts, ends, durs):
            t = time.perf_counter()
            bp.plan(s, g, d, "bpnn")
            tn.append(time.perf_counter() - t)
            t = time.perf_counter()
            bp.plan(s, g, d, "bpnn", band=band)
            tb.append(time.perf_counter() - t)
        nominal.append(float(np.median(tn)))
        banded.append(float(np.median(tb)))
    n, b = min(nominal), min(banded)
    return [(f"band +-20 % stiffness: BPNN plan, median of {count} (best of 3 rounds)",
             f"{b * 1e3:8.2f} ms", "(info)", None),
            ("  the nominal plan of the same requests, same rounds", f"{n * 1e3:8.2f} ms",
             "(info)", None),
            ("  band / nominal", f"{b / n:8.2f} x", "<= 2 x", b <= 2.0 * n)]


if __name__ == "__main__":
    sys.exit(main())
