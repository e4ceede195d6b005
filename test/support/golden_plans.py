"""Plans recorded before the package restructuring (issue 12), and the requests that make them.

``python test/support/golden_plans.py`` rewrites ``test/data/golden_plans.json``; the test
``test_golden_plans.py`` replans every request and compares ``PlanResult.to_dict()`` (minus the
planning time) with the recorded values (:func:`plan_differences`): every key, string, flag and
count exactly, every float to :data:`RTOL` / :data:`ATOL`.  Bit identity holds only on the CPU
that recorded the file: numba compiles the kernels for the host's instruction set, and on
another CPU (an AMD EPYC against the recording machine, 2026-12-21) the same code gave knots
up to 3.6e-9 rad and J 7.5e-10 (relative) apart.  Any change of logic moves a plan by orders of
magnitude more.  To check a pure refactoring bit for bit, rerun this script on the same machine
before and after and compare the two files.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_plans.json"

#: (method, start, goal, duration, seed): paper-domain goals, a goal on a joint limit, a move
#: from a non-zero start (inside the general model's domain: network and online refinement), a
#: 3 s move (outside it: the seeded short PSO), a zero motion.
REQUESTS = [
    ("qc", [0.0, 0.0, 0.0], [1.0, 0.5, -1.0], 1.0, 0),
    ("qc", [0.3, -0.2, 0.1], [1.2, 0.9, -1.4], 1.2, 0),
    ("bpnn", [0.0, 0.0, 0.0], [1.0, 0.5, -1.0], 1.0, 0),
    ("bpnn", [0.0, 0.0, 0.0], [-0.7, 1.3, 0.4], 1.0, 0),
    ("bpnn", [0.0, 0.0, 0.0], [2.356194490192345, -0.5, 1.0], 1.0, 0),
    ("bpnn", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1.0, 0),
    ("bpnn", [0.3, -0.2, 0.1], [1.2, 0.9, -1.4], 1.2, 3),
    ("bpnn", [0.3, -0.2, 0.1], [1.2, 0.9, -1.4], 3.0, 3),
    ("pso", [0.0, 0.0, 0.0], [1.0, 0.5, -1.0], 1.0, 5),
]

#: what a recorded float may differ by on another CPU (relative, and absolute: rad, rad/s, J)
RTOL = 1e-6
ATOL = 1e-7

#: small searches so that the test stays quick (the code path is the default's)
PSO = dict(particles=12, iterations=6, polish_iterations=4)
FALLBACK = dict(particles=8, iterations=4, polish_iterations=3)


def plan_all(planner) -> list[dict]:
    out = []
    for method, start, goal, duration, seed in REQUESTS:
        d = planner.plan(start, goal, duration=duration, method=method, seed=seed).to_dict()
        d.pop("planning_time")
        out.append(d)
    return out


def plan_differences(new, old, path: str = "plan") -> list[str]:
    """Where ``new`` and ``old`` (JSON trees of plans) differ beyond float rounding: one line
    per differing leaf; [] when they match (floats within RTOL / ATOL, the rest exactly)."""
    if isinstance(old, dict) and isinstance(new, dict):
        if new.keys() != old.keys():
            return [f"{path}: keys {sorted(new)} != {sorted(old)}"]
        return [d for k in old for d in plan_differences(new[k], old[k], f"{path}.{k}")]
    if isinstance(old, list) and isinstance(new, list):
        if len(new) != len(old):
            return [f"{path}: {len(new)} items != {len(old)}"]
        return [d for i, (a, b) in enumerate(zip(new, old))
                for d in plan_differences(a, b, f"{path}[{i}]")]
    if isinstance(old, float) and isinstance(new, float):
        ok = abs(new - old) <= ATOL + RTOL * abs(old) or new == old  # == for inf
        return [] if ok else [f"{path}: {new!r} != {old!r}"]
    return [] if new == old and type(new) is type(old) else [f"{path}: {new!r} != {old!r}"]


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    from flexarm_planner.physics.arm import load_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.planning.pso import PsoSettings

    arm = load_arm(ROOT / "config" / "arm.yaml")
    planner = Planner(arm, model=ROOT / "models" / "default.npz", pso=PsoSettings(**PSO),
                      fallback_pso=PsoSettings(**FALLBACK))
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(plan_all(planner), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
