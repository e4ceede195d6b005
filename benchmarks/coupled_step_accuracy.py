"""Accuracy of the coupled model's RK4 at the steps the project uses: prints, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/coupled_step_accuracy.py

1. Free vibration: the default arm straight at rest, links deflected by (0.01, -0.02, 0.03)
   rad, nothing commanded (the set-up of
   test_coupled.test_free_vibration_at_the_simulators_default_step); the largest relative
   change over 2 s of the coupled energy (which this motion conserves) at 1 ms and at the
   simulator's 0.1 ms.
2. The batched coupled objective (coupled_objective_batch) at 2 ms (its default) and 4 ms
   (the PSO polish's coupled_dt) against simulate() at 0.1 ms, on the QC of the spec's goal
   (1.5, -1, 2) and on the test's four perturbed via-point sets (seed 7).
Figures quoted in docs/physics.md.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import coupled_objective_batch, simulate  # noqa: E402
from flexarm_planner.physics.reference import coupled_energy  # noqa: E402
from flexarm_planner.physics.trajectory import Trajectory, rest_state  # noqa: E402
from flexarm_planner.planning.qc import via_point_coefficients, x0_via_points  # noqa: E402
from flexarm_sim.simulator import CoupledSimulator  # noqa: E402


def main() -> int:
    arm = default_arm()
    theta0, delta0 = np.zeros(arm.n), np.array([0.01, -0.02, 0.03])
    for dt in (1e-3, 1e-4):
        sim = CoupledSimulator(arm, dt=dt, initial_positions=theta0)
        sim.phi = theta0 + delta0
        E0 = float(coupled_energy(arm, sim.phi, sim.phi_rate, theta0))
        per, drift = int(round(0.01 / dt)), 0.0
        for _ in range(200):  # 2 s in 10 ms chunks
            sim.step(per)
            E = float(coupled_energy(arm, sim.phi, sim.phi_rate, theta0))
            drift = max(drift, abs(E - E0) / E0)
        print(f"RK4 step {dt:g} s: largest relative energy drift over 2 s {drift:.3g}")
    s, g = rest_state([0.0, 0.0, 0.0]), rest_state([1.5, -1.0, 2.0])
    x0 = x0_via_points(s, g, 1.0)
    via = x0 + np.random.default_rng(7).normal(scale=[0.05, 0.15, 1.0], size=(4,) + x0.shape)
    via[0] = x0
    times, coeffs = via_point_coefficients(s, g, via, 1.0)
    knots = np.concatenate([np.broadcast_to(s, (4, 1, 3, 3)), via,
                            np.broadcast_to(g, (4, 1, 3, 3))], axis=1)
    ref = np.array([simulate(arm, Trajectory(times, k), dt=1e-4).J for k in knots])
    for dt in (2e-3, 4e-3):
        err = np.abs(coupled_objective_batch(arm, times, coeffs, dt) / ref - 1.0)
        print(f"coupled_objective_batch at {dt * 1e3:g} ms vs simulate at 0.1 ms: relative J "
              f"error QC {err[0]:.2g}, largest of 4 {err.max():.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
