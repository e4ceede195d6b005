"""Arm parameters (issue 3, item 1): eq. 68 defaults, validation naming the field,
YAML round trip in the ROS parameters layout, stable fingerprint."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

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
    (dict(stiffness_override=(1.0, -2.0, 3.0)), r"stiffness\[1\] = -2.0: every spring"),
    (dict(payload=-0.5), "payload = -0.5"),
    (dict(payload=float("nan")), "payload"),
    (dict(damping_ratios=(0.01, 0.02)), "damping_ratios: expected 3"),
    (dict(damping_ratios=(0.01, 1.5, 0.0)), r"damping_ratios\[1\] = 1.5"),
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


# ---------------------------------------------------------------- arms that are not the paper's
EXAMPLE_ARMS = {2: "two_link_lab.yaml", 4: "four_link_boom.yaml"}


def _stiffness_file(tmp_path, **fields):
    arm = {"joint_names": ["a", "b"], "lengths": [0.6, 0.5], "masses": [1.5, 0.8],
           "centroids": [0.3, 0.25], "stiffness": [450.0, 130.0],
           "joint_lower_limits": [-2.0, -2.0], "joint_upper_limits": [2.0, 2.0]}
    arm.update(fields)
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"arm": arm}}}))
    return path


@pytest.mark.parametrize("n, name", sorted(EXAMPLE_ARMS.items()))
def test_example_arm_files_load(n, name):
    arm = load_arm(REPO / "config" / "arms" / name)
    assert arm.n == n
    assert np.all(arm.stiffness > 0) and np.all(np.isfinite(arm.motion_limits))


def test_springs_given_as_stiffness_need_no_area_moments(tmp_path):
    arm = load_arm(_stiffness_file(tmp_path))
    np.testing.assert_array_equal(arm.stiffness, [450.0, 130.0])
    assert arm.area_moments is None
    save_arm(arm, tmp_path / "again.yaml")
    assert load_arm(tmp_path / "again.yaml") == arm


def test_stiffness_and_its_old_name_together_are_refused(tmp_path):
    with pytest.raises(ArmParameterError, match="give the springs once"):
        load_arm(_stiffness_file(tmp_path, stiffness_override=[1.0, 2.0]))


@pytest.mark.parametrize("fields, message", [
    (dict(stiffness=[450.0, -1.0]), r"stiffness\[1\] = -1.0: every spring stiffness"),
    (dict(stiffness=[450.0]), "stiffness_override: expected 2 values"),
    (dict(masses=[1.5]), "masses: expected 2 values"),
    (dict(centroids=[0.3, 0.6]), r"centroids\[1\] = 0.6: centroid must lie on the link"),
    (dict(lengths=[], masses=[], centroids=[], stiffness=[], joint_names=[],
          joint_lower_limits=[], joint_upper_limits=[]), "the arm has 0 links"),
    (dict(lengths=[0.5] * 7, masses=[1.0] * 7, centroids=[0.2] * 7, stiffness=[100.0] * 7,
          joint_names=list("abcdefg"), joint_lower_limits=[-1.0] * 7,
          joint_upper_limits=[1.0] * 7), "the arm has 7 links; flexarm plans arms of 1 to 6"),
    (dict(payload=-1.0), "payload = -1.0"),
])
def test_bad_arm_files_get_one_precise_message(tmp_path, fields, message):
    with pytest.raises(ArmParameterError, match=message):
        load_arm(_stiffness_file(tmp_path, **fields))


def test_no_springs_at_all_is_refused():
    with pytest.raises(ArmParameterError, match="area_moments: needed unless"):
        ArmParameters(lengths=(1.0,), masses=(1.0,), centroids=(0.5,), area_moments=None,
                      joint_names=("a",), joint_lower_limits=(-1.0,), joint_upper_limits=(1.0,))


def test_tip_payload_is_a_point_mass_at_the_tip():
    # A payload at the tip of a link whose centroid is at its tip adds its mass at the same
    # point: the lumped model is exact there, M(theta) grows by m_p times the tip's terms.
    from flexarm_planner.physics.dynamics import mass_matrix
    arm = default_arm()                      # link 3's centroid is at its tip (1.0 of 1.0 m)
    loaded = dataclasses.replace(arm, payload=50.0)
    heavier = dataclasses.replace(arm, masses=(100.0, 50.0, 300.0))
    theta = np.array([0.3, -0.7, 1.1])
    np.testing.assert_allclose(mass_matrix(loaded, theta), mass_matrix(heavier, theta),
                               rtol=1e-14)
    # elsewhere the pair's common centroid: (m lg + m_p l) / (m + m_p)
    two = load_arm(REPO / "config" / "arms" / "two_link_lab.yaml")
    m, lg = dataclasses.replace(two, payload=0.4).effective_masses
    assert m[-1] == pytest.approx(1.2)
    assert lg[-1] == pytest.approx((0.8 * 0.25 + 0.4 * 0.5) / 1.2)
    assert m[0] == 1.5 and lg[0] == 0.3


def test_payload_changes_the_fingerprint_damping_does_not():
    arm = default_arm()
    assert dataclasses.replace(arm, payload=10.0).fingerprint() != arm.fingerprint()
    assert dataclasses.replace(arm, damping_ratios=(0.01,) * 3).fingerprint() == arm.fingerprint()


def test_damping_coefficient_of_one_link_is_two_zeta_sqrt_k_inertia():
    arm = ArmParameters(lengths=(1.0,), masses=(2.0,), centroids=(0.5,), area_moments=None,
                        stiffness_override=(800.0,), damping_ratios=(0.05,),
                        joint_names=("a",), joint_lower_limits=(-1.0,), joint_upper_limits=(1.0,))
    # one link: M_11 = m lg^2 = 0.5 kg m^2, c = 2 zeta sqrt(k M_11) = 0.1 * 20
    from flexarm_planner.physics.dynamics import damping_coefficients
    np.testing.assert_allclose(damping_coefficients(arm), [2.0], rtol=1e-14)
    assert arm.damped
    assert not default_arm().damped


def test_a_pickled_arm_keeps_its_read_only_kernel_arrays():
    """An arm sent to a spawned worker (the evaluation's processes) is equal to the original
    and its kernel arrays are read-only again: the compiled kernels are typed by that flag, and
    writable arrays missed the ahead-of-time copies, so each worker compiled numba's (about a
    minute per fresh worker)."""
    import pickle

    arm = default_arm()
    arm.arrays()  # cached before pickling, as a planner's arm is
    back = pickle.loads(pickle.dumps(arm))
    assert back == arm and back.fingerprint() == arm.fingerprint()
    assert all(not a.flags.writeable for a in back.arrays())
