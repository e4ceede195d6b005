"""A payload per request (issue 33, item 1): what planning for the payload gains over ignoring it.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_payload.py [--requests 20] [--arm FILE]

``--requests`` development requests of the general domain (seed
evaluation.protocol.DEVELOPMENT_SEED, stream 2), each with a tip payload drawn uniform in
[0, 1] masses of the last link (its own seeded stream).  Each is planned by the same PSO (30
particles x 20 iterations + 20 polish iterations) for the arm carrying the payload
(``Planner.plan(..., payload=p)``) and for the arm file's arm (ignoring it), and by ``bpnn``
with the payload (the shipped models were trained without payloads: the seeded short PSO
answers, with its warning); a pair the motors cannot move with its payload is skipped (the
count is printed); every plan is judged on the arm that carries the payload, coupled
model (RK4 at 0.1 ms, 1 s after the stop), against that arm's quintic.  Printed: mean and worst
suppression of J per way of planning, the mean gain of planning for the payload, plan times.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from _common import cpu_name, single_core

PINNED = single_core()

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexarm_planner.errors import PlanningRequestError  # noqa: E402
from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED, general_requests  # noqa: E402
from flexarm_planner.physics.arm import default_arm, load_arm  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402
from flexarm_planner.planning.bpnn import shipped_model_for  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402

#: the payloads' own stream: (seed, this purpose's key), apart from the requests' [seed, 2]
PAYLOAD_STREAM = 33


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=20)
    ap.add_argument("--arm", default=None, help="arm file (default: the paper's arm)")
    ap.add_argument("--model", default=None, help="model file (default: the shipped one, if it "
                                                  "is for the arm)")
    args = ap.parse_args(argv)
    arm = load_arm(args.arm) if args.arm else default_arm()
    model = args.model or shipped_model_for(arm, default_model_path())[0]
    pso = PsoSettings(particles=30, iterations=20, polish_iterations=20)
    planner = Planner(arm, model=model, pso=pso)
    planner.warm_up(["qc", "pso", "bpnn"] if planner.model is not None else ["qc", "pso"])
    # requests and payloads in pairs; a pair whose quintic the motors cannot move with the
    # payload (the planner refuses it) is skipped, as general_requests redraws for the arm
    starts, goals, durations = general_requests(arm, 4 * args.requests, DEVELOPMENT_SEED)
    drawn = np.random.default_rng([DEVELOPMENT_SEED, PAYLOAD_STREAM]).uniform(
        0.0, arm.masses[-1], 4 * args.requests)
    keep, skipped = [], 0
    for i, (s, g, d, p) in enumerate(zip(starts, goals, durations, drawn)):
        if len(keep) == args.requests:
            break
        try:
            planner.request(s, g, float(d), "qc", payload=float(p))
        except PlanningRequestError:
            skipped += 1
            continue
        keep.append(i)
    starts, goals, durations, payloads = (a[keep] for a in (starts, goals, durations, drawn))
    print(f"bench_payload: {cpu_name()}, pinned: {PINNED}; arm {arm.fingerprint()} "
          f"({arm.n} links, last link {arm.masses[-1]:g} kg); {args.requests} development "
          f"requests (seed {DEVELOPMENT_SEED}), payload U[0, {arm.masses[-1]:g}] kg; PSO "
          f"{pso.particles} x {pso.iterations} + polish {pso.polish_iterations}; judged on the "
          f"arm carrying the payload (coupled, 0.1 ms); {skipped} pairs skipped (beyond the "
          "motor limits with their payload)")
    ways = ["pso, planned for the payload", "pso, ignoring it"]
    if planner.model is not None:
        ways.append("bpnn, planned for the payload")
    supp = {w: [] for w in ways}
    times = {w: [] for w in ways}
    fallbacks = 0
    for s, g, d, p in zip(starts, goals, durations, payloads):
        carrying = dataclasses.replace(arm, payload=arm.payload + float(p))

        def judged(traj):
            return simulate(carrying, traj, dt=1e-4, t_after=1.0, record_every=10).J

        J_qc = judged(planner.plan(s, g, float(d), "qc", payload=float(p)).trajectory)
        for w in ways:
            method = w.split(",")[0]
            t0 = time.perf_counter()
            res = planner.plan(s, g, float(d), method, payload=float(p) if "for" in w else 0.0)
            times[w].append(time.perf_counter() - t0)
            fallbacks += int(method == "bpnn" and res.fallback)
            supp[w].append(1.0 - judged(res.trajectory) / J_qc)
    print(f"{'planning':<32} {'mean supp.':>11} {'worst':>8} {'median time':>12}")
    for w in ways:
        v = np.array(supp[w])
        print(f"{w:<32} {100 * v.mean():10.1f}% {100 * v.min():7.1f}% "
              f"{np.median(times[w]):11.3f}s")
    gain = np.array(supp[ways[0]]) - np.array(supp[ways[1]])
    print(f"planning for the payload gains {100 * gain.mean():.1f} points of suppression on "
          f"average (worst request {100 * gain.min():+.1f}, best {100 * gain.max():+.1f})")
    if planner.model is not None:
        print(f"bpnn: {fallbacks} of {args.requests} answered by the seeded short PSO (payload "
              f"outside the model's payload range {planner.model.payload_range} kg)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
