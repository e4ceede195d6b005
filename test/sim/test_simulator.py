"""flexarm_sim/simulator.py without ROS: the MotionRecorder samples a motion the way the sim node
steps it (every ``every`` steps from the motion's start to its end + settle_time, into rows
allocated once) and measures it with the core's VibrationResponse.  (CoupledSimulator's physics
is tested in test/physics/test_coupled.py.)"""
import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.physics.vibration import VibrationResponse
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_sim.simulator import CoupledSimulator, MotionRecorder

DT, EVERY, T, SETTLE = 1e-4, 10, 0.2, 0.1


@pytest.fixture
def recorded():
    """(recorder, the states sampled beside it) of one QC motion stepped as the node steps."""
    arm = default_arm()
    sim = CoupledSimulator(arm, dt=DT)
    sim.step(25)  # the motion starts at a simulation time other than 0
    sim.set_trajectory(qc_trajectory(rest_state(np.zeros(3)), rest_state([0.6, -0.4, 0.3]), T))
    rec = MotionRecorder(sim, EVERY, T, SETTLE)
    seen = [(sim.t - sim.start_time, *sim.commanded()[:2], sim.phi.copy(), sim.phi_rate.copy())]
    while not rec.done:
        assert rec.steps_to_sample == EVERY
        sim.step(rec.steps_to_sample)
        rec.steps_to_sample = 0
        rec.record()
        seen.append((sim.t - sim.start_time, *sim.commanded()[:2], sim.phi.copy(),
                     sim.phi_rate.copy()))
    return rec, [np.array(x) for x in zip(*seen)]


def test_samples_every_step_interval_from_the_start_to_the_end_of_the_settle_time(recorded):
    rec, (t, theta, omega, phi, phi_rate) = recorded
    assert rec.rows == round((T + SETTLE) / (EVERY * DT)) + 1 == len(t)
    np.testing.assert_allclose(rec.t, np.arange(rec.rows) * EVERY * DT, rtol=0, atol=1e-12)
    for view, expected in ((rec.t, t), (rec.theta, theta), (rec.omega, omega), (rec.phi, phi),
                           (rec.phi_rate, phi_rate)):
        assert view.shape == expected.shape
        np.testing.assert_array_equal(view, expected)
    assert rec.sim.t >= rec.end_time - 0.5 * DT and rec.done


def test_response_is_the_cores_measure_of_the_samples(recorded):
    rec, (t, theta, omega, phi, phi_rate) = recorded
    got = rec.response()
    want = VibrationResponse.from_states("coupled", rec.sim.arm, t, theta, omega, phi - theta,
                                         phi_rate - omega, t_end=T)
    assert got.model == "coupled" and got.t_end == T
    np.testing.assert_array_equal(got.delta, want.delta)
    assert got.metrics() == want.metrics()
    assert got.metrics()["J"] > 0


def test_rows_are_allocated_once_and_extra_samples_are_dropped(recorded):
    rec, _ = recorded
    capacity = int(np.ceil((T + SETTLE) / (EVERY * DT))) + 2
    for _ in range(5):  # a caller stepping on past done
        rec.sim.step(EVERY)
        rec.record()
    assert rec.rows == capacity and rec.t.shape == (capacity,) and rec.phi.shape == (capacity, 3)
    assert rec.steps_to_sample == EVERY
