"""The two nodes' parameter tables, the planner's (flexarm_planner/ros/params.py) and the
simulator's own (flexarm_sim/params.py, rows of the same ParameterSpec), against what ships:
config/planner.yaml and config/sim.yaml hold a valid value of each parameter (but those the table
says why not) and nothing else, README.md / docs name each one (docs/interfaces.md's simulator
table exactly the simulator's), no module declares a parameter beside the tables, and each node,
started in this process with its shipped file, declares exactly its table with the table's
descriptors (the two tests marked ros)."""
import ast
import re

import pytest
import yaml

from conftest import REPO
from flexarm_planner.ros.params import (PARAMETERS as PLANNER_PARAMETERS, PLANNER, ParameterKind,
                                        ParameterSpec, descriptor, parameters_of)
from flexarm_sim.params import (ACTION_PARAMETERS, ACTION_PREFIX, NODE_PARAMETERS,
                                PARAMETERS as SIM_PARAMETERS, SIM)

CONFIG = {PLANNER: REPO / "config" / "planner.yaml", SIM: REPO / "config" / "sim.yaml"}
#: each node's table
TABLES = {PLANNER: PLANNER_PARAMETERS, SIM: SIM_PARAMETERS}
#: every row of both
PARAMETERS = PLANNER_PARAMETERS + SIM_PARAMETERS


def _flatten(tree: dict, prefix: str = "") -> dict:
    """{'pso': {'particles': 99}} -> {'pso.particles': 99} (how ROS names nested parameters)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _shipped(node: str) -> dict:
    return _flatten(yaml.safe_load(CONFIG[node].read_text())["/**"]["ros__parameters"])


def test_the_config_files_are_the_arm_and_the_two_nodes():
    """config/arm.yaml is the arm_file (read by the arm loader, flexarm_planner.physics.arm: its
    ``arm.*`` keys are no node parameters); a new parameter file needs a place here."""
    assert set((REPO / "config").glob("*.yaml")) == {REPO / "config" / "arm.yaml",
                                                     *CONFIG.values()}
    assert set(yaml.safe_load((REPO / "config" / "arm.yaml").read_text())["/**"]
               ["ros__parameters"]) == {"arm"}


@pytest.mark.parametrize("node", [PLANNER, SIM])
def test_each_table_holds_its_nodes_rows_only(node):
    assert {s.node for s in TABLES[node]} == {node}


def test_the_planners_selection_is_its_table_and_knows_no_other_node():
    assert parameters_of(PLANNER) == PLANNER_PARAMETERS


@pytest.mark.parametrize("node", [PLANNER, SIM])
def test_every_key_of_the_shipped_file_is_a_parameter_of_its_node(node):
    names = {s.name for s in TABLES[node]}
    unknown = sorted(set(_shipped(node)) - names)
    assert not unknown, f"{CONFIG[node].name} sets {unknown}, not parameters of the {node} node"


@pytest.mark.parametrize("spec", PARAMETERS, ids=lambda s: f"{s.node}:{s.name}")
def test_every_parameter_is_shipped_with_a_valid_value(spec):
    shipped = _shipped(spec.node)
    if spec.outside_config:  # the table says why it is not in the file: it must not be there
        assert spec.name not in shipped, f"{spec.name}: {spec.outside_config}"
        return
    assert spec.name in shipped, f"{CONFIG[spec.node].name} lacks {spec.name}"
    assert spec.check(shipped[spec.name]) is None, spec.check(shipped[spec.name])


@pytest.mark.parametrize("spec", [s for s in PARAMETERS if not s.outside_config],
                         ids=lambda s: f"{s.node}:{s.name}")
def test_the_shipped_files_state_the_defaults(spec):
    """The files double as the list of defaults (their comments explain them)."""
    assert _shipped(spec.node)[spec.name] == spec.default_value()


@pytest.mark.parametrize("spec", PARAMETERS, ids=lambda s: f"{s.node}:{s.name}")
def test_every_default_is_valid_and_every_parameter_is_described(spec):
    value = spec.default_value()
    if value is None:
        assert spec.kind.is_array  # only an array may start unset
    else:
        assert spec.check(value) is None, spec.check(value)
    assert spec.description and spec.read_only


def test_the_docs_name_every_parameter():
    text = (REPO / "README.md").read_text() + "".join(
        p.read_text() for p in sorted((REPO / "docs").glob("*.md")))
    missing = sorted({s.name for s in PARAMETERS if f"`{s.name}`" not in text})
    assert not missing, f"README.md and docs/*.md do not name {missing}"


def _docs_table(heading: str) -> list[str]:
    """The parameter names (each `name` of the first column) of the table after ``heading`` in
    docs/interfaces.md's "Node parameters"."""
    lines = (REPO / "docs" / "interfaces.md").read_text().splitlines()
    i = lines.index(heading)
    rows = []
    for line in lines[i + 1:]:
        if rows and not line.startswith("|"):
            break
        if line.startswith("|") and not line.startswith(("| parameter", "| ---")):
            rows += re.findall(r"`([^`]+)`", line.split("|")[1])
        elif not line.startswith("|") and line.strip():
            break
    return rows


