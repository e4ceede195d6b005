"""Motor limits (issue 15, item 1): per-joint velocity, acceleration and torque limits in the
arm parameters, the dense compiled check, and the shortest feasible quintic duration."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexarm_planner.physics.arm import (MOTION_LIMIT_FIELDS, PAPER_ACCELERATION_LIMITS,
                                         PAPER_TORQUE_LIMITS, PAPER_VELOCITY_LIMITS,
                                         ArmParameterError, ArmParameters, default_arm, load_arm,
                                         save_arm)
from flexarm_planner.physics.dynamics import inverse_dynamics
from flexarm_planner.physics.limits import (check_trajectory, limit_ratio, motion_peaks,
                                            shortest_feasible_duration)
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.qc import qc_trajectory


def test_default_arm_has_the_derived_limits_and_keeps_its_fingerprint():
    arm = default_arm()
    np.testing.assert_array_equal(arm.motion_limits, [PAPER_VELOCITY_LIMITS,
                                                      PAPER_ACCELERATION_LIMITS,
                                                      PAPER_TORQUE_LIMITS])
    assert arm.motion_limits.shape == (3, 3) and not arm.motion_limits.flags.writeable
    # motor limits constrain plans, not the physics: the trained model's arm is the same
    unlimited = ArmParameters()
    assert np.all(np.isinf(unlimited.motion_limits))
    assert unlimited.fingerprint() == arm.fingerprint() == "4262fab6c303efcc"


def test_limits_round_trip_through_yaml_including_no_limit(tmp_path):
    arm = dataclasses.replace(default_arm(), velocity_limits=(1.0, math.inf, 3.0))
    save_arm(arm, tmp_path / "arm.yaml")
    back = load_arm(tmp_path / "arm.yaml")
    assert back == arm
    assert back.velocity_limits[1] == math.inf


@pytest.mark.parametrize("field, value, match", [
    ("velocity_limits", (1.0, 2.0), r"velocity_limits: expected 3 values"),
    ("torque_limits", (1.0, 0.0, 3.0), r"torque_limits\[1\] = 0.0: must be positive \(N m"),
    ("acceleration_limits", (-1.0, 1.0, 1.0), r"acceleration_limits\[0\] = -1.0: must be positive"),
    ("velocity_limits", (1.0, -math.inf, 1.0), r"velocity_limits\[1\] = -inf: must be positive"),
    ("velocity_limits", (1.0, math.nan, 1.0), r"velocity_limits\[1\]: must be finite"),
    ("acceleration_limits", (1.0, "fast", 1.0), r"acceleration_limits\[1\]: expected a number"),
    ("torque_limits", "big", r"torque_limits: expected a list of numbers"),
])
def test_bad_limits_name_the_field_and_index(field, value, match):
    with pytest.raises(ArmParameterError, match=match):
        dataclasses.replace(default_arm(), **{field: value})


def test_loader_names_a_bad_limit_in_the_file(tmp_path):
    p = tmp_path / "arm.yaml"
    p.write_text("/**:\n  ros__parameters:\n    arm:\n      torque_limits: [1.0e5, -3.0, 1.0e4]\n")
    with pytest.raises(ArmParameterError, match=r"torque_limits\[1\] = -3.0: must be positive"):
        load_arm(p)


def test_qc_peaks_match_the_closed_form_and_the_inverse_dynamics():
    # The figures: QC from rest at 0 to [1.5, -1.0, 2.0] in 1 s peaks at
    # 1.875 d rad/s and 10/sqrt(3) d rad/s^2 (d the displacement) and [37.5, 17.6, 8.7] kN m.
    arm = default_arm()
    goal = np.array([1.5, -1.0, 2.0])
    traj = qc_trajectory(rest_state(np.zeros(3)), rest_state(goal), 1.0)
    peaks, times = motion_peaks(arm, traj.knot_times, traj.coefficients, samples=2001)
    np.testing.assert_allclose(peaks[0], 1.875 * np.abs(goal), rtol=1e-9)
    np.testing.assert_allclose(peaks[1], 10 / math.sqrt(3) * np.abs(goal), rtol=1e-5)
    t = np.linspace(0.0, 1.0, 2001)
    tau = inverse_dynamics(arm, *traj.at_time(t))
    np.testing.assert_allclose(peaks[2], np.abs(tau).max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(peaks[2], [37.5e3, 17.6e3, 8.7e3], rtol=0.01)
    np.testing.assert_allclose(times[0], 0.5)


def test_check_names_the_worst_quantity_and_joint():
    arm = dataclasses.replace(default_arm(), velocity_limits=(14.0, 1.0, 13.0))
    traj = qc_trajectory(rest_state(np.zeros(3)), rest_state([1.5, -1.0, 2.0]), 1.0,
                         arm.joint_names)
    v = check_trajectory(arm, traj)
    assert (v.quantity, v.joint, v.joint_name) == ("velocity", 1, "joint2")
    assert v.value == pytest.approx(1.875) and v.limit == 1.0 and v.ratio == pytest.approx(1.875)
    assert "velocity of joint 2 (joint2) reaches 1.875 rad/s" in v.message
    assert check_trajectory(default_arm(), traj) is None
    # a batch: the same trajectory twice, and once 3x faster (9 x the torque)
    fast = qc_trajectory(rest_state(np.zeros(3)), rest_state([1.5, -1.0, 2.0]), 1.0 / 3.0)
    r = limit_ratio(default_arm(), fast.knot_times, fast.coefficients[None])
    assert r.shape == (1,) and r[0] > 1.0
    v = check_trajectory(default_arm(), fast)
    assert v.quantity in ("acceleration", "torque")


def test_the_paper_motions_keep_the_defaults_with_margin():
    # the far corner of the paper's goal box is the hardest database motion (tools/derive_limits.py)
    arm = default_arm()
    corner = np.full(3, -0.75 * math.pi)
    traj = qc_trajectory(rest_state(np.zeros(3)), rest_state(corner), 1.0)
    assert float(limit_ratio(arm, traj.knot_times, traj.coefficients)) < 0.8


@pytest.mark.parametrize("goal", [[1.5, -1.0, 2.0], [-2.3, -2.3, -2.3], [0.0, 0.0, 0.3]])
def test_shortest_feasible_duration_is_the_boundary_of_feasibility(goal):
    arm = default_arm()
    s, g = rest_state(np.zeros(3)), rest_state(goal)
    T = shortest_feasible_duration(arm, s, g)
    assert T == pytest.approx(round(T, 3))

    def ratio(d):
        tr = qc_trajectory(s, g, d)
        return float(limit_ratio(arm, tr.knot_times, tr.coefficients))

    assert ratio(T) <= 1.0 < ratio(T - 1e-3)


def test_shortest_feasible_duration_with_boundary_rates_uses_the_search():
    arm = default_arm()
    s = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 10.0], [0.0, -1.0, 0.0]])
    g = rest_state([1.0, 1.0, 1.0])
    T = shortest_feasible_duration(arm, s, g)
    tr = qc_trajectory(s, g, T)
    assert float(limit_ratio(arm, tr.knot_times, tr.coefficients)) <= 1.0
    tr = qc_trajectory(s, g, T - 1e-3)
    assert float(limit_ratio(arm, tr.knot_times, tr.coefficients)) > 1.0


def test_no_limits_means_any_duration():
    arm = ArmParameters()
    assert shortest_feasible_duration(arm, rest_state(np.zeros(3)), rest_state([2.0] * 3)) == 1e-3


def test_an_arm_file_without_motor_limits_has_none(tmp_path):
    p = tmp_path / "arm.yaml"
    p.write_text("/**:\n  ros__parameters:\n    arm:\n      lengths: [1.5, 1.0]\n"
                 "      masses: [80.0, 40.0]\n      centroids: [0.75, 1.0]\n"
                 "      area_moments: [3.0e-6, 1.0e-6]\n      joint_lower_limits: [-2.0, -2.0]\n"
                 "      joint_upper_limits: [2.0, 2.0]\n      joint_names: [a, b]\n")
    arm = load_arm(p)
    assert arm.motion_limits.shape == (3, 2) and np.all(np.isinf(arm.motion_limits))
    assert set(MOTION_LIMIT_FIELDS) <= set(arm.to_dict())
