"""The simulator package's exceptions (flexarm_sim/errors.py): every exception class of
flexarm_sim is defined there and derives from flexarm_planner.errors.FlexarmError; every
exception flexarm_sim raises on purpose is one of them; the old import places still work."""
import ast
import importlib
import inspect

import numpy as np
import pytest

from conftest import REPO
from flexarm_planner.errors import ConfigurationError, FlexarmError
from flexarm_sim import errors

MODULES = sorted(p for p in (REPO / "flexarm_sim").glob("*.py") if p.name != "__init__.py")


def _module(path):
    return importlib.import_module(f"flexarm_sim.{path.stem}")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_every_exception_class_is_defined_in_errors_and_is_a_flexarm_error(path):
    module = _module(path)
    for name, obj in vars(module).items():
        if inspect.isclass(obj) and issubclass(obj, BaseException) \
                and obj.__module__.startswith("flexarm_sim"):
            assert obj.__module__ == "flexarm_sim.errors", f"{path.name}: {name}"
            assert issubclass(obj, FlexarmError), name


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_every_raise_raises_a_flexarm_error(path):
    """``raise X(...)`` (and ``raise X``) in the package: X is one of flexarm_sim.errors (bare
    re-raises and ``raise ... from`` of a caught exception's class aside)."""
    module = _module(path)
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Raise) or node.exc is None:
            continue
        exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
        if isinstance(exc, ast.Name) and exc.id in vars(module):
            cls = vars(module)[exc.id]
            if inspect.isclass(cls):
                assert issubclass(cls, FlexarmError), f"{path.name}:{node.lineno} raises {exc.id}"
                assert cls.__module__ == "flexarm_sim.errors", f"{path.name}:{node.lineno}"
                continue
        raise AssertionError(f"{path.name}:{node.lineno}: raises {ast.unparse(node.exc)}, "
                             "not a class of flexarm_sim.errors")


def test_the_classes_keep_their_builtin_bases():
    assert issubclass(errors.SimulatorError, ValueError)
    assert issubclass(errors.TrajectoryError, errors.SimulatorError)
    assert issubclass(errors.GoalError, ValueError)
    assert issubclass(errors.SimulatorStartError, ConfigurationError)
    assert issubclass(errors.SimulatorStartError, RuntimeError)
    e = errors.GoalError(errors.ExecutionCode.INVALID_JOINTS, "joints")
    assert e.code is errors.ExecutionCode.INVALID_JOINTS and str(e) == "joints"


def test_the_old_import_places_still_work():
    from flexarm_sim.execution import ExecutionCode, GoalError
    from flexarm_sim.node import SimulatorStartError

    assert GoalError is errors.GoalError and ExecutionCode is errors.ExecutionCode
    assert SimulatorStartError is errors.SimulatorStartError


def test_the_simulator_refuses_a_bad_step_and_a_trajectory_of_another_arm():
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.physics.trajectory import Trajectory
    from flexarm_sim.simulator import CoupledSimulator

    with pytest.raises(errors.SimulatorError, match=r"^step must be positive, got 0$"):
        CoupledSimulator(default_arm(), dt=0)
    sim = CoupledSimulator(default_arm())
    two = Trajectory([0.0, 1.0], np.zeros((2, 2, 3)))
    with pytest.raises(errors.SimulatorError, match=r"^trajectory has 2 joints, the arm has 3$"):
        sim.set_trajectory(two)
