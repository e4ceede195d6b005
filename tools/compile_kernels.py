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

Then it compiles the kernels a plan calls (``physics.precompiled.ONLINE_KERNELS``) once more,
ahead of time, for exactly the argument types that warm-up passed them, into one CPython
extension in numba's cache folder with its manifest (``physics/precompiled.py`` says why: a
fresh process plans without loading numba's compiler). The wrappers release the GIL, as the
kernels' ``nogil`` does.

    .venv/bin/python tools/compile_kernels.py      # prints what it compiled and how long
    .venv/bin/python tools/compile_kernels.py --no-extension   # numba's cache only
    .venv/bin/python tools/compile_kernels.py --force-extension  # rebuild it even if current

A kernel whose source changed since is recompiled by numba itself on its next call; this
script only moves that cost earlier. An extension built from other sources is not used (its
manifest's hash differs) until this script runs again.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# The warm-up below must record numba's own signatures, not run a previous extension's copies.
os.environ["FLEXARM_PRECOMPILED"] = "0"

import llvmlite.binding  # noqa: E402

import numpy as np  # noqa: E402

from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.physics import kernels, precompiled  # noqa: E402
from flexarm_planner.physics.coupled import simulate  # noqa: E402
from flexarm_planner.physics.trajectory import rest_state  # noqa: E402
from flexarm_planner.physics.vibration import paper_response  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.planning.qc import qc_trajectory  # noqa: E402
from flexarm_planner.resources import default_model_path  # noqa: E402
from flexarm_sim.simulator import CoupledSimulator  # noqa: E402


def _same_exports(a: list, b: list) -> bool:
    def key(exports):
        return sorted((e["kernel"], json.dumps(e["args"])) for e in exports)

    return key(a) == key(b)


def up_to_date(manifest: dict) -> bool:
    """Whether the extension on disk was built from these sources for these signatures."""
    try:
        old = json.loads(precompiled.manifest_path().read_text())
    except (OSError, ValueError):
        return False
    return (precompiled.extension_path().is_file()
            and old.get("source_hash") == manifest["source_hash"]
            and old.get("cpu") == manifest["cpu"]
            and _same_exports(old.get("exports", []), manifest["exports"]))


def build_extension(force: bool = False) -> tuple[int, bool]:
    """Compile ``precompiled.ONLINE_KERNELS`` for the signatures numba holds for them now (after
    the warm-up) into the extension, unless the one on disk is up to date (same sources, CPU
    and signatures) and not ``force``: (signatures, whether it compiled)."""
    import warnings

    with warnings.catch_warnings():  # numba.pycc is deprecated (no replacement yet in 0.68)
        warnings.simplefilter("ignore")
        from numba.pycc import CC, compiler as pycc_compiler

    # pycc compiles every export with one default Flags (its wrappers keep the GIL, its error
    # model is numba's default): give them the kernels' own njit options, parsed as numba's JIT
    # parses them (nogil -> release_gil, ...), which requires the kernels to share them.
    dispatchers = [getattr(kernels, name) for name in precompiled.ONLINE_KERNELS]
    options = dispatchers[0].targetoptions
    differing = [d.__name__ for d in dispatchers if d.targetoptions != options]
    if differing:
        raise RuntimeError(f"kernels {differing} have other njit options than {options}: one "
                           "extension compiles them all with the same")

    class KernelFlags(pycc_compiler.Flags):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            dispatchers[0].targetdescr.options.parse_as_flags(self, options)

    pycc_compiler.Flags = KernelFlags
    exports = []
    cc = CC(precompiled.EXTENSION_NAME)
    cc.target_cpu = llvmlite.binding.get_host_cpu_name()  # built where it runs, as numba's JIT
    cc.verbose = False
    for name, dispatcher in zip(precompiled.ONLINE_KERNELS, dispatchers):
        specs = {}
        for sig in dispatcher.nopython_signatures:
            try:
                specs[sig] = [precompiled.ArgSpec.of(t) for t in sig.args]
            except ValueError as exc:
                print(f"[compile_kernels] {name}: not ahead of time ({exc})", file=sys.stderr)
        needed = [sig for sig in specs if not precompiled.redundant(specs[sig], specs.values())]
        for i, sig in enumerate(needed):
            symbol = f"{name}_{i}"
            cc.export(symbol, sig)(dispatcher.py_func)
            exports.append({"kernel": name, "symbol": symbol,
                            "args": [list(a) for a in specs[sig]], "signature": str(sig)})
    manifest = {"source_hash": precompiled.source_hash(), "target_cpu": cc.target_cpu,
                "cpu": precompiled.cpu_signature(), "exports": exports}
    if not force and up_to_date(manifest):
        return len(exports), False
    target = precompiled.extension_path()
    target.parent.mkdir(parents=True, exist_ok=True)
    # built beside the target and renamed over it: a process that has the old file loaded
    # keeps its inode (copying over it would truncate a mapped library under that process)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".online_kernels-") as tmp:
        cc.output_dir = tmp
        cc.compile()
        precompiled.manifest_path().unlink(missing_ok=True)  # no manifest: never half-used
        os.replace(Path(tmp) / target.name, target)
    tmp_manifest = precompiled.manifest_path().with_suffix(".json.tmp")
    tmp_manifest.write_text(json.dumps(manifest, indent=1))
    tmp_manifest.replace(precompiled.manifest_path())
    return len(exports), True


def main(argv=None) -> int:
    # the variable set at the top, before the project's modules loaded the extension
    assert precompiled.STATUS is precompiled.ExtensionStatus.DISABLED, precompiled.summary()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-extension", action="store_true",
                        help="fill numba's cache only; do not build the ahead-of-time extension")
    parser.add_argument("--force-extension", action="store_true",
                        help="rebuild the extension even when it is up to date")
    args = parser.parse_args(argv)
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

    def evaluation_measures():
        # what `flexarm evaluate` (and its tests) measure of every plan: the recorded paper
        # response and coupled simulation and their metrics (end-effector positions), for a
        # plain quintic and for a planned trajectory, whose arrays a kernel may see with other
        # flags; run in a spawned worker they would otherwise compile there at first use
        trajectories = [qc, planner.plan(np.zeros(arm.n), np.full(arm.n, 0.2), 0.5,
                                         "bpnn" if model is not None else "qc").trajectory]
        for traj in trajectories:
            paper_response(arm, traj, dt=1e-3, t_after=0.1).metrics()
            simulate(arm, traj, dt=1e-4, t_after=0.1, record_every=10).metrics()

    timed("evaluation measures (recorded paper and coupled responses)", evaluation_measures)

    def simulator_steps():
        sim = CoupledSimulator(arm)
        sim.set_trajectory(qc, start_time=0.0)
        sim.step(10)

    timed("simulator steps", simulator_steps)
    if not args.no_extension:
        count = []
        try:
            timed("ahead-of-time extension of the online kernels",
                  lambda: count.append(build_extension(args.force_extension)))
        except Exception as exc:  # noqa: BLE001 - numba's copies serve every call without it
            print(f"[compile_kernels] the ahead-of-time extension was not built ({exc!r}): "
                  "plans use numba's copies, a fresh process's first plan loads them (about "
                  "a second)", file=sys.stderr)
        else:
            done = "compiled" if count[0][1] else "up to date (same sources and signatures)"
            print(f"[compile_kernels] {count[0][0]} signatures {done}: "
                  f"{precompiled.extension_path()}", file=sys.stderr)
    print(f"[compile_kernels] kernels compiled or loaded in {time.perf_counter() - t_all:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