def test_the_interfaces_doc_has_the_simulators_table_row_for_row():
    """docs/interfaces.md's simulator table names exactly the simulator's parameters, in the
    table's order (a row may name several)."""
    assert _docs_table("Simulator (`/flexarm/sim`):") == [s.name for s in SIM_PARAMETERS]


def test_names_are_unique_per_node_and_the_action_section_is_the_simulators():
    for node in (PLANNER, SIM):
        names = [s.name for s in TABLES[node]]
        assert len(names) == len(set(names)), names
    assert {s.node for s in PARAMETERS if s.name.startswith(ACTION_PREFIX)} == {SIM}
    assert SIM_PARAMETERS == NODE_PARAMETERS + ACTION_PARAMETERS
    assert all(s.name.startswith(ACTION_PREFIX) for s in ACTION_PARAMETERS)
    assert not any(s.name.startswith(ACTION_PREFIX) for s in NODE_PARAMETERS)
    assert len(ACTION_PARAMETERS) == 6


def test_no_node_declares_a_parameter_beside_the_tables():
    """Only declare_parameters (flexarm_planner/ros/params.py) calls rclpy's declare; the
    nodes call it with their tables."""
    calls = []
    for package in ("flexarm_planner", "flexarm_sim"):
        for path in sorted((REPO / package).rglob("*.py")):
            if path == REPO / "flexarm_planner" / "ros" / "params.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Attribute)
                        and node.attr in ("declare_parameter", "declare_parameters")):
                    calls.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not calls, f"declared outside flexarm_planner/ros/params.py: {calls}"


