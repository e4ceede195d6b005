"""Compile the numba kernels into their on-disk cache (run by tools/setup_env.sh).

numba compiles a kernel the first time a process calls it with a given argument type and
keeps the machine code in ``__pycache__`` beside the source (``cache=True``); every later
process loads it in about a second. Without this step that first compile, about 40 s for the
qc and bpnn paths alone on a 2-core machine, lands on whoever plans first: the planner node's
start-up warm-up, the first `flexarm plan`, or the first tests of a fresh clone. Here it is
paid once at install, through the same calls the programs make (numba keys the cache by
argument types, read-only arrays included):

- the planner's own warm-up (qc, pso, bpnn; the paper and the linearised refinement);
- the coupled model: the simulator's RK4 step and the evaluation's recorded simulation.

    .venv/bin/python tools/compile_kernels.py      # prints what it compiled and how long

A kernel whose source changed since is recompiled by numba itself on its next call; this
script only moves that cost earlier.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_sim.simulator import CoupledSimulator  # noqa: E402


def main() -> int:
    arm = default_arm()
    t_all = time.perf_counter()

    def timed(label, fn):
        t = time.perf_counter()
        fn()
        print(f"[compile_kernels] {label}: {time.perf_counter() - t:.1f} s", file=sys.stderr,
              flush=True)

    model = default_model_path()
    if not Path(model).is_file():  # a tree without the shipped model: no bpnn paths to warm
        print(f"[compile_kernels] no model at {model}: bpnn kernels left to their first use",
              file=sys.stderr)
        model = None
    planner = Planner(arm, model=model)  # warm_up leaves bpnn out when there is no model
    timed("planner warm-up (linearised refinement, the default)", planner.warm_up)
    if model is not None:  # the other refinement's kernels serve bpnn plans only
        paper = Planner(arm, model=model, refine_model="paper")
        timed("planner warm-up bpnn (paper refinement and coupled guard)",
              lambda: paper.warm_up(["bpnn"]))
    qc = qc_trajectory(rest_state(np.zeros(arm.n)), rest_state(np.full(arm.n, 0.2)), 0.5)
    timed("coupled simulation (recorded)", lambda: simulate(arm, qc, t_after=0.1))

    def simulator_steps():
        sim = CoupledSimulator(arm)
        sim.set_trajectory(qc, start_time=0.0)
        sim.step(10)

    timed("simulator steps", simulator_steps)
    print(f"[compile_kernels] kernels compiled or loaded in {time.perf_counter() - t_all:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
