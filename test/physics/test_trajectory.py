"""Trajectories (paper eq. 46-52): QC boundary conditions, C2 joins at knots,
JointTrajectory-style JSON round trip, at_time for any shape."""
from __future__ import annotations

import json

import numpy as np
import pytest

from flexarm_planner.planning.qc import (qc_trajectory, request_features, via_point_coefficients,
                                via_point_trajectory, x0_via_points)
from flexarm_planner.physics.trajectory import (Trajectory, quintic_coefficients, rest_state,
                                        via_point_times)

START = np.array([[0.1, 0.2, -1.0], [-0.3, 0.0, 0.5], [0.0, -0.4, 0.0]])  # (n, 3) non-rest
GOAL = np.array([[1.5, 0.0, 0.0], [-1.0, 0.3, 2.0], [2.0, 0.1, -0.5]])



def test_qc_meets_its_six_boundary_conditions():
    for T in (1.0, 0.7, 2.5):
        qc = qc_trajectory(START, GOAL, T)
        p0, v0, a0 = qc.at_time(0.0)
        c = qc.coefficients[0]                         # (n, 6)
        h = T
        pf = np.polynomial.polynomial.polyval(h, c.T)
        vf = np.polynomial.polynomial.polyval(h, (c[:, 1:] * np.arange(1, 6)).T)
        af = np.polynomial.polynomial.polyval(h, (c[:, 2:] * np.array([2, 6, 12, 20])).T)
        np.testing.assert_allclose(np.stack([p0, v0, a0], -1), START, atol=1e-12)
        np.testing.assert_allclose(np.stack([pf, vf, af], -1), GOAL, atol=1e-9)
        # at_time just before tf approaches the goal state (C2 polynomial).
        p, v, a = qc.at_time(T - 1e-9)
        np.testing.assert_allclose(p, GOAL[:, 0], atol=1e-7)
        np.testing.assert_allclose(v, GOAL[:, 1], atol=1e-6)
        np.testing.assert_allclose(a, GOAL[:, 2], atol=1e-5)
    assert qc.duration == 2.5


def test_quintic_derivatives_are_consistent():
    """Velocity and acceleration from at_time equal central differences of position."""
    qc = qc_trajectory(START, GOAL, 1.0)
    t = np.linspace(0.05, 0.95, 11)
    h = 1e-5
    p, v, a = qc.at_time(t)
    pp, vp, _ = qc.at_time(t + h)
    pm, vm, _ = qc.at_time(t - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), v, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose((vp - vm) / (2 * h), a, rtol=1e-6, atol=1e-7)


def test_x0_is_the_quintics_state_at_the_via_point_times_bit_for_bit():
    """X0 (eq. 51-52), compiled, equals Trajectory.at_time of the QC quintic exactly."""
    rng = np.random.default_rng(4)
    for n_via, T in ((3, 1.0), (5, 2.3), (1, 0.4)):
        start, goal = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        p, v, a = qc_trajectory(start, goal, T).at_time(via_point_times(0.0, T, n_via)[1:-1])
        assert np.array_equal(x0_via_points(start, goal, T, n_via), np.stack([p, v, a], axis=-1))


def test_via_point_knots_join_c2():
    rng = np.random.default_rng(0)
    x0 = x0_via_points(START, GOAL, 1.0)
    assert x0.shape == (3, 3, 3)
    via = x0 + rng.normal(scale=[0.1, 0.5, 3.0], size=x0.shape)
    traj = via_point_trajectory(START, GOAL, via, 1.0)
    times = via_point_times(0.0, 1.0)
    np.testing.assert_allclose(times, [0, 0.25, 0.5, 0.75, 1.0], rtol=1e-15)
    np.testing.assert_allclose(traj.knot_times, times)
    c = traj.coefficients                                # (K, n, 6)
    K = c.shape[0]
    for s in range(K):
        h = times[s + 1] - times[s]
        pv = [np.polynomial.polynomial.polyval(h, c[s].T),
              np.polynomial.polynomial.polyval(h, (c[s, :, 1:] * np.arange(1, 6)).T),
              np.polynomial.polynomial.polyval(h, (c[s, :, 2:] * [2, 6, 12, 20]).T)]
        end_of_s = np.stack(pv, -1)
        # Segment s ends at knot s+1 exactly, and segment s+1 starts there.
        np.testing.assert_allclose(end_of_s, traj.knots[s + 1], atol=1e-9)
        if s + 1 < K:
            start_next = np.stack([c[s + 1, :, 0], c[s + 1, :, 1], 2 * c[s + 1, :, 2]], -1)
            np.testing.assert_allclose(start_next, traj.knots[s + 1], atol=1e-12)
    # Across each interior knot at_time is continuous in position, velocity, acceleration.
    for tk in times[1:-1]:
        left = np.stack(traj.at_time(tk - 1e-10), -1)
        right = np.stack(traj.at_time(tk + 1e-10), -1)
        np.testing.assert_allclose(left, right, atol=1e-6)
        np.testing.assert_allclose(np.stack(traj.at_time(tk), -1), traj.knots[list(times).index(tk)],
                                   atol=1e-9)
    # The via-point trajectory through X0 is the QC quintic itself.
    qc = qc_trajectory(START, GOAL, 1.0)
    through_x0 = via_point_trajectory(START, GOAL, x0, 1.0)
    t = np.linspace(0, 1, 101)
    for a, b in zip(through_x0.at_time(t), qc.at_time(t)):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_batched_coefficients_match_single():
    rng = np.random.default_rng(1)
    x0 = x0_via_points(START, GOAL, 1.0)
    via = x0 + rng.normal(scale=0.05, size=(7,) + x0.shape)
    times, coeffs = via_point_coefficients(START, GOAL, via, 1.0)
    assert coeffs.shape == (7, 4, 3, 6)
    for b in (0, 6):
        np.testing.assert_allclose(coeffs[b], via_point_trajectory(START, GOAL, via[b], 1.0).coefficients,
                                   rtol=1e-14, atol=1e-14)
    knots = np.concatenate([START[None], via[3], GOAL[None]])
    np.testing.assert_allclose(quintic_coefficients(times, knots), coeffs[3], rtol=1e-14, atol=1e-14)


