"""The planner's kernels, ahead-of-time compiled, so that a fresh process plans at once.

A numba kernel with ``cache=True`` is compiled once per machine, but every new process still
pays to load it: the first cached kernel sets up numba's compiler context (its type registries,
the BLAS check that imports scipy.linalg), and every further one unpickles its machine code.
So a first plan in a fresh process (``flexarm plan --local``) paid far more than the plan for
that reason alone (the figures: docs/physics.md, "Equations and where they are implemented").

The setup (``tools/compile_kernels.py``) therefore also compiles the kernels an online plan
calls, with numba's ahead-of-time compiler, into one CPython extension
(``physics/__pycache__/online_kernels.*.so``, with a manifest ``online_kernels.json`` of the
compiled argument types and the hash of the sources it was built from).  The source is the same:
:mod:`.kernels` stays the one implementation of every equation; this module only chooses, per
call, which compiled copy runs.

Each name exported here is an :class:`OnlineKernel`: called with arguments of exactly the
types one of its compiled signatures was built for (dtype, number of dimensions, C order,
alignment, writable where the kernel writes; float64 and int64 scalars; the arm's
:class:`ArmArrays`; the NamedTuples of :mod:`.kernel_types`, field by field),
it runs the extension's copy (which releases the GIL, as ``nogil`` does); called with anything
else it hands the call to the numba dispatcher, which compiles or loads a copy for those types
as before.  The check matters: the extension does not check types itself, and a mismatched
array would be read as the wrong memory.

When the extension is missing (a setup without a C compiler, a colcon install), stale (the
manifest's source hash differs from the sources', it was built by another numba or on a
machine with another CPU: :func:`cpu_signature`) or broken, or ``FLEXARM_PRECOMPILED=0`` is
set, every call goes to numba, and :data:`STATUS` says why.  Results are the same either way (test:
test/physics/test_precompiled.py compares both copies on the planner's inputs).

numba itself is imported only when a call goes to numba's copy (then :mod:`.kernels` is
imported, once) or when the build asks for :meth:`ArgSpec.of`: a process whose plans all run
the extension never loads numba, whose import alone is slow (docs/physics.md).
So the rest of the package calls every kernel through this module, also the ones never
compiled ahead of time (:data:`NUMBA_ONLY_KERNELS`).

No ROS imports; imports nothing of the project but :mod:`.kernels` (on first use),
:class:`ArmArrays` and :mod:`.kernel_types`.
"""
from __future__ import annotations

import enum
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from flexarm_planner.physics import kernel_types
from flexarm_planner.physics.arm import ArmArrays
from flexarm_planner.physics.kernel_types import KERNEL_TUPLES

__all__ = [
    "ExtensionStatus", "OnlineKernel", "ArgSpec", "STATUS", "STATUS_DETAIL", "EXTENSION_NAME",
    "DISABLE_ENV",
    "extension_path", "manifest_path", "source_hash", "cpu_signature", "summary",
    "load_extension",
    "signature_matcher", "redundant", "ONLINE_KERNELS",
    "quintic_kernel", "sample_kernel", "x0_kernel", "excursion_kernel", "rigid_batch_kernel",
    "paper_objective_kernel", "paper_objective_stiffness_kernel", "coupled_objective_kernel",
    "score_kernel", "motion_peaks_kernel", "gauss_newton_kernel", "linear_objective_kernel",
    "linear_objective_stiffness_kernel", "blended_gauss_newton_kernel",
    "band_normal_equations_kernel", "lm_solve_kernel",
    "nearest_rows_kernel", "NUMBA_ONLY_KERNELS",
    "KERNELS_MODULE", "paper_record_kernel", "positions_batch_kernel", "rk4_record",
    "damped_rk4_advance",
]

#: Set to "0" in the environment, every kernel call goes to numba (to compare, or to rule the
#: extension out); the build sets it so that its warm-up records numba's own signatures.
DISABLE_ENV = "FLEXARM_PRECOMPILED"