def test_the_simulator_package_reads_its_own_table():
    """flexarm_sim's modules take the simulator's parameters from flexarm_sim.params, never
    the planner's table."""
    for path in sorted((REPO / "flexarm_sim").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "flexarm_planner.ros.params":
                imported = {a.name for a in node.names}
                assert not imported & {"PARAMETERS", "parameters_of"}, path.name


def test_descriptor_carries_type_range_choices_and_read_only():
    by_name = {(s.node, s.name): s for s in PARAMETERS}
    assert len(by_name) == len(PARAMETERS)
    d = descriptor(by_name[PLANNER, "pso.particles"])
    assert d.read_only and d.type == ParameterKind.INTEGER.ros_type
    assert [(r.from_value, r.to_value, r.step) for r in d.integer_range] == [(1, 10000, 1)]
    assert not d.floating_point_range
    d = descriptor(by_name[SIM, "step"])
    assert [(r.from_value, r.to_value) for r in d.floating_point_range] == [(1e-6, 1e-3)]
    d = descriptor(by_name[PLANNER, "default_method"])
    assert d.additional_constraints == "one of qc, pso, bpnn"
    assert d.description == "method used when a request's method is empty: qc | pso | bpnn"


def test_a_range_on_a_string_is_refused():
    spec = ParameterSpec("x", SIM, ParameterKind.STRING, "a", "text", range=(0, 1))
    with pytest.raises(ValueError, match=re.escape("parameter x: a range needs an integer or "
                                                   "double type")):
        descriptor(spec)


@pytest.mark.parametrize("value, why", [
    (100, "publish_rate: 100 is not a double"),
    (True, "publish_rate: True is not a double"),
    (0.5, "publish_rate: 0.5 is outside [1, 1000]"),
    ("100.0", "publish_rate: '100.0' is not a double"),
])
def test_check_says_why_a_value_is_invalid(value, why):
    spec = next(s for s in SIM_PARAMETERS if s.name == "publish_rate")
    assert spec.check(value) == why
    assert spec.check(100.0) is None


def test_check_of_choices_and_arrays():
    method = next(s for s in parameters_of(PLANNER) if s.name == "default_method")
    assert method.check("rrt") == "default_method: 'rrt' is not one of qc, pso, bpnn"
    names = next(s for s in SIM_PARAMETERS if s.name == "joint_names")
    assert names.check(["a", "b"]) is None
    assert names.check("a") == "joint_names: 'a' is not a string_array"
    assert names.check(["a", 1]) == "joint_names: ['a', 1] is not a string_array"


@pytest.mark.parametrize("node", ["robot", SIM])
def test_another_node_is_refused_by_the_planners_table(node):
    with pytest.raises(ValueError, match=re.escape(
            f"unknown node {node!r}; the table has 'planner' (the simulator's parameters are "
            "flexarm_sim.params.PARAMETERS)")):
        parameters_of(node)


@pytest.mark.ros
@pytest.mark.parametrize("node", [PLANNER, SIM])
def test_the_node_starts_with_the_shipped_file_and_declares_the_table(node):
    """In this process, in a context of its own: the node accepts its shipped file (rclpy checks
    each value's type and range) and declares exactly its parameters of the table, with the
    table's descriptors and the file's values."""
    import rclpy
    import rclpy.node
    from rclpy.context import Context

    from conftest import RUN_NAMESPACE

    context = Context()
    rclpy.init(context=context, args=["test", "--ros-args", "--params-file", str(CONFIG[node])])
    try:
        bare = rclpy.node.Node("bare", namespace=RUN_NAMESPACE, context=context)
        builtin = set(bare.list_parameters([], 0).names)  # use_sim_time, ...: every rclpy node has them
        bare.destroy_node()
        if node == PLANNER:
            from flexarm_planner.ros.planner_node import PlannerNode as NodeClass
        else:
            from flexarm_sim.node import SimulatorNode as NodeClass
        ros_node = NodeClass(namespace=RUN_NAMESPACE, context=context)
        try:
            declared = set(ros_node.list_parameters([], 0).names) - builtin
            assert declared == {s.name for s in TABLES[node]}
            shipped = _shipped(node)
            for spec in TABLES[node]:
                got = ros_node.describe_parameter(spec.name)
                want = descriptor(spec)
                assert (got.type, got.description, got.read_only, got.additional_constraints,
                        list(got.integer_range), list(got.floating_point_range)) == (
                    want.type, want.description, want.read_only, want.additional_constraints,
                    list(want.integer_range), list(want.floating_point_range)), spec.name
                if spec.name in shipped:
                    assert ros_node.get_parameter(spec.name).value == shipped[spec.name]
        finally:
            ros_node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_the_interfaces_doc_has_the_planners_table_row_for_row():
    """docs/interfaces.md's planner table names exactly the planner's parameters, in the
    table's order (a row may name several)."""
    assert _docs_table("Planner (`/flexarm/planner`):") == [s.name for s in parameters_of(PLANNER)]


def _docs_defaults(heading: str) -> dict[str, str]:
    """name -> its default cell in docs/interfaces.md's table after ``heading`` (a row naming
    several parameters gives each its comma-separated part, in order, or the whole cell when
    it states one default for all)."""
    lines = (REPO / "docs" / "interfaces.md").read_text().splitlines()
    i = lines.index(heading)
    out: dict[str, str] = {}
    for line in lines[i + 1:]:
        if out and not line.startswith("|"):
            break
        if not line.startswith("|") or line.startswith(("| parameter", "| ---")):
            continue
        cells = line.split("|")
        names = re.findall(r"`([^`]+)`", cells[1])
        parts = cells[2].split(",")
        if len(parts) != len(names):  # one default for all of them ("0 (none)")
            parts = [cells[2]] * len(names)
        out.update(zip(names, parts))
    return out


@pytest.mark.parametrize("heading, specs", [
    ("Planner (`/flexarm/planner`):", parameters_of(PLANNER)),
    ("Simulator (`/flexarm/sim`):", SIM_PARAMETERS)], ids=["planner", "simulator"])
def test_the_interfaces_doc_states_each_default_of_the_table(heading, specs):
    """The default column says each parameter's default from its table (numbers as %g, with or
    without a unit; booleans and choices by name); free-text defaults (paths, arrays) are
    described in words and not compared."""
    cells = _docs_defaults(heading)
    wrong = []
    for spec in specs:
        value, cell = spec.default_value(), cells[spec.name]
        if isinstance(value, bool):
            ok = f"`{str(value).lower()}`" in cell
        elif isinstance(value, (int, float)):
            ok = re.search(rf"(?<![\d.]){re.escape(f'{value:g}')}(?![\d.])", cell) is not None
        elif isinstance(value, str) and spec.choices:
            ok = f"`{value}`" in cell
        else:
            continue
        if not ok:
            wrong.append((spec.name, value, cell.strip()))
    assert not wrong, f"docs/interfaces.md's defaults differ from the table: {wrong}"
