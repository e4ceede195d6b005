"""flexarm_planner: vibration-suppressing trajectory planning for flexible-link arms.

The public API, importable from the package itself::

    from flexarm_planner import ArmParameters, Planner, PlanRequest, PlanResult, Trajectory, load_arm

    planner = Planner(load_arm("config/arm.yaml"), model="models/default.npz")
    result = planner.plan([0, 0, 0], [1.0, 0.5, -1.0], duration=1.0, method="bpnn")

Subpackages, each importing only from those before it: :mod:`.physics` (arm, kernels,
precompiled, trajectory, dynamics, vibration, coupled, cost), :mod:`.planning` (qc, request, pso, bpnn,
shapers, planner), :mod:`.trainer` and :mod:`.evaluation`, :mod:`.ros`, :mod:`.cli`; below
them :mod:`.errors`, :mod:`.serialization` and :mod:`.resources`.  No ROS imports outside
:mod:`.ros` and :mod:`.cli`.
"""
from __future__ import annotations

import importlib

#: public name -> the module that defines it
_PUBLIC = {
    "ArmParameters": "flexarm_planner.physics.arm",
    "load_arm": "flexarm_planner.physics.arm",
    "default_arm": "flexarm_planner.physics.arm",
    "Trajectory": "flexarm_planner.physics.trajectory",
    "PlanRequest": "flexarm_planner.planning.request",
    "validate_request": "flexarm_planner.planning.request",
    "Planner": "flexarm_planner.planning.planner",
    "PlanResult": "flexarm_planner.planning.planner",
    "Candidate": "flexarm_planner.planning.planner",
    "ErrorCode": "flexarm_planner.errors",
    "FlexarmError": "flexarm_planner.errors",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    # Resolved on first use (PEP 562), not at import: importing the package, as every
    # `flexarm` subcommand and `flexarm --help` do, must not load numpy and the compiled
    # kernels.  Not a cycle guard: the defining modules never import this one's names.
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flexarm_planner' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