#: The extension module's name (its ``PyInit_`` symbol); its file sits in ``physics/__pycache__``.
EXTENSION_NAME = "online_kernels"

#: The kernels a plan calls (qc, pso, bpnn under both refinements): the ones compiled ahead of
#: time, for the argument types the planner's own warm-up passes them.
ONLINE_KERNELS = (
    "quintic_kernel", "sample_kernel", "x0_kernel", "excursion_kernel", "rigid_batch_kernel",
    "paper_objective_kernel", "paper_objective_stiffness_kernel", "coupled_objective_kernel",
    "score_kernel", "motion_peaks_kernel", "gauss_newton_kernel", "linear_objective_kernel",
    "linear_objective_stiffness_kernel", "blended_gauss_newton_kernel",
    "band_normal_equations_kernel", "lm_solve_kernel",
    "nearest_rows_kernel",
)

#: The kernels the package calls that are never compiled ahead of time (recording and
#: simulation kernels: not on a plan's path); through here so that importing the modules that
#: call them does not import numba.
NUMBA_ONLY_KERNELS = ("paper_record_kernel", "positions_batch_kernel", "rk4_record",
                      "damped_rk4_advance")

#: The module of numba's copies (imported on the first call that needs one).
KERNELS_MODULE = "flexarm_planner.physics.kernels"

#: The package of numba's copies: every module of it, and the modules of :class:`ArmArrays` and
#: of the other NamedTuples the kernels take, are hashed into the extension's manifest
#: (:func:`source_hash`).
_KERNELS_DIR = Path(__file__).with_name("kernels")
_SOURCES = tuple(sorted(_KERNELS_DIR.glob("*.py"))) + (
    Path(sys.modules[ArmArrays.__module__].__file__), Path(kernel_types.__file__))


class ExtensionStatus(enum.Enum):
    """Whether the ahead-of-time copies are in use (:data:`STATUS`)."""

    LOADED = "loaded"
    MISSING = "missing"    # never built here (no setup step, no C compiler)
    STALE = "stale"        # built from other sources, by another numba, or for another CPU
    BROKEN = "broken"      # present but did not import, or its manifest does not parse
    DISABLED = "disabled"  # FLEXARM_PRECOMPILED=0 in the environment (and while building it)


def extension_path() -> Path:
    """Where the setup writes the extension: the ``__pycache__`` folder beside this module."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return Path(__file__).parent / "__pycache__" / (EXTENSION_NAME + suffix)


def manifest_path() -> Path:
    """The extension's manifest (JSON: the sources' hash, the CPU's, the compiled signatures)."""
    return extension_path().with_name(EXTENSION_NAME + ".json")


def source_hash() -> str:
    """sha256 over the kernels' sources (every module of :mod:`.kernels`, the modules of
    :class:`ArmArrays` and :mod:`.kernel_types`) and numba's version file (found, not
    imported): what the extension must match."""
    spec = importlib.util.find_spec("numba")
    if spec is None or spec.origin is None:
        raise ImportError("numba is not installed")
    h = hashlib.sha256()
    for p in (Path(spec.origin).with_name("_version.py"),) + _SOURCES:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def cpu_signature() -> str:
    """A hash naming this machine's CPU model and instruction-set flags: the extension is
    compiled for the host CPU (as numba's JIT is), so a tree copied to another machine (an
    image built on a workstation, run on the robot's computer) must not run it.  From the
    first ``model name`` and ``flags`` lines of /proc/cpuinfo; "" where there is none (not
    Linux): then no extension is ever used, numba's copies serve every call."""
    lines: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key = line.split(":", 1)[0].strip()
                if key in ("model name", "flags") and key not in lines:
                    lines[key] = line.strip()
                if len(lines) == 2:
                    break
    except OSError:
        return ""
    if len(lines) < 2:
        return ""
    return hashlib.sha256(("\n".join((lines["model name"], lines["flags"]))).encode()).hexdigest()


