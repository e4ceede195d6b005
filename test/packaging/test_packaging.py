"""package.xml declares every module the code imports, with the rosdep keys a ROS user resolves.

Every ``import``/``from ... import`` in the installed code (flexarm_planner/, flexarm_sim/) and in
the launch file, at any depth (function-local imports included), is mapped to a rosdep key:
the Python packages through :data:`PYTHON_KEYS`, ROS packages by their own name. Each key must
be declared in package.xml, and each declared run-time key must be imported somewhere.
"""
from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

from catkin_pkg.package import parse_package

from conftest import REPO

#: Python module -> rosdep key (ros/rosdistro rosdep/python.yaml).
PYTHON_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "torch": "python3-torch",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
}
#: Modules without a rosdep key, documented in package.xml and the README with their pip line.
NO_ROSDEP_KEY = {"distributed": "dask[distributed]", "dask": "dask[distributed]"}
OWN = {"flexarm_planner", "flexarm_sim"}
SOURCES = ("flexarm_planner", "flexarm_sim", "launch")


def imported_modules() -> dict[str, set[str]]:
    """Top-level third-party module -> the files importing it."""
    found: dict[str, set[str]] = {}
    for folder in SOURCES:
        for path in sorted((REPO / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in OWN or top == "__future__":
                        continue
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def rosdep_key(module: str) -> str:
    return PYTHON_KEYS.get(module, module)


def test_every_import_is_declared_with_its_rosdep_key():
    package = parse_package(str(REPO / "package.xml"))
    package.validate()
    declared = {d.name for d in package.exec_depends} | {d.name for d in package.build_depends}
    imports = imported_modules()
    assert {"rclpy", "numpy", "numba", "flexarm_interfaces", "launch_ros"} <= set(imports)
    missing = {m: sorted(files) for m, files in imports.items()
               if m not in NO_ROSDEP_KEY and rosdep_key(m) not in declared}
    assert not missing, (f"imported but not declared in package.xml (add the rosdep key, and to "
                         f"PYTHON_KEYS for a Python package): {missing}")
    needed = {rosdep_key(m) for m in imports if m not in NO_ROSDEP_KEY}
    unused = sorted({d.name for d in package.exec_depends} - needed)
    assert not unused, f"declared in package.xml but imported nowhere: {unused}"


def test_modules_without_rosdep_key_are_documented_with_the_pinned_version():
    imports = imported_modules()
    pins = dict(re.findall(r"^([a-z0-9\-]+)(?:\[[a-z]+\])?==(\S+)$",
                           (REPO / "requirements.txt").read_text(), re.M))
    readme = (REPO / "README.md").read_text()
    xml = (REPO / "package.xml").read_text()
    for module in sorted(set(imports) & set(NO_ROSDEP_KEY)):
        requirement = NO_ROSDEP_KEY[module]
        line = f'pip install "{requirement}=={pins[requirement.split("[")[0]]}"'
        assert line in readme, f"README does not give {line!r} for {module} (no rosdep key)"
        assert line in xml, f"package.xml does not give {line!r} for {module} (no rosdep key)"
