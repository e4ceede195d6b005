"""Arm parameters (issue 3, item 1): eq. 68 defaults, validation naming the field,
YAML round trip in the ROS parameters layout, stable fingerprint."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flexarm_planner.physics.arm import (STIFFNESS_FORMULAS, ArmParameterError, ArmParameters,
                                 default_arm, load_arm, save_arm)

REPO = Path(__file__).resolve().parents[2]


def test_defaults_are_eq68():
    arm = default_arm()
    assert arm.n == 3
    np.testing.assert_array_equal(arm.lengths, [2.0, 1.0, 1.0])
    np.testing.assert_array_equal(arm.masses, [100.0, 50.0, 250.0])
    np.testing.assert_array_equal(arm.centroids, [1.0, 0.5, 1.0])
    assert arm.youngs_modulus == 0.7e11
    assert arm.stiffness_formula == "cantilever_3EI_over_l"
    # k_i = 3 E I_i / l_i = [3.15e5, 4.2e5, 2.1e5] N m/rad (spec).
    np.testing.assert_allclose(arm.stiffness, [3.15e5, 4.2e5, 2.1e5], rtol=1e-12)
    np.testing.assert_allclose(arm.lower, [-0.75 * math.pi] * 3, rtol=1e-15)
    np.testing.assert_allclose(arm.upper, [0.75 * math.pi] * 3, rtol=1e-15)


def test_alternative_stiffness_formula_and_override():
    arm = dataclasses.replace(default_arm(), stiffness_formula="guided_12EI_over_l")
    np.testing.assert_allclose(arm.stiffness, 4 * np.array([3.15e5, 4.2e5, 2.1e5]), rtol=1e-12)
    arm = dataclasses.replace(default_arm(), stiffness_override=(1.0, 2.0, 3.0))
    np.testing.assert_array_equal(arm.stiffness, [1.0, 2.0, 3.0])
    assert set(STIFFNESS_FORMULAS) >= {"cantilever_3EI_over_l", "guided_12EI_over_l"}


def test_scaled_copy():
    arm = default_arm().scaled(stiffness_factor=0.5, payload_factor=2.0)
    np.testing.assert_allclose(arm.stiffness, 0.5 * default_arm().stiffness, rtol=1e-15)
    assert arm.masses == (100.0, 50.0, 500.0)


def _bad(**changes):
    return dataclasses.replace(default_arm(), **changes)


@pytest.mark.parametrize("changes, field", [
    (dict(lengths=(2.0, 0.0, 1.0)), "lengths"),
    (dict(lengths=(2.0, -1.0, 1.0)), "lengths"),
    (dict(masses=(100.0, 50.0, 0.0)), "masses"),
    (dict(masses=(-1.0, 50.0, 250.0)), "masses"),
    (dict(area_moments=(0.0, 2e-6, 1e-6)), "area_moments"),
    (dict(centroids=(1.0, 1.5, 1.0)), "centroids"),      # beyond link 2 (l2 = 1)
    (dict(centroids=(-0.1, 0.5, 1.0)), "centroids"),
    (dict(masses=(100.0, 50.0)), "masses"),              # wrong list length
    (dict(centroids=(1.0, 0.5, 1.0, 1.0)), "centroids"),
    (dict(area_moments=(3e-6,)), "area_moments"),
    (dict(joint_names=("a", "b")), "joint_names"),
    (dict(joint_lower_limits=(-1.0, -1.0)), "joint_lower_limits"),
    (dict(lengths=(2.0, float("nan"), 1.0)), "lengths"),  # NaN
    (dict(masses=(100.0, float("inf"), 250.0)), "masses"),
    (dict(centroids=(float("nan"), 0.5, 1.0)), "centroids"),
    (dict(youngs_modulus=float("nan")), "youngs_modulus"),
    (dict(youngs_modulus=0.0), "youngs_modulus"),
    (dict(stiffness_formula="euler_bernoulli_magic"), "stiffness_formula"),
    (dict(stiffness_override=(1.0, -2.0, 3.0)), "stiffness_override"),
    (dict(joint_lower_limits=(1.0, -1.0, -1.0), joint_upper_limits=(0.5, 1.0, 1.0)),
     "joint_lower_limits"),
    (dict(masses=("heavy", 50.0, 250.0)), "masses"),
])
def test_bad_parameters_name_the_field(changes, field):
    with pytest.raises(ArmParameterError, match=field):
        _bad(**changes)


def test_bad_values_from_dict_name_the_field():
    d = default_arm().to_dict()
    d["masses"] = [100.0, float("nan"), 250.0]
    with pytest.raises(ArmParameterError, match="masses"):
        ArmParameters.from_dict(d)
    d = default_arm().to_dict()
    d["youngs_modulus"] = "stiff"
    with pytest.raises(ArmParameterError, match="youngs_modulus"):
        ArmParameters.from_dict(d)
    d = default_arm().to_dict()
    d["mass"] = [1.0, 2.0, 3.0]  # typo of a field name
    with pytest.raises(ArmParameterError, match="mass"):
        ArmParameters.from_dict(d)


def test_error_is_a_value_error():
    assert issubclass(ArmParameterError, ValueError)


def test_project_config_loads_to_the_default_arm():
    arm = load_arm(REPO / "config" / "arm.yaml")
    assert arm == default_arm()
    assert arm.fingerprint() == default_arm().fingerprint()


def test_yaml_round_trip_ros_layout(tmp_path):
    import yaml

    arm = dataclasses.replace(default_arm(), masses=(101.5, 49.25, 250.0),
                              joint_names=("shoulder", "elbow", "wrist"))
    path = tmp_path / "arm.yaml"
    save_arm(arm, path)
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == ["/**"]
    assert set(doc["/**"]["ros__parameters"]) == {"arm"}
    assert doc["/**"]["ros__parameters"]["arm"]["masses"] == [101.5, 49.25, 250.0]
    back = load_arm(path)
    assert back == arm
    assert back.fingerprint() == arm.fingerprint()
    # A hand-written config in the same layout (as in config/arm.yaml), with a node name key.
    path2 = tmp_path / "arm2.yaml"
    path2.write_text(
        "flexarm_sim:\n"
        "  ros__parameters:\n"
        "    arm:\n"
        "      joint_names: [j1, j2]\n"
        "      lengths: [1.5, 1.0]\n"
        "      masses: [80.0, 40.0]\n"
        "      centroids: [0.75, 1.0]\n"
        "      area_moments: [3.0e-6, 1.0e-6]\n"
        "      youngs_modulus: 7.0e10\n"
        "      stiffness_formula: cantilever_3EI_over_l\n"
        "      joint_lower_limits: [-2.0, -2.0]\n"
        "      joint_upper_limits: [2.0, 2.0]\n")
    arm2 = load_arm(path2)
    assert arm2.n == 2
    np.testing.assert_allclose(arm2.stiffness, [3 * 7e10 * 3e-6 / 1.5, 3 * 7e10 * 1e-6 / 1.0],
                               rtol=1e-12)


def test_load_arm_errors(tmp_path):
    with pytest.raises(ArmParameterError, match="not found"):
        load_arm(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    arm:\n      masses: [1.0, -2.0, 3.0]\n")
    with pytest.raises(ArmParameterError, match="masses"):
        load_arm(bad)


def test_fingerprint_stable_and_sensitive(tmp_path):
    arm = default_arm()
    fp = arm.fingerprint()
    assert isinstance(fp, str) and len(fp) == 16
    assert default_arm().fingerprint() == fp          # deterministic
    save_arm(arm, tmp_path / "a.yaml")
    assert load_arm(tmp_path / "a.yaml").fingerprint() == fp
    # Renaming joints does not change the physics.
    assert dataclasses.replace(arm, joint_names=("x", "y", "z")).fingerprint() == fp
    # Any physical change does.
    assert dataclasses.replace(arm, masses=(100.0, 50.0, 250.001)).fingerprint() != fp
    assert dataclasses.replace(arm, stiffness_formula="guided_12EI_over_l").fingerprint() != fp
    assert arm.scaled(stiffness_factor=0.9).fingerprint() != fp
    # Float noise from a YAML round trip (below 12 significant digits) is ignored.
    noisy = dataclasses.replace(arm, lengths=(2.0 * (1 + 1e-15), 1.0, 1.0))
    assert noisy.fingerprint() == fp
