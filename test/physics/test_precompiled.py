"""The ahead-of-time copies of the online kernels (flexarm_planner.physics.precompiled): the
setup builds them for these sources, they compute what numba's copies compute on the planner's
own calls, a call of any other type goes to numba, a stale or broken extension is not used,
and the copies release the GIL as ``nogil`` does."""
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.physics import kernels, precompiled
from flexarm_planner.physics.arm import ArmArrays, default_arm
from flexarm_planner.physics.kernel_types import BlendedCost, ScoreBuffers
from flexarm_planner.physics.precompiled import (ArgSpec, ExtensionStatus, OnlineKernel,
                                                 load_extension, redundant, signature_matcher)
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning.band import RobustnessBand
from flexarm_planner.resources import default_model_path

ARM = default_arm()
REPO = Path(__file__).resolve().parents[2]


def test_the_setup_built_the_extension_for_these_sources():
    """`make venv` (tools/compile_kernels.py) builds it; a plan of this checkout runs it."""
    assert precompiled.STATUS is ExtensionStatus.LOADED, precompiled.summary()
    for name in precompiled.ONLINE_KERNELS:
        k = getattr(precompiled, name)
        assert isinstance(k, OnlineKernel) and k.jit is getattr(kernels, name)
        assert k.compiled >= 1, f"{name} has no ahead-of-time signature"


def test_the_source_hash_covers_every_kernel_module():
    """The extension is stale when any module of the kernels package changes (or the modules
    of the NamedTuples they take: their field order is what the extension unboxes)."""
    sources = set(precompiled._SOURCES)
    assert set(Path(kernels.__file__).parent.glob("*.py")) <= sources
    assert Path(sys.modules[ArmArrays.__module__].__file__) in sources


