"""Bounded planning time benchmark (issue 18): prints tables, asserts nothing.

    .venv/bin/python benchmarks/bench_deadline.py [--quick] [--goals 8] [--baseline 7bfc60c]

Pinned to one core with one thread (the service's planner node, a child process, shares it);
compiled kernels are warmed up first.  Goals are a development set (``evaluation_goals`` with
seed DEV_SEED = 1818, from rest at zero), never the report's evaluation goals (seed 2020).
  1. Overrun of the allowed planning time, in process: every method over durations 0.5-60 s
     and allowances 0.02-0.5 s; overrun = wall time of Planner.plan (validation included)
     minus the allowance.  Target: <= 20 ms on every request.  For each request over the
     target, the time this thread was not running meanwhile (wall minus thread CPU time): the
     share of the overrun a busy machine's scheduler caused.
  2. The same over DDS: a planner node (child process, default parameters) answers
     PlanTrajectory requests with allowed_planning_time set; the node's planning_time minus
     the allowance, and the client's round trip minus the allowance.
  3. PSO cost against the motion's duration: the swarm alone (99 particles x 5 iterations, no
     polish) with the resolution rule (2000 steps per motion above 2 s) and without it
     (1 ms at any duration), as a ratio to the 1 s search.
  4. Quality of the default PSO on 1 s motions: mean suppression (planner's J against QC's)
     with this tree, without a limit and with the node's default allowance, against the
     baseline commit's planner (``--baseline``, extracted with ``git archive``, run in a
     subprocess) on the same goals and seeds.  Target: within 0.5 points.
  5. Accuracy of the resolution rule: J at 2000 steps per motion (PSO) and at 500 (planner)
     against J at 1 ms on QC and swarm-like trajectories (X0 plus particles over half the PSO
     box) of 2.5-60 s motions to random goals; for scale, J at 1 ms against 0.5 ms at 1 s.
  6. How often QC is negligible: J_qc / motion_energy over 200 random rest-to-rest goals per
     duration, and the share at or below NEGLIGIBLE_VIBRATION (1e-6).
"""
from __future__ import annotations

from _common import cpu_name, single_core  # noqa: E402  (benchmarks/ is sys.path[0])

PINNED = single_core()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flexarm_planner.errors import PlanningRequestError  # noqa: E402
from flexarm_planner.evaluation.protocol import evaluation_goals  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.physics.vibration import objective_batch, objective_step  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings, pso_search, swarm_like_trajectories  # noqa: E402
from flexarm_planner.planning.qc import (NEGLIGIBLE_VIBRATION, motion_energy,  # noqa: E402
                                         relative_vibration, x0_via_points)
from flexarm_planner.resources import default_model_path  # noqa: E402

DEV_SEED = 1818
DURATIONS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 60.0)
ALLOWANCES = (0.02, 0.1, 0.5)
TARGET_MS = 20.0

#: runs in the baseline tree: the default PSO through its Planner, one line of JSON
BASELINE = r"""
import json, sys
import numpy as np
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner
goals = np.array(json.loads(sys.argv[1])); seeds = json.loads(sys.argv[2])
planner = Planner(default_arm())
planner.plan(np.zeros(3), goals[0] * 0.1, 1.0, "qc")
out = []
for g, s in zip(goals, seeds):
    r = planner.plan(np.zeros(3), g, 1.0, "pso", seed=s)
    out.append({"J": r.objective, "J_qc": r.objective_qc, "planning_time": r.planning_time})
print("RESULT " + json.dumps(out))
"""


def _dist(values_ms: list[float]) -> str:
    v = np.asarray(values_ms)
    return (f"median {np.median(v):7.2f}  p90 {np.percentile(v, 90):7.2f}  "
            f"max {np.max(v):7.2f} ms")


