"""The compiled kernels of the physics and the planner's scoring, one module per concept.

Every loop that runs per time step, per swarm particle or per online request is here, compiled
with numba (``cache=True``: compiled once per machine, then loaded; ``nogil``: callable from
threads in parallel).  The numpy-facing API around them lives in :mod:`..trajectory`,
:mod:`..dynamics`, :mod:`..vibration` and :mod:`..coupled`; this package is public inside the
physics package, every public kernel is importable from here (``kernels.X``), and the
signatures are the contract:

* arrays are float64 and C-contiguous; outputs are written in place into arrays the caller
  allocates (the shapes are in each docstring); nothing is returned unless stated;
* the arm is one :class:`~flexarm_planner.physics.arm.ArmArrays` (``ArmParameters.arrays()``),
  a NamedTuple that numba passes as one argument;
* shapes: n joints, K segments (K + 1 knots), B trajectories, S steps; quintic coefficients
  (..., K, n, 6) in local time tau = t - t_k, p(tau) = sum_j c_j tau^j (paper eq. 49-50);
  states (theta, omega, alpha) in rad, rad/s, rad/s^2; times in s.

The modules, each importing only those before it:

* :mod:`.quintic`: quintics, their states and samples, X0, the joint-limit check;
* :mod:`.rigid`: the rigid chain's dynamics and positions, the motor-limit peaks;
* :mod:`.linalg`: the small dense solves, products and the matrix exponential;
* :mod:`.paper`: the paper's model (Theorem 1, J) and the planner's scoring call;
* :mod:`.coupled`: the coupled model's RK4 (the simulator's stepper) and its J;
* :mod:`.tangents`: the seed's quintics and the forcing's tangents of both refinements;
* :mod:`.linearised`: the linearised coupled model and its tangents;
* :mod:`.gauss_newton`: the refinement's damped Gauss-Newton steps and systems;
* :mod:`.exemplars`: the nearest stored exemplars of a request.

numba checks a cached kernel against its own source file only, and a kernel's compiled code
contains the code of the kernels it calls from other modules: so every kernel here is cached
against all of this package's sources (:func:`source_stamp`), and editing any module
recompiles them all, as when they were one file.

No ROS imports; imports nothing of the project but its own modules.
"""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from numba.core import caching

_HERE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def _stamp(stats: tuple) -> bytes:
    h = hashlib.sha256()
    for name, _, _ in stats:
        h.update(name.encode())
        h.update((_HERE / name).read_bytes())
    return h.digest()


def source_stamp() -> bytes:
    """sha256 over the names and contents of this package's modules: the freshness stamp
    numba's cache checks every kernel of the package against (recomputed when a file's
    modification time or size changes)."""
    stats = []
    for p in sorted(_HERE.glob("*.py")):
        st = p.stat()
        stats.append((p.name, st.st_mtime_ns, st.st_size))
    return _stamp(tuple(stats))


class _PackageStamp:
    """A numba cache locator for the functions of this package: numba's own (the file's
    ``__pycache__``, or ``NUMBA_CACHE_DIR``), with the whole package's :func:`source_stamp`."""

    def get_source_stamp(self):
        return source_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        if Path(py_file).resolve().parent != _HERE:
            return None
        return super().from_function(py_func, py_file)


class PackageCacheLocator(_PackageStamp, caching.InTreeCacheLocator):
    """The kernels' cache beside their sources, stamped with the package's sources."""


class PackageUserCacheLocator(_PackageStamp, caching.UserProvidedCacheLocator):
    """The kernels' cache in ``NUMBA_CACHE_DIR``, stamped with the package's sources."""


# before the modules below define their kernels: numba picks a kernel's locator when its
# decorator runs
_LOCATORS = caching.CacheImpl._locator_classes
_LOCATORS[:] = [c for c in _LOCATORS if not issubclass(c, _PackageStamp)]
_LOCATORS[:0] = [PackageUserCacheLocator, PackageCacheLocator]

from flexarm_planner.physics.kernels.quintic import (  # noqa: E402
    excursion_kernel, quintic_kernel, sample_kernel, segment_state, trajectory_state, x0_kernel)
from flexarm_planner.physics.kernels.rigid import (  # noqa: E402
    joint_positions_kernel, motion_peaks_kernel, positions_batch_kernel, rigid_batch_kernel,
    rigid_kernel)
from flexarm_planner.physics.kernels.paper import (  # noqa: E402
    exact_step, paper_objective_kernel, paper_objective_stiffness_kernel, paper_record_kernel,
    score_kernel)
from flexarm_planner.physics.kernels.coupled import (  # noqa: E402
    coupled_objective_kernel, damped_rk4_advance, rk4_advance, rk4_record)
from flexarm_planner.physics.kernels.linearised import (  # noqa: E402
    linear_objective_kernel, linear_objective_stiffness_kernel)
from flexarm_planner.physics.kernels.gauss_newton import (  # noqa: E402
    band_normal_equations_kernel, blended_gauss_newton_kernel, blended_normal_equations_kernel,
    gauss_newton_kernel, lm_solve_kernel)
from flexarm_planner.physics.kernels.exemplars import nearest_rows_kernel  # noqa: E402

__all__ = [
    "source_stamp", "PackageCacheLocator", "PackageUserCacheLocator",
    "quintic_kernel", "segment_state", "trajectory_state", "sample_kernel", "x0_kernel",
    "excursion_kernel",
    "rigid_kernel", "rigid_batch_kernel", "joint_positions_kernel", "positions_batch_kernel",
    "motion_peaks_kernel",
    "exact_step", "paper_objective_kernel", "paper_objective_stiffness_kernel",
    "paper_record_kernel", "score_kernel",
    "rk4_advance", "damped_rk4_advance", "rk4_record", "coupled_objective_kernel",
    "linear_objective_kernel", "linear_objective_stiffness_kernel",
    "gauss_newton_kernel", "blended_gauss_newton_kernel", "blended_normal_equations_kernel",
    "band_normal_equations_kernel", "lm_solve_kernel",
    "nearest_rows_kernel",
]
