"""Identification of the springs from a measured response (issue 31): accuracy over seeded true
arms, and what it buys the plans on the true arm.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_identify.py [--arms 10] [--plans 50]

1. For each arm family (the two-link lab arm, the paper's three-link arm, the four-link boom of
   config/arms/), ``--arms`` seeded true arms: every spring's stiffness the nominal file's times
   a factor uniform in [0.75, 1.25], a damping ratio in [0.002, 0.02] per spring, a tip payload
   uniform in [0.05, 0.5] masses of the last link (the nominal file has none); the excitation
   of `flexarm identify` run on the true arm (coupled model with damping, RK4 at 0.1 ms),
   sampled at 1 kHz, with white noise of 2 % of each deflection and joint-torque channel's RMS;
   the fit against the nominal arm.  Printed: the largest stiffness error of the family
   (target: every k_i within 2 %), the largest payload error relative to the true payload
   (target: 5 %), the arm time, the fit's standard errors beside the true errors.
2. With ``--plans N`` (0: skipped): for the first true arm of each family, N development
   requests of the general domain (seed evaluation.protocol.DEVELOPMENT_SEED, drawn for the true
   arm: with its payload it is the one whose motor limits bind) planned by the
   same short PSO with the nominal, the identified and the true parameters, each plan judged on
   the true arm (coupled model, damped, 0.1 ms) against the quintic: mean suppression of J.
   Target: identified at least 95 % of true.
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

from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED, general_requests  # noqa: E402
from flexarm_planner.identification.excitation import excitation_trajectory  # noqa: E402
from flexarm_planner.identification.fit import identify  # noqa: E402
from flexarm_planner.identification.recording import Recording  # noqa: E402
from flexarm_planner.physics.arm import default_arm, load_arm  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402
from flexarm_planner.physics.dynamics import joint_torques  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.pso import PsoSettings  # noqa: E402

FAMILIES = {
    2: lambda: load_arm(ROOT / "config" / "arms" / "two_link_lab.yaml"),
    3: default_arm,
    4: lambda: load_arm(ROOT / "config" / "arms" / "four_link_boom.yaml"),
}
NOISE = 0.02        # of each deflection and joint-torque channel's RMS
RATE = 1000.0       # Hz, the recording's sample rate
SIM_STEP = 1e-4     # s
TOLERANCE = 0.02    # every k_i within 2 % of the truth
PAYLOAD_TOLERANCE = 0.05  # the payload within 5 % of the truth


def true_arm(nominal, rng):
    factors = rng.uniform(0.75, 1.25, nominal.n)
    return dataclasses.replace(nominal, stiffness_override=tuple(nominal.stiffness * factors),
                               damping_ratios=tuple(rng.uniform(0.002, 0.02, nominal.n)),
                               payload=float(rng.uniform(0.05, 0.5) * nominal.masses[-1]))


def measure(true, traj, rng) -> Recording:
    resp = simulate(true, traj, dt=SIM_STEP, record_every=int(round(1.0 / (RATE * SIM_STEP))))

    def noisy(x):
        return x + rng.normal(size=x.shape) * NOISE * np.sqrt(np.mean(x ** 2, axis=0))

    return Recording(resp.t, resp.theta, noisy(resp.delta),
                     noisy(joint_torques(true, resp.delta, resp.delta_rate)))


def suppression_on(true, planners, requests, seed=1) -> dict[str, float]:
    """Mean suppression 1 - J/J_qc on the true arm of each planner's pso plans."""
    starts, goals, durations = requests
    out = {name: [] for name in planners}
    qc_planner = next(iter(planners.values()))
    for s, g, d in zip(starts, goals, durations):
        qc = qc_planner.plan(s, g, float(d), method="qc")
        J_qc = simulate(true, qc.trajectory, dt=SIM_STEP).J
        for name, planner in planners.items():
            plan = planner.plan(s, g, float(d), method="pso", seed=seed)
            out[name].append(1.0 - simulate(true, plan.trajectory, dt=SIM_STEP).J / J_qc)
    return {name: float(np.mean(v)) for name, v in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, default=10, help="seeded true arms per family")
    ap.add_argument("--plans", type=int, default=0, help="development requests per family "
                                                         "planned on the true arm (0: skip)")
    ap.add_argument("--seed", type=int, default=31, help="seed of the true arms and noise")
    args = ap.parse_args(argv)
    print(f"bench_identify: {cpu_name()}, pinned: {PINNED}; {args.arms} true arms per family, "
          f"factors U[0.75, 1.25], noise {100 * NOISE:g} % RMS, {RATE:g} Hz")
    ok = True
    rows = []
    first_true = {}
    for n, make in FAMILIES.items():
        nominal = make()
        traj = excitation_trajectory(nominal)
        errors, stds, fit_s, payload_errors = [], [], [], []
        for i in range(args.arms):
            rng = np.random.default_rng([args.seed, n, i])
            true = true_arm(nominal, rng)
            rec = measure(true, traj, rng)
            t0 = time.perf_counter()
            result = identify(nominal, rec)
            fit_s.append(time.perf_counter() - t0)
            errors.append(result.arm.stiffness / true.stiffness - 1.0)
            stds.append(result.stiffness_std / result.arm.stiffness)
            payload_errors.append(abs(result.arm.payload / true.payload - 1.0))
            if i == 0:
                first_true[n] = (nominal, true, result.arm)
        errors, stds = np.abs(np.array(errors)), np.array(stds)
        worst = float(errors.max())
        worst_payload = float(max(payload_errors))
        ok &= worst <= TOLERANCE and worst_payload <= PAYLOAD_TOLERANCE
        inside = np.all(errors <= TOLERANCE, axis=1) & (np.array(payload_errors)
                                                         <= PAYLOAD_TOLERANCE)
        rows.append((n, traj.duration, worst, float(errors.mean()), float(stds.mean()),
                     worst_payload, float(np.median(fit_s)), int(np.sum(inside))))
    print(f"{'n':>2} {'arm time':>9} {'worst |dk/k|':>13} {'mean |dk/k|':>12} "
          f"{'mean std/k':>11} {'worst |dm/m|':>13} {'fit':>7} {'arms in bounds':>15}")
    for n, dur, worst, mean, std, worst_payload, fit, inside in rows:
        print(f"{n:>2} {dur:8.1f}s {100 * worst:12.2f}% {100 * mean:11.2f}% {100 * std:10.2f}% "
              f"{100 * worst_payload:12.2f}% {fit:6.2f}s {inside:>9}/{args.arms}")
    print(f"every k_i within {100 * TOLERANCE:g} % and the payload within "
          f"{100 * PAYLOAD_TOLERANCE:g} % on every true arm: {'yes' if ok else 'NO'}")
    if args.plans > 0:
        pso = PsoSettings(particles=30, iterations=20, polish_iterations=20)
        print(f"\nplans on the true arm: {args.plans} development requests (seed "
              f"{DEVELOPMENT_SEED}) per family, PSO {pso.particles} x {pso.iterations} + polish "
              f"{pso.polish_iterations}, judged on the damped true arm (coupled, 0.1 ms)")
        print(f"{'n':>2} {'nominal':>9} {'identified':>11} {'true':>7} {'ident/true':>11}")
        for n, (nominal, true, identified) in first_true.items():
            # drawn for the true arm: it carries the payload, so its motor limits are the
            # tightest of the three (a request it cannot move is drawn again)
            requests = general_requests(true, args.plans, DEVELOPMENT_SEED)
            undamped_true = dataclasses.replace(true, damping_ratios=None)
            planners = {name: Planner(arm, model=None, pso=pso) for name, arm in
                        (("nominal", nominal), ("identified", identified),
                         ("true", undamped_true))}
            t0 = time.perf_counter()
            s = suppression_on(true, planners, requests)
            share = s["identified"] / s["true"]
            ok &= share >= 0.95
            factors = np.round(true.stiffness / nominal.stiffness, 3).tolist()
            print(f"{n:>2} {100 * s['nominal']:8.1f}% {100 * s['identified']:10.1f}% "
                  f"{100 * s['true']:6.1f}% {100 * share:10.1f}%   (true k / nominal k "
                  f"{factors}; {time.perf_counter() - t0:.0f} s)", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