def overrun_in_process(planner: Planner, goals: np.ndarray, durations, allowances) -> None:
    print("\n1. Overrun of the allowed planning time, in process (wall time of Planner.plan "
          "minus the allowance)")
    rows = {}
    for method in ("qc", "pso", "bpnn"):
        over, cut, negligible, worst, late, refused = [], 0, 0, None, [], 0
        for T in durations:
            for allowed in (allowances if method != "qc" else allowances[:1]):
                for i, g in enumerate(goals):
                    t, c = time.perf_counter(), time.thread_time()
                    try:
                        r = planner.plan(np.zeros(3), g, T, method, seed=i,
                                         allowed_planning_time=allowed)
                    except PlanningRequestError:
                        # refused (e.g. the quintic breaks the motor limits): answered at
                        # once, not a plan; counted apart
                        refused += 1
                        continue
                    wall, cpu = time.perf_counter() - t, time.thread_time() - c
                    o = 1e3 * (wall - allowed)
                    over.append(o)
                    if o > TARGET_MS:
                        late.append(f"T = {T:g} s, allowance {allowed:g} s: overrun {o:.1f} ms, "
                                    f"not running {1e3 * (wall - cpu):.1f} ms")
                    cut += r.deadline_reached
                    negligible += r.negligible_vibration
                    if worst is None or o > worst[0]:
                        worst = (o, T, allowed, r.planning_time)
        rows[method] = over
        print(f"  {method:4s}: {len(over):3d} planned ({refused} refused), {cut:3d} cut by the deadline, "
              f"{negligible:3d} negligible (QC at once); overrun {_dist(over)}; worst at "
              f"T = {worst[1]:g} s, allowance {worst[2]:g} s")
        for line in late:
            print(f"        over the target: {line}")
    everything = [o for v in rows.values() for o in v]
    print(f"  all : {len(everything)} requests, overrun {_dist(everything)}; target <= "
          f"{TARGET_MS:g} ms: {'met' if max(everything) <= TARGET_MS else 'NOT met'}")


def overrun_service(goals: np.ndarray, durations, allowances) -> None:
    print("\n2. Overrun over DDS (planner node in a child process, default parameters)")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    from flexarm_planner.ros.client import SystemClient, plan_request

    tmp = tempfile.TemporaryDirectory()
    log = Path(tmp.name) / "planner.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "flexarm_planner.cli", "planner"],
                                env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=fh,
                                stderr=subprocess.STDOUT, text=True)
    client = None
    try:
        t_end = time.monotonic() + 120
        while "planner ready" not in log.read_text():
            if proc.poll() is not None or time.monotonic() > t_end:
                raise RuntimeError(f"planner did not start:\n{log.read_text()}")
            time.sleep(0.1)
        client = SystemClient(name="bench_deadline_client")
        client.wait_for_system(30, sim=False)
        for method in ("qc", "pso", "bpnn"):
            node_over, trip_over, cut, negligible, failed = [], [], 0, 0, 0
            for T in durations:
                for allowed in (allowances if method != "qc" else allowances[:1]):
                    for i, g in enumerate(goals):
                        req = plan_request(g, duration=T, method=method, seed=i + 1,
                                           allowed_planning_time=allowed)
                        t = time.perf_counter()
                        resp = client.plan(req)
                        trip = time.perf_counter() - t
                        if not resp.success:
                            failed += 1
                            continue
                        node_over.append(1e3 * (resp.planning_time - allowed))
                        trip_over.append(1e3 * (trip - allowed))
                        cut += resp.deadline_reached
                        negligible += resp.negligible_vibration
            print(f"  {method:4s}: {len(node_over):3d} answered ({failed} refused), {cut:3d} cut, "
                  f"{negligible:3d} negligible; node planning_time - allowance: "
                  f"{_dist(node_over)}")
            print(f"        client round trip - allowance: {_dist(trip_over)}")
    finally:
        if client is not None:
            client.close()
        proc.terminate()
        proc.wait(30)
        tmp.cleanup()


