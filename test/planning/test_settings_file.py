"""The planner node's parameters as PlannerSettings (issue 30, part 1): one translation
(PlannerSettings.from_parameters) that the node and ``flexarm plan --local --config`` share, the
parameter file read without ROS (read_parameter_file), and the parameter table's defaults and
names checked against the settings."""
from __future__ import annotations

import dataclasses

import pytest

from flexarm_planner.planning.band import RobustnessBand

from conftest import REPO
from flexarm_planner.errors import ConfigurationError
from flexarm_planner.planning.settings import (PARAMETER_FIELDS, SETTINGS_PARAMETERS,
                                              PlannerSettings, read_parameter_file)


def test_the_shipped_file_gives_the_default_settings():
    values = read_parameter_file(REPO / "config" / "planner.yaml")
    assert values["pso.particles"] == 99 and values["bpnn_refine_model"] == "linearized"
    assert values["model_file"] == ""  # (the node's other parameters are read too)
    assert PlannerSettings.from_parameters(values) == PlannerSettings()
    assert PlannerSettings.from_parameters({}) == PlannerSettings()


def test_the_node_parameter_table_declares_every_setting_at_its_default():
    """The table (ros/params.py) declares each parameter the settings read, with the settings'
    own default, so a node started without a file plans with PlannerSettings()."""
    from flexarm_planner.ros.params import PLANNER, parameters_of

    table = {spec.name: spec.default_value() for spec in parameters_of(PLANNER)}
    assert set(SETTINGS_PARAMETERS) <= set(table)
    assert PlannerSettings.from_parameters(
        {name: table[name] for name in SETTINGS_PARAMETERS}) == PlannerSettings()


def test_each_parameter_sets_its_own_field():
    changed = {"bpnn_exemplars": 0, "bpnn_refine": 3, "bpnn_blended_steps": 1,
               "bpnn_linear_step": 0.02, "bpnn_coupled_check": False, "bpnn_rescue": False,
               "pso.particles": 12,
               "pso.iterations": 7, "pso.inertia": 0.5, "pso.cognitive": 1.0, "pso.social": 1.1,
               "pso.polish_iterations": 3, "robustness.stiffness_uncertainty": 0.15,
               "robustness.payload_lower": 0.1, "robustness.payload_upper": 0.4}
    s = PlannerSettings.from_parameters(changed)
    assert s.band == RobustnessBand(0.15, 0.1, 0.4)
    assert (s.exemplars, s.refine, s.blended_steps, s.linear_step, s.coupled_check,
            s.rescue) == (0, 3, 1, 0.02, False, False)
    assert dataclasses.astuple(s.pso)[:5] == (12, 7, 0.5, 1.0, 1.1)
    assert s.pso.polish_iterations == 3
    paper = PlannerSettings.from_parameters({"bpnn_refine_model": "paper",
                                             "bpnn_coupled_guard": False})
    assert paper.refine_model == "paper" and not paper.active_coupled_guard
    assert set(changed) | {"bpnn_refine_model", "bpnn_coupled_guard"} == set(SETTINGS_PARAMETERS)
    assert set(PARAMETER_FIELDS.values()) | {"pso"} <= {f.name for f in
                                                         dataclasses.fields(PlannerSettings)}


def test_a_default_band_out_of_range_is_refused_naming_its_parameter():
    with pytest.raises(ValueError, match=r"robustness.stiffness_uncertainty must be in \[0, 0.5\]"):
        PlannerSettings.from_parameters({"robustness.stiffness_uncertainty": 0.9})
    with pytest.raises(ValueError, match="robustness.payload band .0.5, 0.2. kg: payload_upper"):
        PlannerSettings.from_parameters({"robustness.payload_lower": 0.5,
                                         "robustness.payload_upper": 0.2})


def test_a_combination_the_refinement_would_ignore_is_refused():
    with pytest.raises(ValueError, match="blended_steps .4. has no effect with refine_model "
                                         "'paper'"):
        PlannerSettings.from_parameters({"bpnn_refine_model": "paper", "bpnn_blended_steps": 4})


def test_a_nested_section_and_a_node_section_are_read(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("flexarm/planner:\n  ros__parameters:\n    pso:\n      particles: 40\n"
                 "    bpnn_refine: 2\n")
    assert read_parameter_file(f) == {"pso.particles": 40, "bpnn_refine": 2}
    assert PlannerSettings.from_parameters(read_parameter_file(f)).pso.particles == 40


@pytest.mark.parametrize("text, message", [
    ("/**:\n  ros__parameters:\n    bpnn_refin: 3\n", "the planner node has no setting "
                                                      "'bpnn_refin'"),
    ("/**:\n  ros__parameters:\n    pso:\n      particle: 3\n", "no setting 'pso.particle'"),
    ("[1, 2]\n", "has no ros__parameters section for the planner node"),
    ("/**: [", "is not YAML"),
])
def test_a_bad_file_is_refused_with_one_message(tmp_path, text, message):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ConfigurationError, match=message):
        read_parameter_file(f)


def test_a_missing_file_is_refused():
    with pytest.raises(ConfigurationError, match="cannot read parameter file .*: No such file"):
        read_parameter_file(REPO / "config" / "no_such.yaml")
