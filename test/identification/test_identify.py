"""Identification of the springs from a measured response (issue 31, item 2): the fit recovers
the true arm's stiffness and damping from a simulated recording, and refuses recordings that
cannot determine them with one precise message each."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexarm_planner.identification.excitation import (ExcitationSettings, excitation_trajectory,
                                                       modal_frequencies)
from flexarm_planner.identification.fit import (FitSettings, IdentificationError,
                                                IdentificationOutcome, identify)
from flexarm_planner.identification.recording import Recording, RecordingError, load_recording
from flexarm_planner.physics.arm import default_arm, load_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.dynamics import joint_torques, mass_matrix
from flexarm_planner.physics.limits import motion_peaks

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

TWO = load_arm(REPO / "config" / "arms" / "two_link_lab.yaml")


def _true_arm(nominal, factors, zeta):
    return dataclasses.replace(nominal, stiffness_override=tuple(nominal.stiffness * factors),
                               damping_ratios=tuple(zeta))


def _record(true, traj, rate=1000.0, noise=0.0, seed=0, effort=False):
    dt = 1e-4
    resp = simulate(true, traj, dt=dt, record_every=int(round(1.0 / (rate * dt))))
    rng = np.random.default_rng(seed)

    def noisy(x):
        return x + rng.normal(size=x.shape) * noise * np.sqrt(np.mean(x ** 2, axis=0))

    tau = noisy(joint_torques(true, resp.delta, resp.delta_rate)) if effort else None
    return Recording(resp.t, resp.theta, noisy(resp.delta), tau)


@pytest.fixture(scope="module")
def two_link():
    traj = excitation_trajectory(TWO)
    true = _true_arm(TWO, np.array([0.8, 1.2]), [0.01, 0.02])
    return traj, true


def test_excitation_keeps_the_motor_limits_and_comes_back_to_rest():
    traj = excitation_trajectory(TWO)
    peaks, _ = motion_peaks(TWO, traj.knot_times, traj.coefficients)
    assert np.all(peaks <= TWO.motion_limits)
    pos, vel, acc = traj.at_time(np.array([0.0, traj.duration]))
    np.testing.assert_array_equal(pos[0], pos[1])
    assert np.all(vel == 0) and np.all(acc == 0)
    assert traj.duration <= ExcitationSettings().max_duration + 1e-9


def test_modal_frequencies_of_one_link_are_sqrt_k_over_inertia():
    from flexarm_planner.physics.arm import ArmParameters
    arm = ArmParameters(lengths=(1.0,), masses=(2.0,), centroids=(0.5,), area_moments=None,
                        stiffness_override=(800.0,), joint_names=("a",),
                        joint_lower_limits=(-1.0,), joint_upper_limits=(1.0,))
    assert modal_frequencies(arm, np.zeros(1))[0] == pytest.approx(40.0 / (2 * np.pi))


def test_noise_free_recording_gives_the_true_springs(two_link):
    traj, true = two_link
    result = identify(TWO, _record(true, traj))
    np.testing.assert_allclose(result.arm.stiffness, true.stiffness, rtol=2e-3)
    np.testing.assert_allclose(result.arm.damping_ratios, true.damping_ratios, atol=5e-4)
    # everything the fit does not touch is the nominal arm's
    assert result.arm.masses == TWO.masses and result.arm.lengths == TWO.lengths
    assert result.residual < 1e-3


def test_noisy_recording_within_two_percent(two_link):
    traj, true = two_link
    result = identify(TWO, _record(true, traj, noise=0.02, seed=3))
    np.testing.assert_allclose(result.arm.stiffness, true.stiffness, rtol=0.02)
    assert np.all(result.stiffness_std > 0)


def test_identified_arm_reproduces_the_recording(two_link):
    # an independent check of the fit: the coupled model with the identified parameters,
    # integrated along the excitation, gives the recorded deflections back
    traj, true = two_link
    rec = _record(true, traj)
    fitted = identify(TWO, rec).arm
    model = simulate(fitted, traj, dt=1e-4, record_every=10)
    nominal = simulate(TWO, traj, dt=1e-4, record_every=10)
    err = np.sqrt(np.mean((model.delta - rec.deflection) ** 2))
    err_nominal = np.sqrt(np.mean((nominal.delta - rec.deflection) ** 2))
    scale = np.sqrt(np.mean(rec.deflection ** 2))
    assert err < 0.05 * scale < err_nominal


def test_too_short_recording_is_refused(two_link):
    traj, true = two_link
    rec = _record(true, traj)
    keep = rec.t < 1.5
    short = Recording(rec.t[keep], rec.theta[keep], rec.deflection[keep])
    with pytest.raises(IdentificationError, match="s of free vibration .* at least") as info:
        identify(TWO, short)
    assert info.value.outcome is IdentificationOutcome.TOO_SHORT


def test_undersampled_recording_is_refused(two_link):
    traj, true = two_link
    with pytest.raises(IdentificationError, match="sampled at 50 Hz, too slow") as info:
        identify(TWO, _record(true, traj, rate=50.0))
    assert info.value.outcome is IdentificationOutcome.UNDERSAMPLED


def test_saturated_sensor_is_refused(two_link):
    traj, true = two_link
    rec = _record(true, traj)
    limit = 0.5 * np.abs(rec.deflection[:, 1]).max()
    clipped = rec.deflection.copy()
    clipped[:, 1] = np.clip(clipped[:, 1], -limit, limit)
    with pytest.raises(IdentificationError, match="joint 2 is saturated") as info:
        identify(TWO, Recording(rec.t, rec.theta, clipped))
    assert info.value.outcome is IdentificationOutcome.SATURATED


def test_a_mode_left_unexcited_is_refused():
    # free vibration of the first mode alone, at a fixed pose: the second is never excited
    theta = np.zeros(2)
    M = mass_matrix(TWO, theta)
    w2, shapes = np.linalg.eig(np.linalg.solve(M, np.diag(TWO.stiffness)))
    j = int(np.argmin(w2.real))
    t = np.arange(0.0, 10.0, 1e-3)
    deflection = 1e-3 * np.outer(np.cos(np.sqrt(w2[j].real) * t), shapes[:, j].real)
    rec = Recording(t, np.zeros((t.size, 2)), deflection)
    with pytest.raises(IdentificationError, match="mode 2 of the arm .* is not excited") as info:
        identify(TWO, rec)
    assert info.value.outcome is IdentificationOutcome.NOT_EXCITED


def test_recording_of_another_arm_is_refused(two_link):
    traj, true = two_link
    with pytest.raises(IdentificationError, match="recording has 2 joints, the arm 3"):
        identify(default_arm(), _record(true, traj))


def test_recording_round_trip_and_bad_files(tmp_path, two_link):
    traj, true = two_link
    rec = _record(true, traj, rate=200.0)
    rec.save(tmp_path / "rec.npz")
    back = load_recording(tmp_path / "rec.npz")
    np.testing.assert_array_equal(back.deflection, rec.deflection)
    with pytest.raises(RecordingError, match="recording not found"):
        load_recording(tmp_path / "missing.npz")
    with pytest.raises(RecordingError, match="strictly increasing"):
        Recording([0.0, 0.0], np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(RecordingError, match="finite"):
        Recording([0.0, 1.0], np.zeros((2, 2)), np.full((2, 2), np.nan))


# ------------------------------------------------------------------ the payload (joint torques)

def test_joint_torques_are_what_the_springs_and_dampers_transmit():
    true = _true_arm(TWO, np.array([0.8, 1.2]), [0.01, 0.02])
    tau = joint_torques(true, np.array([1e-3, -2e-3]), np.array([0.1, 0.0]))
    c = np.asarray(true.damping_ratios) * 2.0 * np.sqrt(
        true.stiffness * np.diag(mass_matrix(true, np.zeros(2))))
    np.testing.assert_allclose(tau, true.stiffness * [1e-3, -2e-3] + c * [0.1, 0.0])
    given = joint_torques(true, np.array([1e-3, -2e-3]), np.array([0.1, 0.0]), damping=c)
    np.testing.assert_allclose(given, tau, rtol=1e-12)


@pytest.mark.parametrize("family", ["two_link", "four_link"])
def test_payload_within_five_percent_from_noisy_joint_torques(family):
    nominal = TWO if family == "two_link" else load_arm(REPO / "config" / "arms" /
                                                        "four_link_boom.yaml")
    factors = np.linspace(0.8, 1.2, nominal.n)
    true = dataclasses.replace(_true_arm(nominal, factors, [0.01] * nominal.n),
                               payload=0.3 * nominal.masses[-1])
    rec = _record(true, excitation_trajectory(nominal), noise=0.02, seed=5, effort=True)
    result = identify(nominal, rec)
    assert result.payload_std is not None and result.payload_std > 0
    assert result.arm.payload == pytest.approx(true.payload, rel=0.05)
    # with the payload's inertia the springs come out as without one
    np.testing.assert_allclose(result.arm.stiffness, true.stiffness, rtol=0.02)


def test_without_the_payload_the_springs_absorb_its_inertia():
    # the same recording fitted with the nominal arm's payload (none): the last spring comes
    # out softer by about the payload's share of the inertia, outside the 2 % bound
    true = dataclasses.replace(_true_arm(TWO, np.array([1.0, 1.0]), [0.01, 0.01]),
                               payload=0.4 * TWO.masses[-1])
    rec = _record(true, excitation_trajectory(TWO), effort=True)
    kept = identify(TWO, rec, FitSettings(fit_payload=False))
    fitted = identify(TWO, rec)
    assert kept.payload_std is None and kept.arm.payload == 0.0
    assert abs(kept.arm.stiffness[-1] / true.stiffness[-1] - 1.0) > 0.05
    np.testing.assert_allclose(fitted.arm.stiffness, true.stiffness, rtol=5e-3)
    assert fitted.arm.payload == pytest.approx(true.payload, rel=0.01)


def test_no_payload_is_found_on_an_arm_without_one(two_link):
    traj, true = two_link
    result = identify(TWO, _record(true, traj, noise=0.02, seed=1, effort=True))
    assert result.arm.payload < 0.01 * TWO.masses[-1]


def test_payload_fit_without_joint_torques_is_refused(two_link):
    traj, true = two_link
    with pytest.raises(IdentificationError, match="no joint torques") as info:
        identify(TWO, _record(true, traj), FitSettings(fit_payload=True))
    assert info.value.outcome is IdentificationOutcome.UNDETERMINED


def test_torques_that_no_payload_explains_are_refused(two_link):
    # efforts in the wrong unit (a thousand times too large): the fit runs to its bound
    traj, true = two_link
    rec = _record(true, traj, effort=True)
    wrong = Recording(rec.t, rec.theta, rec.deflection, 1e3 * rec.effort)
    with pytest.raises(IdentificationError, match="payload fit went to its bound") as info:
        identify(TWO, wrong)
    assert info.value.outcome is IdentificationOutcome.UNDETERMINED


def test_recording_with_efforts_round_trip(tmp_path, two_link):
    traj, true = two_link
    rec = _record(true, traj, rate=200.0, effort=True)
    rec.save(tmp_path / "rec.npz")
    np.testing.assert_array_equal(load_recording(tmp_path / "rec.npz").effort, rec.effort)
    with pytest.raises(RecordingError, match=r"effort \(N, n\) = \(2, 2\) expected"):
        Recording([0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 3)))