def pso_cost(arm, goal: np.ndarray, durations) -> None:
    print("\n3. PSO swarm cost against the duration (99 particles x 5 iterations, no polish)")
    base = {}
    for label, rule in (("rule: 2000 steps per motion above 2 s", 2.0),
                        ("no rule: 1 ms at every duration", None)):
        settings = PsoSettings(iterations=5, polish_iterations=0, resolution_duration=rule)
        cells = []
        for T in durations:
            t = time.perf_counter()
            pso_search(arm, rest_state(np.zeros(3)), rest_state(goal), T, settings, seed=0)
            el = time.perf_counter() - t
            base.setdefault(label, el)
            cells.append(f"{T:g} s: {el:6.2f} s ({el / base[label]:5.1f}x)")
        print(f"  {label}:\n    " + "; ".join(cells))


def quality(goals: np.ndarray, baseline: str, default_allowance: float) -> None:
    print(f"\n4. Default PSO on 1 s motions, {len(goals)} development goals (seed {DEV_SEED}): "
          f"this tree against {baseline}")
    seeds = [DEV_SEED + i for i in range(len(goals))]
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", baseline, "flexarm_planner",
                                  "models", "config"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", BASELINE, json.dumps(goals.tolist()),
                              json.dumps(seeds)], capture_output=True, text=True, cwd=tmp,
                             env=dict(os.environ, PYTHONPATH=tmp))
        if out.returncode != 0:
            raise RuntimeError(out.stderr)
        before = json.loads(out.stdout.split("RESULT ", 1)[1])
        t_before = time.perf_counter() - t
    planner = Planner(default_arm())
    planner.warm_up(["pso"])
    rows = {"before": [1 - b["J"] / b["J_qc"] for b in before]}
    same = {}
    for label, allowed in (("after, no limit", None),
                           (f"after, default allowance {default_allowance:g} s", default_allowance)):
        supp, identical, cut, times = [], 0, 0, []
        for g, s, b in zip(goals, seeds, before):
            r = planner.plan(np.zeros(3), g, 1.0, "pso", seed=s, allowed_planning_time=allowed)
            supp.append(r.suppression)
            identical += r.objective == b["J"] and r.objective_qc == b["J_qc"]
            cut += r.deadline_reached
            times.append(r.planning_time)
        rows[label] = supp
        same[label] = (identical, cut, float(np.median(times)))
    print(f"  before ({baseline}): mean suppression {100 * np.mean(rows['before']):6.2f} % "
          f"(median planning time {np.median([b['planning_time'] for b in before]):.2f} s; "
          f"subprocess {t_before:.0f} s)")
    for label, (identical, cut, med) in same.items():
        d = 100 * (np.mean(rows[label]) - np.mean(rows["before"]))
        print(f"  {label}: mean suppression {100 * np.mean(rows[label]):6.2f} % "
              f"({d:+.2f} points; target within 0.5: {'met' if abs(d) <= 0.5 else 'NOT met'}); "
              f"J identical to before on {identical} of {len(goals)}; {cut} cut; median "
              f"planning time {med:.2f} s")


def resolution_accuracy(arm, goals_per_duration: int) -> None:
    print("\n5. Resolution rule: largest |J / J(1 ms) - 1| over QC and 7 swarm-like "
          f"trajectories of {goals_per_duration} random goals per duration")
    rng = np.random.default_rng(DEV_SEED)
    err = [max(float(np.max(np.abs(objective_batch(arm, t, c, 1e-3)
                                   / objective_batch(arm, t, c, 5e-4) - 1)))
               for t, c in (swarm_like_trajectories(arm, 1.0, rng)
                            for _ in range(goals_per_duration)))]
    print(f"  for scale, 1 s motions, J(1 ms) against J(0.5 ms): {err[0]:.2e}")
    for T in (2.5, 10.0, 30.0, 60.0):
        e_pso, e_plan = 0.0, 0.0
        for _ in range(goals_per_duration):
            t, c = swarm_like_trajectories(arm, T, rng)
            ref = objective_batch(arm, t, c, 1e-3)
            e_pso = max(e_pso, float(np.max(np.abs(
                objective_batch(arm, t, c, objective_step(T, 1e-3, 2.0)) / ref - 1))))
            e_plan = max(e_plan, float(np.max(np.abs(
                objective_batch(arm, t, c, objective_step(T, 4e-3, 2.0)) / ref - 1))))
        print(f"  T = {T:4g} s: PSO (2000 steps, h = {1e3 * T / 2000:5.2f} ms) {e_pso:.2e}; "
              f"planner (500 steps, h = {1e3 * T / 500:6.2f} ms) {e_plan:.2e}")