class ArgSpec(NamedTuple):
    """One argument of a compiled signature, in the form the call check reads.

    kind: "array", "float" (float64), "int" (int64), "arm" (:class:`ArmArrays`) or "tuple" (a
    NamedTuple of :data:`~.kernel_types.KERNEL_TUPLES`); for arrays ``dtype`` (numpy name),
    ``ndim`` and ``writable`` (the kernel may write it); for a tuple ``dtype`` is its class's
    name and ``fields`` the spec of each field."""

    kind: str
    dtype: str = ""
    ndim: int = 0
    writable: bool = False
    fields: tuple = ()

    @classmethod
    def from_json(cls, a: Sequence) -> "ArgSpec":
        """The spec of one argument as the manifest stores it (``list(spec)``, in JSON)."""
        kind, dtype, ndim, writable, *rest = a
        fields = tuple(cls.from_json(f) for f in rest[0]) if rest else ()
        return cls(kind, dtype, ndim, writable, fields)

    @classmethod
    def of(cls, numba_type) -> "ArgSpec":
        """The spec of one argument type of a numba signature; raises ValueError for a type
        the check cannot verify (then that signature is not compiled ahead of time)."""
        # imported here: only the build reads numba's types (see the module docstring)
        import numba
        from numba.np import numpy_support

        if isinstance(numba_type, numba.types.Array):
            if numba_type.layout != "C":
                raise ValueError(f"only C-contiguous arrays are compiled ahead: {numba_type}")
            return cls("array", str(numpy_support.as_dtype(numba_type.dtype)),
                       numba_type.ndim, bool(numba_type.mutable))
        if numba_type == numba.types.float64:
            return cls("float")
        if numba_type == numba.types.int64:
            return cls("int")
        if isinstance(numba_type, numba.types.BaseNamedTuple):
            tuple_class = numba_type.instance_class
            if tuple_class is ArmArrays:
                return cls("arm")
            if KERNEL_TUPLES.get(tuple_class.__name__) is tuple_class:
                return cls("tuple", tuple_class.__name__,
                           fields=tuple(cls.of(t) for t in numba_type.types))
        raise ValueError(f"argument type {numba_type} is not compiled ahead of time")


def redundant(specs: Sequence[ArgSpec], others) -> bool:
    """Whether another signature among ``others`` serves every call that ``specs`` would: the
    same argument types, read-only wherever ``specs`` is.  numba types a read-only array
    apart from a writable one, but code compiled for a read-only argument never writes it, so
    it serves a writable one too; the build compiles only the signatures not redundant."""
    def serves(x, y):  # x of the other signature, y of ``specs``
        if x.kind == "tuple" or y.kind == "tuple":
            return (x.kind == y.kind and x.dtype == y.dtype and len(x.fields) == len(y.fields)
                    and all(map(serves, x.fields, y.fields)))
        return x._replace(writable=False) == y._replace(writable=False) and \
            (y.writable or not x.writable)

    return any(list(o) != list(specs) and len(o) == len(specs) and all(map(serves, o, specs))
               for o in others)


