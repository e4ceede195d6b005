"""The package's layers import one way (README "Repository layout"), nothing private crosses a
module boundary, and flexarm_planner never imports the simulator package."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: rank of each part of flexarm_planner: a module may import only from ranks at or below its own
#: (and, at equal rank, only as listed in SAME_RANK)
RANK = {"errors": 0, "serialization": 0, "resources": 0, "provenance": 0, "physics": 1, "planning": 2,
        "identification": 2,
        "trainer": 3, "evaluation": 3, "ros": 4, "cli": 5}
SAME_RANK = {("evaluation", "trainer"),  # the evaluation's goals are disjoint from the trainer's
             ("provenance", "resources")}  # the commit of the source tree resources locates


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno


def _modules(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        yield ".".join(p for p in rel.parts if p != "__init__"), path


@pytest.mark.parametrize("name, path", list(_modules("flexarm_planner")), ids=lambda x: str(x))
def test_flexarm_planner_imports_one_way(name, path):
    mine = _part(name)
    if name.endswith(".__main__"):  # `python -m` entry scripts forward to the command line
        mine = "cli"
    for module, names, line in _imports(path):
        assert not module.startswith("flexarm_sim"), f"{path}:{line} imports the simulator"
        if not module.startswith("flexarm_planner.") or mine not in RANK:
            continue
        theirs = _part(module)
        assert RANK[theirs] <= RANK[mine], f"{path}:{line}: {mine} imports {module}"
        if RANK[theirs] == RANK[mine] and theirs != mine:
            assert (mine, theirs) in SAME_RANK, f"{path}:{line}: {mine} imports {module}"


@pytest.mark.parametrize("package", ["flexarm_planner", "flexarm_sim"])
def test_no_private_name_is_imported_from_another_module(package):
    for _, path in _modules(package):
        for module, names, line in _imports(path):
            if module.startswith(("flexarm_planner", "flexarm_sim")):
                private = [n for n in names if n.startswith("_")]
                assert not private, f"{path}:{line} imports {private} from {module}"


def test_the_simulator_uses_only_physics_ros_helpers_and_resources():
    allowed = ("flexarm_planner.physics", "flexarm_planner.ros", "flexarm_planner.resources",
               "flexarm_planner.errors")
    for _, path in _modules("flexarm_sim"):
        for module, _, line in _imports(path):
            if module.startswith("flexarm_planner"):
                assert module.startswith(allowed), f"{path}:{line} imports {module}"