def negligible_share(arm, count: int) -> None:
    print(f"\n6. J_qc / motion_energy over {count} random rest-to-rest goals per duration "
          f"(planner's objective), share <= {NEGLIGIBLE_VIBRATION:g}")
    planner = Planner(arm)
    goals = np.random.default_rng(DEV_SEED).uniform(arm.lower, arm.upper, size=(count, arm.n))
    for T in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 60.0):
        ratios, refused = [], 0
        for g in goals:
            try:
                r = planner.plan(np.zeros(arm.n), g, T, "qc")
            except PlanningRequestError:  # the quintic breaks the motor limits
                refused += 1
                continue
            s, e = rest_state(np.zeros(arm.n)), rest_state(g)
            ratios.append(relative_vibration(
                r.objective_qc, motion_energy(arm.stiffness, s, e, x0_via_points(s, e, T))))
        ratios = np.asarray(ratios)
        print(f"  T = {T:4g} s: min {ratios.min():.1e}  median {np.median(ratios):.1e}  max "
              f"{ratios.max():.1e}; negligible {np.mean(ratios <= NEGLIGIBLE_VIBRATION):6.1%} "
              f"({len(ratios)} goals; {refused} refused by the motor limits)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer goals and durations (smoke run)")
    ap.add_argument("--goals", type=int, default=8, help="goals of part 4 (default 8)")
    ap.add_argument("--baseline", default="7bfc60c",
                    help="commit whose planner part 4 compares with (default 7bfc60c, the "
                         "tree issue 18 started from)")
    ap.add_argument("--skip", nargs="*", default=[], choices=("1", "2", "3", "4", "5", "6"),
                    help="parts to skip")
    args = ap.parse_args()
    from flexarm_planner.ros.params import DEFAULT_ALLOWED_PLANNING_TIME

    arm = default_arm()
    print(f"bench_deadline: {cpu_name()}, pinned: {PINNED}")
    goals = evaluation_goals(arm, 3, DEV_SEED)
    durations = (0.5, 1.0, 5.0, 60.0) if args.quick else DURATIONS
    planner = Planner(arm, model=default_model_path())
    planner.warm_up()
    if "1" not in args.skip:
        overrun_in_process(planner, goals[:2] if args.quick else goals, durations, ALLOWANCES)
    if "2" not in args.skip:
        overrun_service(goals[:2], (0.5, 1.0, 5.0, 20.0, 60.0), (0.1, 0.5))
    if "3" not in args.skip:
        pso_cost(arm, goals[0], (1.0, 2.0, 10.0) if args.quick else (1.0, 2.0, 10.0, 60.0))
    if "4" not in args.skip:
        n = 2 if args.quick else args.goals
        quality(evaluation_goals(arm, n, DEV_SEED + 1), args.baseline,
                DEFAULT_ALLOWED_PLANNING_TIME)
    if "5" not in args.skip:
        resolution_accuracy(arm, 2 if args.quick else 5)
    if "6" not in args.skip:
        negligible_share(arm, 50 if args.quick else 200)
    return 0


if __name__ == "__main__":
    sys.exit(main())