def test_json_round_trip_exact():
    rng = np.random.default_rng(2)
    via = x0_via_points(START, GOAL, 1.3) + rng.normal(scale=0.1, size=(3, 3, 3))
    traj = via_point_trajectory(START, GOAL, via, 1.3, joint_names=["s", "e", "w"])
    text = traj.to_json()
    back = Trajectory.from_json(text)
    assert back == traj
    np.testing.assert_array_equal(back.knots, traj.knots)
    np.testing.assert_array_equal(back.knot_times, traj.knot_times)
    np.testing.assert_array_equal(back.coefficients, traj.coefficients)
    assert back.joint_names == ["s", "e", "w"]
    doc = json.loads(text)
    assert set(doc) == {"joint_names", "points"}
    assert len(doc["points"]) == 5
    assert set(doc["points"][0]) == {"time_from_start", "positions", "velocities", "accelerations"}
    # Missing velocities/accelerations mean zero (positions-only JointTrajectory).
    doc2 = {"joint_names": ["a"], "points": [{"time_from_start": 0.0, "positions": [0.0]},
                                             {"time_from_start": 1.0, "positions": [1.0]}]}
    t2 = Trajectory.from_dict(doc2)
    np.testing.assert_array_equal(t2.knots[:, :, 1:], 0.0)
    with pytest.raises(ValueError):
        Trajectory.from_dict({"points": []})


def test_at_time_shapes_and_holding():
    qc = qc_trajectory(rest_state([0, 0, 0]), rest_state([1.5, -1.0, 2.0]), 1.0)
    p, v, a = qc.at_time(0.5)
    assert p.shape == v.shape == a.shape == (3,)
    np.testing.assert_allclose(p, [0.75, -0.5, 1.0], atol=1e-14)   # symmetric rest-to-rest
    p, v, a = qc.at_time(np.zeros((2, 3, 4)))
    assert p.shape == (2, 3, 4, 3)
    p, _, _ = qc.at_time(np.array(0.25))
    assert p.shape == (3,)
    p, _, _ = qc.at_time([0.1, 0.2])
    assert p.shape == (2, 3)
    t = np.linspace(0, 1, 12).reshape(3, 4)
    p, v, a = qc.at_time(t)
    for idx in np.ndindex(3, 4):
        ps, vs, as_ = qc.at_time(float(t[idx]))
        np.testing.assert_array_equal(p[idx], ps)
        np.testing.assert_array_equal(a[idx], as_)
    # Before the start the start state is held; after the end the goal is held at rest.
    p, v, a = qc.at_time(-1.0)
    np.testing.assert_array_equal(p, [0, 0, 0])
    p, v, a = qc.at_time(5.0)
    np.testing.assert_allclose(p, [1.5, -1.0, 2.0], atol=1e-12)
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)


def test_trajectory_validation():
    k = rest_state([0.0, 1.0])
    with pytest.raises(ValueError):
        Trajectory([0.0, 0.0], np.stack([k, k]))             # not increasing
    with pytest.raises(ValueError):
        Trajectory([0.0], k[None])                            # one knot
    with pytest.raises(ValueError):
        Trajectory([0.0, 1.0], np.stack([k, k * np.nan]))     # NaN
    with pytest.raises(ValueError):
        Trajectory([0.0, 1.0], np.stack([k, k]), joint_names=["a"])


def test_request_features_layout():
    Q = request_features(START, GOAL, 1.0)
    assert Q.shape == (3, 8)
    np.testing.assert_array_equal(Q[:, :3], START)
    np.testing.assert_array_equal(Q[:, 3], 0.0)
    np.testing.assert_array_equal(Q[:, 4:7], GOAL)
    np.testing.assert_array_equal(Q[:, 7], 1.0)