@pytest.fixture(scope="module")
def recorded_calls():
    """Every online kernel call a few plans make (qc; bpnn inside and outside the model's
    domain and with a robustness band, both refinements; pso), with copies of the arguments
    as they went in."""
    calls = []
    original = OnlineKernel.__call__

    def recording(self, *args):
        calls.append((self, tuple(_copy_like(a) for a in args)))
        return original(self, *args)

    OnlineKernel.__call__ = recording
    try:
        tiny = PsoSettings(particles=4, iterations=2, polish_iterations=2)
        for refine_model in ("linearized", "paper"):
            p = Planner(ARM, model=default_model_path(), pso=tiny, fallback_pso=tiny,
                        refine_model=refine_model)
            p.plan([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn")
            p.plan([0.0, 0.0, 0.0], [1.0, 0.5, -1.0], 1.0, "bpnn")
            p.plan([0.0, 0.0, 0.0], [1.0, 0.5, -1.0], 3.0, "bpnn", seed=1)  # outside: short PSO
            # a robustness band: its refinement sums the arms' systems and solves them itself
            p.plan([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, "bpnn",
                   band=RobustnessBand(0.1, stiffness_samples=3))
        p.plan([0.2, 0.1, 0.0], [0.9, -0.6, 0.4], 1.1, "qc")
        p.plan([0.0, 0.0, 0.0], [0.7, 0.2, -0.5], 0.8, "pso", seed=2)
    finally:
        OnlineKernel.__call__ = original
    return calls


def test_each_compiled_copy_computes_what_numba_computes(recorded_calls):
    """Every ahead-of-time signature is exercised by the plans and writes the same outputs as
    the numba dispatcher given the same inputs (bit for bit on the development machine; the
    bound allows for a last-bit difference of code generation)."""
    exercised = set()
    for kernel, args in recorded_calls:
        for i, (matches, fn) in enumerate(kernel.variants):
            if not matches(args):
                continue
            exercised.add((kernel.name, i))
            a_aot = [_copy_like(a) for a in args]
            a_jit = [_copy_like(a) for a in args]
            fn(*a_aot)
            kernel.jit(*a_jit)
            for x, y in zip(_arrays(a_aot), _arrays(a_jit)):
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-300,
                                           err_msg=f"{kernel.name} signature {i}")
            break
    compiled = {(name, i) for name in precompiled.ONLINE_KERNELS
                for i in range(getattr(precompiled, name).compiled)}
    assert compiled - exercised == set(), "signatures no recorded plan call matched"


def _copy_like(a):
    """A copy of an array argument as it was passed, read-only flag included (numba types a
    read-only array apart, and the call check reads the flag), a NamedTuple's field by field;
    other arguments as they are."""
    if isinstance(a, tuple) and hasattr(a, "_fields"):
        return type(a)(*map(_copy_like, a))
    if not isinstance(a, np.ndarray):
        return a
    copy = a.copy()
    copy.flags.writeable = a.flags.writeable
    return copy


def _arrays(args):
    """The arrays among ``args``, those inside NamedTuples included, in order."""
    for a in args:
        if isinstance(a, np.ndarray):
            yield a
        elif isinstance(a, tuple):
            yield from _arrays(a)


def test_the_planners_calls_run_the_compiled_copies(recorded_calls):
    """No call of the recorded plans falls through to numba: a fresh process never loads
    numba's compiler for a plan."""
    missed = {k.name for k, args in recorded_calls
              if not any(m(args) for m, _ in k.variants)}
    assert missed == set()


def _spy_kernel(specs):
    seen = []
    k = OnlineKernel("spy", [(signature_matcher(specs), lambda *a: seen.append("aot"))],
                     jit=lambda *a: seen.append("jit"))
    return k, seen


ARRAY_2D = ArgSpec("array", "float64", 2, True)
ARRAY_1D = ArgSpec("array", "float64", 1, True)


@pytest.mark.parametrize("arg, route", [
    (np.zeros((2, 3)), "aot"),
    (np.zeros((2, 3), dtype=np.float32), "jit"),          # another dtype
    (np.zeros(6), "jit"),                                 # another number of dimensions
    (np.zeros((3, 2)).T, "jit"),                          # not C-contiguous
    (np.zeros((2, 3))[:, ::2], "jit"),                    # strided
    ([[0.0, 0.0]], "jit"),                                # not an array
    (np.frombuffer(bytearray(56), np.float64, 6, 1).reshape(2, 3), "jit"),  # misaligned
    (np.zeros((2, 3)).view(np.matrix), "jit"),            # a subclass
    (np.zeros((2, 3), dtype=">f8"), "jit"),               # another byte order
])
def test_an_array_of_another_type_goes_to_numba(arg, route):
    k, seen = _spy_kernel([ARRAY_2D, ArgSpec("float"), ArgSpec("int")])
    k(arg, 1.0, 2)
    assert seen == [route]


def test_an_output_must_be_writable_an_input_need_not():
    ro = np.zeros((2, 3))
    ro.flags.writeable = False
    k, seen = _spy_kernel([ARRAY_2D])
    k(ro)
    assert seen == ["jit"]
    k, seen = _spy_kernel([ArgSpec("array", "float64", 2, False)])
    k(ro)
    k(np.zeros((2, 3)))
    assert seen == ["aot", "aot"]


@pytest.mark.parametrize("args, route", [
    ((1.0, 2), "aot"), ((np.float64(1.0), np.int64(2)), "aot"),
    ((1, 2), "jit"),            # an int where float64 is compiled: numba types it int64
    ((1.0, 2.0), "jit"),        # a float where int64 is compiled
    ((np.float32(1.0), 2), "jit"), ((1.0, True), "jit"),
    ((1.0,), "jit"), ((1.0, 2, 3), "jit"),
])
def test_scalars_must_have_the_compiled_type_and_count(args, route):
    k, seen = _spy_kernel([ArgSpec("float"), ArgSpec("int")])
    k(*args)
    assert seen == [route]


def test_the_arm_must_be_the_arms_arrays():
    k, seen = _spy_kernel([ArgSpec("arm")])
    k(ARM.arrays())
    k(ARM.arrays())  # verified once, then by identity
    k(tuple(ARM.arrays()))
    k(ARM.arrays()._replace(l=np.asarray(ARM.lengths, dtype=np.float32)))
    assert seen == ["aot", "aot", "jit", "jit"]


def test_a_named_tuple_must_be_its_class_with_every_field_of_its_type():
    k, seen = _spy_kernel([ArgSpec("tuple", "BlendedCost",
                                   fields=(ArgSpec("float"),) * 2 + (ArgSpec("int"),) * 2
                                   + (ArgSpec("float"),))])
    k(BlendedCost(0.6, 1.0, 3, 2, 2.0))
    k(BlendedCost(0.6, np.float64(1.0), 3, np.int64(2), 2.0))
    k((0.6, 1.0, 3, 2, 2.0))                      # a plain tuple
    k(BlendedCost(0.6, 1.0, 3.0, 2, 2.0))         # a float where an int is compiled
    k(BlendedCost(1, 1.0, 3, 2, 2.0))             # an int where a float is compiled
    assert seen == ["aot", "aot", "jit", "jit", "jit"]
    k, seen = _spy_kernel([ArgSpec("tuple", "ScoreBuffers", fields=(ARRAY_1D,) * 4)])
    ro = np.zeros(2)
    ro.flags.writeable = False
    k(ScoreBuffers(*(np.zeros(2) for _ in range(4))))
    k(ScoreBuffers(np.zeros(2), np.zeros(2), np.zeros(2), ro))  # an output must be writable
    k(ScoreBuffers(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros((2, 1))))
    assert seen == ["aot", "jit", "jit"]


def test_argspec_of_numba_types():
    import numba

    assert ArgSpec.of(numba.typeof(np.zeros((2, 3)))) == ArgSpec("array", "float64", 2, True)
    assert ArgSpec.of(numba.typeof(1.0)) == ArgSpec("float")
    assert ArgSpec.of(numba.typeof(3)) == ArgSpec("int")
    assert ArgSpec.of(numba.typeof(ARM.arrays())) == ArgSpec("arm")
    assert ArgSpec.of(numba.typeof(BlendedCost(0.6, 1.0, 3, 2, 2.0))) == ArgSpec(
        "tuple", "BlendedCost", fields=(ArgSpec("float"), ArgSpec("float"), ArgSpec("int"),
                                        ArgSpec("int"), ArgSpec("float")))
    buffers = ScoreBuffers(np.zeros(2), np.zeros(2), np.zeros((2, 3, 3, 3)), np.zeros((2, 2, 3, 6)))
    assert ArgSpec.of(numba.typeof(buffers)) == ArgSpec(
        "tuple", "ScoreBuffers", fields=(ARRAY_1D, ARRAY_1D, ArgSpec("array", "float64", 4, True),
                                         ArgSpec("array", "float64", 4, True)))
    spec = ArgSpec.of(numba.typeof(buffers))
    assert ArgSpec.from_json(json.loads(json.dumps(list(spec)))) == spec  # as the manifest
    with pytest.raises(ValueError, match="only C-contiguous"):
        ArgSpec.of(numba.typeof(np.zeros((3, 2)).T))
    with pytest.raises(ValueError, match="not compiled ahead of time"):
        ArgSpec.of(numba.typeof(1j))
    with pytest.raises(ValueError, match="not compiled ahead of time"):
        ArgSpec.of(numba.typeof(ArgSpec("float")))  # a NamedTuple no kernel takes


def test_a_signature_served_by_a_more_read_only_one_is_not_compiled():
    """(read-only in, writable out) serves (writable in, writable out); not the reverse, and
    not a signature of another dtype or dimension."""
    ro, rw = ArgSpec("array", "float64", 2, False), ArgSpec("array", "float64", 2, True)
    f32 = ArgSpec("array", "float32", 2, False)
    assert redundant([rw, rw], [[ro, rw], [rw, rw]])
    assert not redundant([ro, rw], [[ro, rw], [rw, rw]])
    assert not redundant([rw, rw], [[f32, rw], [rw, rw]])
    assert not redundant([rw, rw], [[ro], [rw, rw]])
    assert not redundant([ro, ro], [[ro, rw], [rw, ro]])  # neither serves a read-only output
    # a NamedTuple's fields compare as arguments do
    t_ro, t_rw = (ArgSpec("tuple", "ScoreBuffers", fields=(x,) * 4) for x in (ro, rw))
    assert redundant([t_rw], [[t_ro], [t_rw]]) and not redundant([t_ro], [[t_ro], [t_rw]])
    assert not redundant([t_rw], [[ArgSpec("tuple", "CoupledHistory", fields=(ro,) * 4)],
                                  [t_rw]])


@pytest.fixture
def copied_extension(tmp_path):
    so = tmp_path / precompiled.extension_path().name
    manifest = tmp_path / precompiled.manifest_path().name
    shutil.copy(precompiled.extension_path(), so)
    shutil.copy(precompiled.manifest_path(), manifest)
    return so, manifest


def test_a_stale_extension_is_not_used(copied_extension):
    so, manifest = copied_extension
    meta = json.loads(manifest.read_text())
    meta["source_hash"] = "0" * 64  # built from other sources
    manifest.write_text(json.dumps(meta))
    status, detail, variants = load_extension(so, manifest)
    assert status is ExtensionStatus.STALE and variants == {}
    assert "other kernel sources" in detail


def test_an_extension_built_for_another_cpu_is_not_used(copied_extension):
    """Compiled for the host CPU: a tree copied to another machine falls back to numba
    instead of risking an illegal instruction."""
    so, manifest = copied_extension
    meta = json.loads(manifest.read_text())
    assert meta["cpu"] == precompiled.cpu_signature()
    meta["cpu"] = "f" * 64
    manifest.write_text(json.dumps(meta))
    status, detail, variants = load_extension(so, manifest)
    assert status is ExtensionStatus.STALE and variants == {}
    assert "another CPU" in detail


def test_a_missing_or_broken_extension_is_not_used(copied_extension, tmp_path):
    so, manifest = copied_extension
    status, detail, variants = load_extension(tmp_path / "none.so", manifest)
    assert status is ExtensionStatus.MISSING and variants == {}
    assert "compile_kernels.py builds it" in detail
    manifest.write_text("{not json")
    assert load_extension(so, manifest)[0] is ExtensionStatus.BROKEN
    # a manifest naming a function the extension lacks (the extension of this process:
    # importing it again from its path gives the module already loaded)
    manifest.write_text(json.dumps({"source_hash": precompiled.source_hash(),
                                    "cpu": precompiled.cpu_signature(),
                                    "exports": [{"kernel": "x0_kernel", "symbol": "nothing",
                                                 "args": [["float", "", 0, False]]}]}))
    status, detail, variants = load_extension(precompiled.extension_path(), manifest)
    assert status is ExtensionStatus.BROKEN and "nothing" in detail and variants == {}
    # not a shared library at all
    junk = tmp_path / so.name
    junk.write_bytes(b"not an ELF file")
    status, detail, _ = load_extension(junk, manifest)
    assert status is ExtensionStatus.BROKEN and so.name in detail


def test_the_environment_switch_turns_it_off(copied_extension, monkeypatch):
    monkeypatch.setenv(precompiled.DISABLE_ENV, "0")
    status, detail, variants = load_extension(*copied_extension)
    assert status is ExtensionStatus.DISABLED and variants == {}
    assert detail == "FLEXARM_PRECOMPILED=0"


def test_the_compiled_copies_release_the_gil():
    """While a thread runs a long compiled objective (a big PSO-like batch through the
    ahead-of-time copy), this thread keeps running: its longest pause is far below the
    kernel's duration (a copy that held the GIL would stop it for all of it)."""
    q = qc_trajectory(rest_state([0.0, 0.0, 0.0]), rest_state([1.0, 0.5, -1.0]), 1.0)
    batch = np.repeat(q.coefficients[None], 3000, axis=0)
    t = time.perf_counter()
    objective_batch(ARM, q.knot_times, batch, 1e-3)
    alone = time.perf_counter() - t
    assert alone > 0.05, "the batch is too short to tell"
    done = threading.Event()

    def run():
        objective_batch(ARM, q.knot_times, batch, 1e-3)
        done.set()

    worker = threading.Thread(target=run)
    last, longest = time.perf_counter(), 0.0
    worker.start()
    while not done.is_set():
        now = time.perf_counter()
        longest, last = max(longest, now - last), now
    worker.join()
    assert longest < 0.5 * alone, f"paused {longest:.3f} s of a {alone:.3f} s kernel"


def test_plans_in_parallel_threads_equal_the_sequential_ones():
    """The node plans in several threads at once; the copies release the GIL and share
    nothing (each call allocates its own scratch), so 4 threads planning 24 general requests
    give the plans one thread gives, bit for bit."""
    from concurrent.futures import ThreadPoolExecutor

    from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED, general_requests

    planner = Planner(ARM, model=default_model_path())
    starts, goals, durations = general_requests(ARM, 24, DEVELOPMENT_SEED)
    requests = list(zip(starts, goals, durations))

    def plan(r):
        return planner.plan(r[0], r[1], r[2], "bpnn").trajectory.knots

    sequential = [plan(r) for r in requests]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(plan, requests * 2))
    for i, knots in enumerate(parallel):
        np.testing.assert_array_equal(knots, sequential[i % len(requests)])


def test_a_plan_in_a_fresh_process_never_imports_numba():
    """With the extension, planning (bpnn, general request) needs neither numba nor its
    compiler: the process never imports it (its import alone is 0.25-0.4 s)."""
    code = ("import sys\n"
            "from flexarm_planner.physics.arm import default_arm\n"
            "from flexarm_planner.planning.planner import Planner\n"
            "from flexarm_planner.resources import default_model_path\n"
            "p = Planner(default_arm(), model=default_model_path())\n"
            "r = p.plan([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, 'bpnn')\n"
            "q = p.plan([0.3, 0.5, -0.3], [1.0, -0.4, 0.9], 1.3, 'qc')\n"
            "print(int(r.fallback), 'numba' in sys.modules, 'numba.core' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert out.stdout.split() == ["0", "False", "False"], out.stdout + out.stderr


def test_a_kernel_numba_must_serve_imports_it_on_first_use():
    """A call no compiled copy serves (float64 exemplar keys; the model's are float32, the
    type compiled ahead) goes to numba's copy and gives the compiled copy's answer."""
    keys = np.random.default_rng(0).normal(size=(50, 4))
    q = keys[7] + 1e-3
    out_aot, out_jit = np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64)
    precompiled.nearest_rows_kernel(keys.astype(np.float32), q, out_aot)
    precompiled.nearest_rows_kernel(keys, q, out_jit)  # float64 keys: numba's copy
    assert out_aot[0] == out_jit[0] == 7
    np.testing.assert_array_equal(out_aot, out_jit)


def test_an_error_inside_a_compiled_copy_raises_as_numbas_does():
    """X0 of a zero-length motion divides by zero: both copies raise ZeroDivisionError (the
    extension's wrapper takes the GIL back to raise), and the process goes on."""
    start, goal = np.zeros((3, 3)), np.ones((3, 3))
    start.flags.writeable = goal.flags.writeable = False
    kernel = precompiled.x0_kernel
    matches, compiled = kernel.variants[0]
    assert matches((start, goal, 0.0, np.empty((3, 3, 3))))
    for fn in (compiled, kernel.jit):
        with pytest.raises(ZeroDivisionError, match="division by zero"):
            fn(start, goal, 0.0, np.empty((3, 3, 3)))
    out = np.empty((3, 3, 3))
    kernel(start, goal, 1.0, out)
    assert np.all(np.isfinite(out))
