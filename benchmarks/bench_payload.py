"""A payload per request (issue 33, item 1): what planning for the payload gains over ignoring it.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_payload.py [--requests 20] [--arm FILE]
        [--model FILE] [--payload-model FILE|none]

``--requests`` development requests of the general domain (seed
evaluation.protocol.DEVELOPMENT_SEED, stream 2), each with a tip payload drawn uniform in
[0, 1] masses of the last link (its own seeded stream).  Each is planned by PSO (``--pso
default``: the planner's default search, 99 x 80 + 100 polish; ``short``: 30 x 20 + 20) and by
``bpnn``, each for the arm carrying the payload (``Planner.plan(..., payload=p)``) and for the
arm file's arm (ignoring it), by the default planner's models: ``--model`` (default: the shipped
one) plans payload 0, ``--payload-model`` (default: the shipped payload model,
``resources.default_payload_model_path``; ``none``: ``--model`` plans them too) the requests
carrying a payload; a payload outside that model's payload range (any payload for a model
without a payload input, range (0, 0)) gets the seeded short PSO and its warning (counted); a
pair the motors cannot move
with its payload is skipped (the count is printed).  Every plan is judged on the arm that
carries the payload, by the coupled model (RK4 at 0.1 ms, 1 s after the stop) and the paper's
model, against that arm's quintic.  Printed: mean and worst suppression of J per way of
planning and model, plans worse than QC, BPNN's share of PSO's mean, the mean gain of planning
for the payload, median plan times.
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
from flexarm_planner.physics.vibration import paper_response  # noqa: E402
from flexarm_planner.planning.bpnn import (shipped_model_for,  # noqa: E402
                                           shipped_payload_model_for)
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings  # noqa: E402
from flexarm_planner.resources import default_model_path, default_payload_model_path  # noqa: E402

#: the payloads' own stream: (seed, this purpose's key), apart from the requests' [seed, 2]
PAYLOAD_STREAM = 33


def _name(given, shipped: Path) -> str:
    """The model file's name for the header: the one given, else the shipped one's."""
    return Path(given).name if given else shipped.name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=20)
    ap.add_argument("--arm", default=None, help="arm file (default: the paper's arm)")
    ap.add_argument("--model", default=None, help="model file (default: the shipped one, if it "
                                                  "is for the arm)")
    ap.add_argument("--payload-model", default=None,
                    help="model file of the requests carrying a payload (default: the shipped "
                         "payload model, if it is for the arm; none: --model plans them)")
    ap.add_argument("--pso", choices=("default", "short"), default="default",
                    help="PSO settings: the planner's default search or 30 x 20 + 20")
    args = ap.parse_args(argv)
    arm = load_arm(args.arm) if args.arm else default_arm()
    model = args.model or shipped_model_for(arm, default_model_path())[0]
    if args.payload_model is None:
        payload_model = shipped_payload_model_for(arm, default_payload_model_path())[0]
    else:
        payload_model = None if args.payload_model.lower() == "none" else args.payload_model
    pso = (PsoSettings() if args.pso == "default"
           else PsoSettings(particles=30, iterations=20, polish_iterations=20))
    planner = Planner(arm, model=model, pso=pso, payload_model=payload_model)
    payload_planning = planner.payload_model or planner.model  # the model of payloads above 0
    names = (_name(args.model, default_model_path()) if planner.model is not None else "none",
             _name(args.payload_model, default_payload_model_path())
             if planner.payload_model is not None else "none")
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
          f"{pso.particles} x {pso.iterations} + polish {pso.polish_iterations}; model "
          f"{names[0]}, payload model {names[1]}; judged on the "
          f"arm carrying the payload (coupled, 0.1 ms); {skipped} pairs skipped (beyond the "
          "motor limits with their payload)")
    ways = ["pso, planned for the payload", "pso, ignoring it"]
    if planner.model is not None:
        ways += ["bpnn, planned for the payload", "bpnn, ignoring it"]
    models = ("coupled", "paper")
    supp = {(w, m): [] for w in ways for m in models}
    times = {w: [] for w in ways}
    fallbacks = 0
    for i, (s, g, d, p) in enumerate(zip(starts, goals, durations, payloads)):
        carrying = dataclasses.replace(arm, payload=arm.payload + float(p))

        def judged(traj):
            return {"coupled": simulate(carrying, traj, dt=1e-4, t_after=1.0,
                                        record_every=10).J,
                    "paper": paper_response(carrying, traj).J}

        J_qc = judged(planner.plan(s, g, float(d), "qc", payload=float(p)).trajectory)
        for w in ways:
            method = w.split(",")[0]
            t0 = time.perf_counter()
            res = planner.plan(s, g, float(d), method, seed=i,
                               payload=float(p) if "for" in w else 0.0)
            times[w].append(time.perf_counter() - t0)
            fallbacks += int(method == "bpnn" and "for" in w and res.fallback)
            J = judged(res.trajectory)
            for m in models:
                supp[(w, m)].append(1.0 - J[m] / J_qc[m])
        # progress (two default PSO searches a request: the run takes a while)
        print(f"  request {i + 1} of {len(payloads)} done", file=sys.stderr, flush=True)
    print(f"{'planning':<32} {'model':<8} {'mean supp.':>11} {'worst':>8} {'worse than QC':>14}"
          f" {'median time':>12}")
    for w in ways:
        for m in models:
            v = np.array(supp[(w, m)])
            print(f"{w:<32} {m:<8} {100 * v.mean():10.1f}% {100 * v.min():7.1f}% "
                  f"{int(np.sum(v < 0.0)):14d} {np.median(times[w]):11.3f}s")
    for method in ("pso", "bpnn") if planner.model is not None else ("pso",):
        for m in models:
            gain = (np.array(supp[(f"{method}, planned for the payload", m)])
                    - np.array(supp[(f"{method}, ignoring it", m)]))
            print(f"{method}: planning for the payload gains {100 * gain.mean():.1f} points of "
                  f"suppression on average, {m} model (worst request {100 * gain.min():+.1f}, "
                  f"best {100 * gain.max():+.1f})")
    if planner.model is not None:
        for m in models:
            b = float(np.mean(supp[("bpnn, planned for the payload", m)]))
            q = float(np.mean(supp[("pso, planned for the payload", m)]))
            print(f"bpnn / pso, both planned for the payload, {m} model: {100 * b:.1f} / "
                  f"{100 * q:.1f} % = {100 * b / q:.1f} % of PSO's (target >= 95 %)")
        print(f"bpnn: {fallbacks} of {args.requests} payload requests answered by the seeded "
              f"short PSO (payload outside the model's payload range "
              f"{payload_planning.payload_range} kg)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