def signature_matcher(specs: Sequence[ArgSpec]) -> Callable[[tuple], bool]:
    """A check that a call's positional arguments (a tuple) have exactly the types of
    ``specs``: what a compiled copy may be called with.

    Arrays: exactly np.ndarray, the dtype (the canonical dtype object; an equal one of other
    identity goes to numba, which is safe), the number of dimensions, C-contiguous and aligned,
    writable where the kernel writes; scalars: Python or numpy float64 / int64 (bool is not an
    int here, as for numba); the arm: :class:`ArmArrays` whose fields pass the read-only 1-D
    float64 array check, verified once per object (its arrays are read-only); another
    NamedTuple: exactly its class, each field as an argument of its spec.  Generated as
    one expression per signature: a plan makes many kernel calls (benchmarks/plan_profile.py
    counts them), and a loop over the arguments was measurably slower."""
    names = [f"a{i}" for i in range(len(specs))]
    env: dict[str, Any] = {"ndarray": np.ndarray, "float64": np.float64, "int64": np.int64}
    terms = []
    for i, (a, s) in enumerate(zip(names, specs)):
        if s.kind == "array":
            env[f"d{i}"] = np.dtype(s.dtype)
            flags = (f"{a}.flags.carray" if s.writable
                     else f"({a}.flags.c_contiguous and {a}.flags.aligned)")
            terms.append(f"type({a}) is ndarray and {a}.ndim == {s.ndim} and {a}.dtype is d{i} "
                         f"and {flags}")
        elif s.kind == "float":
            terms.append(f"(type({a}) is float or type({a}) is float64)")
        elif s.kind == "int":
            terms.append(f"(type({a}) is int or type({a}) is int64)")
        elif s.kind == "arm":
            env["is_arm"] = _arm_check()
            terms.append(f"is_arm({a})")
        elif s.kind == "tuple":
            env[f"t{i}"] = KERNEL_TUPLES[s.dtype]
            env[f"f{i}"] = signature_matcher(s.fields)
            terms.append(f"type({a}) is t{i} and f{i}({a})")
        else:
            raise ValueError(f"unknown argument kind {s.kind!r}")
    body = " and ".join(f"({t})" for t in terms) or "True"
    unpack = f"    {', '.join(names)}, = args\n" if names else ""
    source = (f"def matches(args):\n    if len(args) != {len(names)}:\n        return False\n"
              f"{unpack}    return bool({body})\n")
    exec(compile(source, f"<signature_matcher {len(names)} args>", "exec"), env)
    return env["matches"]


def _arm_check() -> Callable[[Any], bool]:
    """Whether an argument is an :class:`ArmArrays` of read-only-compatible 1-D float64 arrays
    (the array check of :func:`signature_matcher`); the last 4 that passed are remembered by
    identity (an ArmArrays is immutable, its arrays read-only), so an arm is checked once."""
    fields = signature_matcher([ArgSpec("array", "float64", 1, False)] * len(ArmArrays._fields))
    verified: list = []

    def is_arm(a: Any) -> bool:
        if any(a is v for v in verified):
            return True
        if type(a) is not ArmArrays or not fields(a):
            return False
        verified.append(a)
        del verified[:-4]
        return True

    return is_arm


class OnlineKernel:
    """A kernel of :mod:`.kernels` with its ahead-of-time copies: ``kernel(*args)`` runs the
    copy compiled for the arguments' types when there is one, else numba's dispatcher
    (``jit``, imported on first use).  ``compiled``: the number of ahead-of-time signatures."""

    __slots__ = ("name", "_jit", "_variants")

    def __init__(self, name: str, variants: Sequence[tuple[Callable, Callable]] = (),
                 jit: Callable | None = None):
        self.name, self._jit = name, jit
        self._variants = tuple(variants)

    @property
    def jit(self) -> Callable:
        """numba's dispatcher of this kernel (importing numba and :mod:`.kernels` the first
        time any kernel needs it)."""
        if self._jit is None:
            self._jit = getattr(importlib.import_module(KERNELS_MODULE), self.name)
        return self._jit

    @property
    def compiled(self) -> int:
        return len(self._variants)

    @property
    def variants(self) -> tuple[tuple[Callable, Callable], ...]:
        """(matcher, compiled function) per ahead-of-time signature, in the manifest's order."""
        return self._variants

    def __call__(self, *args, **kwargs):
        if kwargs:  # the compiled copies take positional arguments only
            return self.jit(*args, **kwargs)
        for matches, fn in self._variants:
            if matches(args):
                return fn(*args)
        return self.jit(*args)

    def __repr__(self) -> str:
        return f"OnlineKernel({self.name!r}, {self.compiled} ahead-of-time signatures)"


