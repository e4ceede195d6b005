"""Every benchmarks/*.py script compiles and every name it imports exists (issue 32).

`benchmarks/split_leaks.py` raised ImportError for months after a refactor moved
``validation_split`` (3f7c3a7) because nothing ran it.  This test reads each script's
``import`` / ``from ... import`` statements with :mod:`ast` (at any depth: the function-local
imports of a ROS benchmark too) and resolves them in one child process: the module is imported
and each imported name must be an attribute of it or a submodule.  The scripts themselves are
never executed, so none of them pins the CPU affinity (``_common.single_core``), starts ROS
nodes or reads models; the child process keeps whatever the imported modules do away from the
test process.

A third-party module that is not installed here (its top-level package has no spec) is
reported as missing, not skipped, unless it is a ROS package and rclpy does not import (the
quick lane on a machine without ROS); a project module (flexarm_planner, flexarm_sim,
_common) must always resolve.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

BENCHMARKS = REPO / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("*.py"))

#: Runs in the child: argv[1] is a JSON list of script paths; prints {path: [problem, ...]}.
CHECKER = r'''
import ast, importlib, importlib.util, json, sys
from pathlib import Path

PROJECT = {"flexarm_planner", "flexarm_sim", "_common"}
ROS = {"rclpy", "flexarm_interfaces", "std_srvs", "sensor_msgs", "trajectory_msgs",
       "builtin_interfaces", "std_msgs", "rosidl_runtime_py"}
try:
    import rclpy  # noqa: F401
    HAVE_ROS = True
except Exception:
    HAVE_ROS = False


def imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level or node.module == "__future__":
                continue
            for alias in node.names:
                yield node.lineno, node.module, alias.name


def check(module, name):
    top = module.split(".")[0]
    if top not in PROJECT and importlib.util.find_spec(top) is None:
        if top in ROS and not HAVE_ROS:
            return None
        return f"{module}: not installed"
    try:
        mod = importlib.import_module(module)
    except Exception as exc:
        return f"import {module}: {type(exc).__name__}: {exc}"
    if name is None or name == "*" or hasattr(mod, name):
        return None
    try:
        importlib.import_module(f"{module}.{name}")
        return None
    except ModuleNotFoundError:
        return f"from {module} import {name}: {module} has no {name!r}"
    except Exception as exc:
        return f"from {module} import {name}: {type(exc).__name__}: {exc}"


report = {}
for path in json.loads(sys.argv[1]):
    problems = []
    source = Path(path).read_text()
    try:
        tree = ast.parse(source, filename=path)
        compile(tree, path, "exec")
    except SyntaxError as exc:
        report[path] = [f"SyntaxError: {exc}"]
        continue
    for lineno, module, name in imports(tree):
        problem = check(module, name)
        if problem:
            problems.append(f"line {lineno}: {problem}")
    report[path] = problems
print(json.dumps(report))
'''


def _check(paths: list[Path]) -> dict[str, list[str]]:
    # The benchmarks put the repository root and benchmarks/ on sys.path themselves.
    env_path = [str(REPO), str(BENCHMARKS)]
    code = f"import sys; sys.path[:0] = {env_path!r}\n" + CHECKER
    out = subprocess.run([sys.executable, "-c", code, json.dumps([str(p) for p in paths])],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def report() -> dict[str, list[str]]:
    return _check(SCRIPTS)


def test_there_are_benchmarks():
    assert len(SCRIPTS) >= 20, SCRIPTS  # 22 scripts when this test was written


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_imports_resolve(report, script):
    assert str(script) in report
    assert report[str(script)] == [], f"{script.name}: " + "; ".join(report[str(script)])


def test_checker_reports_a_broken_import(tmp_path):
    """The checker itself can fail: the import that broke split_leaks.py, a missing module,
    a missing name in a function body and a syntax error are all reported; a good one is not."""
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy as np\n"
                   "from flexarm_planner.planning.bpnn import validation_split\n"
                   "from flexarm_planner.trainer.train import validation_split as ok\n"
                   "def main():\n"
                   "    from flexarm_planner.physics.arm import no_such_name\n"
                   "    import flexarm_planner.no_such_module\n")
    broken = tmp_path / "broken.py"
    broken.write_text("def f(:\n")
    good = tmp_path / "good.py"
    good.write_text("from flexarm_planner.trainer.train import mirror_groups, validation_split\n"
                    "from _common import single_core\n")
    got = _check([bad, broken, good])
    problems = got[str(bad)]
    assert len(problems) == 3, problems
    assert any(p.startswith("line 2:") and "validation_split" in p for p in problems)
    assert any("no_such_name" in p for p in problems)
    assert any("no_such_module" in p for p in problems)
    assert len(got[str(broken)]) == 1 and got[str(broken)][0].startswith("SyntaxError")
    assert got[str(good)] == []