def load_extension(so: Path, manifest: Path) -> tuple[ExtensionStatus, str, dict[str, list]]:
    """Import the extension ``so`` if its ``manifest`` matches these sources (and numba):
    (status, a line saying why, {kernel name: [(matcher, compiled function), ...]}); the
    mapping is empty unless the status is LOADED.  Never raises for a missing, stale or broken
    extension: then every call goes to numba."""
    if os.environ.get(DISABLE_ENV) == "0":
        return ExtensionStatus.DISABLED, f"{DISABLE_ENV}=0", {}
    if not so.is_file() or not manifest.is_file():
        return ExtensionStatus.MISSING, f"no {so.name} (tools/compile_kernels.py builds it)", {}
    try:
        meta = json.loads(manifest.read_text())
        if meta.get("source_hash") != source_hash():
            return ExtensionStatus.STALE, "built from other kernel sources or another numba", {}
        cpu = cpu_signature()
        if not cpu:
            return ExtensionStatus.STALE, "this machine's CPU is unknown (no /proc/cpuinfo)", {}
        if meta.get("cpu") != cpu:
            return ExtensionStatus.STALE, "built on a machine with another CPU", {}
        loader = importlib.machinery.ExtensionFileLoader(EXTENSION_NAME, str(so))
        spec = importlib.util.spec_from_file_location(EXTENSION_NAME, so, loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        variants: dict[str, list] = {}
        for entry in meta["exports"]:
            specs = [ArgSpec.from_json(a) for a in entry["args"]]
            variants.setdefault(entry["kernel"], []).append(
                (signature_matcher(specs), getattr(module, entry["symbol"])))
    except (OSError, ImportError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return ExtensionStatus.BROKEN, f"{so.name}: {exc}", {}
    return ExtensionStatus.LOADED, f"{sum(map(len, variants.values()))} signatures", variants


#: The ahead-of-time copies' state in this process, and a line saying why.
STATUS, STATUS_DETAIL, _VARIANTS = load_extension(extension_path(), manifest_path())


def summary() -> str:
    """One line for logs: whether a plan runs the ahead-of-time copies, and if not why."""
    if STATUS is ExtensionStatus.LOADED:
        return f"ahead-of-time kernels loaded ({STATUS_DETAIL})"
    return f"numba kernels only: the ahead-of-time extension is {STATUS.value} ({STATUS_DETAIL})"


def _online(name: str) -> OnlineKernel:
    return OnlineKernel(name, _VARIANTS.get(name, ()))


quintic_kernel = _online("quintic_kernel")
sample_kernel = _online("sample_kernel")
x0_kernel = _online("x0_kernel")
excursion_kernel = _online("excursion_kernel")
rigid_batch_kernel = _online("rigid_batch_kernel")
paper_objective_kernel = _online("paper_objective_kernel")
paper_objective_stiffness_kernel = _online("paper_objective_stiffness_kernel")
coupled_objective_kernel = _online("coupled_objective_kernel")
score_kernel = _online("score_kernel")
motion_peaks_kernel = _online("motion_peaks_kernel")
gauss_newton_kernel = _online("gauss_newton_kernel")
linear_objective_kernel = _online("linear_objective_kernel")
linear_objective_stiffness_kernel = _online("linear_objective_stiffness_kernel")
blended_gauss_newton_kernel = _online("blended_gauss_newton_kernel")
band_normal_equations_kernel = _online("band_normal_equations_kernel")
lm_solve_kernel = _online("lm_solve_kernel")
nearest_rows_kernel = _online("nearest_rows_kernel")
paper_record_kernel = _online("paper_record_kernel")
positions_batch_kernel = _online("positions_batch_kernel")
rk4_record = _online("rk4_record")
damped_rk4_advance = _online("damped_rk4_advance")
