"""The simulator node against bad trajectories on its topic, over real DDS (issue 14).

Every class of bad trajectory is ignored with exactly one precise error log; the running
motion goes on; a long valid trajectory is accepted; joint_states stay within 5 % of the rate
measured undisturbed in the same test (the machine is shared: the configured 100 Hz is the
ceiling) in every 2 s window of the node's clock throughout; the reset service keeps answering.
"""
import gc
import math
import threading
import time

import numpy as np
import pytest

from support.ros_helpers import node_and_client

pytestmark = pytest.mark.ros

RATE = 100.0   # the node's default publish rate
NS = "/robust"
WINDOW = 2.0   # s, joint_states are counted per window of this length


def _traj(names, points):
    """JointTrajectory from (time, positions[, velocities[, accelerations]]) tuples."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=list(names))
    for p in points:
        t = p[0]
        ns = int(round(t * 1e9))
        q = JointTrajectoryPoint(positions=list(p[1]),
                                 time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9))
        if len(p) > 2:
            q.velocities = list(p[2])
        if len(p) > 3:
            q.accelerations = list(p[3])
        msg.points.append(q)
    return msg


J = ["joint1", "joint2", "joint3"]
Z = [0.0, 0.0, 0.0]

#: (class, message, expected words of the one error line)
BAD = [
    ("nan position", lambda: _traj(J, [(0.0, Z), (1.0, [math.nan, 0, 0])]),
     "point 1 has a non-finite value"),
    ("inf velocity", lambda: _traj(J, [(0.0, Z), (1.0, Z, [math.inf, 0, 0])]),
     "point 1 has a non-finite value"),
    ("decreasing times", lambda: _traj(J, [(0.0, Z), (1.0, Z), (0.5, Z)]),
     "point 2 at 0.5 s is not after point 1 at 1 s"),
    ("repeated time", lambda: _traj(J, [(0.0, Z), (1.0, Z), (1.0, Z)]),
     "strictly increasing"),
    ("negative time", lambda: _traj(J, [(-1.0, Z), (1.0, Z)]),
     "first time_from_start is negative"),
    ("unknown joint", lambda: _traj(["a", "joint2", "joint3"], [(0.0, Z), (1.0, Z)]),
     "unknown joint(s) ['a']"),
    ("missing joint", lambda: _traj(["joint1", "joint2"], [(0.0, Z[:2]), (1.0, Z[:2])]),
     "trajectory has 2 joints"),
    ("repeated joint", lambda: _traj(["joint1", "joint1", "joint3"], [(0.0, Z), (1.0, Z)]),
     "not unique"),
    ("empty", lambda: _traj([], []), "trajectory has no joint_names"),
    ("no points", lambda: _traj(J, []), "needs at least 2 points"),
    ("wrong position count", lambda: _traj(J, [(0.0, Z), (1.0, [0.1, 0.2])]),
     "point 1.positions: expected 3 values"),
    ("beyond joint limit", lambda: _traj(J, [(0.0, Z), (1.0, [50.0, 0, 0])]),
     "point 1 position of joint 1 (joint1) = 50 rad is outside the joint limits"),
    ("overshoot between knots", lambda: _traj(J, [(0.0, [2.3, 0, 0]), (1.0, [2.3, 0, 0], [400.0, 0, 0])]),
     "between point 0 and point 1"),
    ("absurd velocity", lambda: _traj(J, [(0.0, Z), (1.0, [0.1, 0, 0], [1e6, 0, 0])]),
     "point 1 velocity of joint 1 (joint1) = 1e+06 rad/s exceeds the bound"),
    ("absurd acceleration", lambda: _traj(J, [(0.0, Z), (1.0, [0.1, 0, 0], Z, [0, 1e9, 0])]),
     "point 1 acceleration of joint 2 (joint2) = 1e+09 rad/s^2 exceeds the bound"),
    ("single point beyond joint limit", lambda: _traj(J, [(1.0, [0.0, -50.0, 0.0])]),
     "point 1 position of joint 2 (joint2) = -50 rad is outside the joint limits"),
    ("absurd duration", lambda: _traj(J, [(0.0, Z), (1e6, [0.1, 0, 0])]),
     "duration 1e+06 s is over the bound 600 s"),
]


def _huge(points: int):
    """A serialized, otherwise valid trajectory of ``points`` points 0.1 ms apart."""
    from rclpy.serialization import serialize_message

    gc.disable()
    try:
        t = np.arange(points) * 1e-4
        q = 0.2 * np.sin(t)[:, None] * np.ones(3)
        msg = _traj(J, zip(t, q.tolist()))
        return serialize_message(msg)
    finally:
        gc.enable()


@pytest.fixture(scope="module")
def sim_system():
    with node_and_client("sim", "--settle-time", "0.2", namespace=NS,
                         client_name="test_sim_robustness", start_timeout=90,
                         wait_timeout=60) as system:
        yield system


def _count(sim, needle):
    return sum(needle in line for line in sim.lines)


def _wait_count(sim, needle, k, timeout=20.0):
    deadline = time.monotonic() + timeout
    while _count(sim, needle) < k:
        assert sim.proc.poll() is None, f"simulator died:\n{sim.output}"
        assert time.monotonic() < deadline, f"{k} x {needle!r} not seen:\n{sim.output}"
        time.sleep(0.02)


def _publisher(client):
    from trajectory_msgs.msg import JointTrajectory

    pub = client.node.create_publisher(JointTrajectory, f"{NS}/joint_trajectory", 10)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0:
        assert time.monotonic() < deadline, "simulator does not subscribe joint_trajectory"
        time.sleep(0.05)
    return pub


def _window_counts(times, t0, t1):
    edges = np.arange(t0, t1 - WINDOW + 1e-9, WINDOW)
    ts = np.asarray(times)
    return [int(np.count_nonzero((ts >= a) & (ts < a + WINDOW))) for a in edges]


def _stamp_span(client, t0, t1):
    """The header-stamp interval of the joint_states received between monotonic t0 and t1."""
    with client._cond:
        rt = np.asarray(client.joint_state_times)
        st = np.asarray(client.joint_state_stamps)
    inside = st[(rt >= t0) & (rt <= t1)]
    return st, float(inside[0]), float(inside[-1])


def _windows(client, t0, t1):
    """Messages per WINDOW of the simulator's own clock (header stamps: what the node
    published, not when this loaded test process got round to receiving it)."""
    stamps, s0, s1 = _stamp_span(client, t0, t1)
    return _window_counts(stamps, s0, s1)


def _baseline(client, seconds=2 * WINDOW):
    """Mean joint_states per window while the same motion runs undisturbed, measured now:
    the node's rate on this (shared, loaded) machine, against which 5 % is judged."""
    t0 = time.monotonic()
    time.sleep(seconds + 0.2)
    counts = _windows(client, t0, time.monotonic())
    return float(np.mean(counts)), counts


def _check_windows(client, t0, t1, what, baseline):
    counts = _windows(client, t0, t1)
    assert len(counts) >= 2
    low = [c for c in counts if c < 0.95 * baseline[0]]
    assert not low, (f"{what}: joint_states per {WINDOW:g} s window: {counts}; undisturbed "
                     f"{baseline[1]} (configured {RATE * WINDOW:g})")


def _last_rejection(sim):
    return [ln for ln in sim.lines if "ignored trajectory" in ln][-1]


def test_bad_trajectories_rejected_motion_rate_and_reset_unaffected(sim_system):
    sim, client = sim_system
    pub = _publisher(client)
    try:
        # a valid 20 s motion runs while the bad ones arrive
        good = _traj(J, [(0.0, Z), (20.0, [0.5, -0.3, 0.2])])
        pub.publish(good)
        _wait_count(sim, "executing trajectory 1 (", 1)
        baseline = _baseline(client)
        t0 = time.monotonic()
        rejected = _count(sim, "ignored trajectory")
        for name, make, words in BAD:
            pub.publish(make())
            rejected += 1
            _wait_count(sim, "ignored trajectory", rejected)
            assert words in _last_rejection(sim), name
        # the running motion was not touched: still motion 1
        assert _count(sim, "executing trajectory") == 1
        # a long valid trajectory (the bound: 1000 points over 2 s) is accepted
        t = np.linspace(0.0, 2.0, 1000)
        long_ok = _traj(J, zip(t, (0.5 + 0.1 * np.sin(3 * t)[:, None] * np.ones(3)).tolist()))
        pub.publish(long_ok)
        _wait_count(sim, "executing trajectory 2 (a trajectory on the joint_trajectory topic): 1000 knots", 1)
        _wait_count(sim, "motion 1 interrupted by a trajectory on the joint_trajectory topic", 1)
        # reset answers promptly
        t_reset = time.monotonic()
        resp = client.reset(timeout=5.0)
        assert resp.success and time.monotonic() - t_reset < 2.0
        time.sleep(2 * WINDOW + 0.5)  # keep counting after the last event
        t1 = time.monotonic()
        assert _count(sim, "ignored trajectory") == rejected
        assert "Traceback" not in sim.output
        _check_windows(client, t0, t1, "bad trajectories", baseline)
    finally:
        client.node.destroy_publisher(pub)


def test_200000_points_rejected_before_deserializing(sim_system):
    """Refused from the serialized header in O(1), and joint_states within 5 % of the
    undisturbed rate in every window from the publish on: while Fast DDS transfers the
    12.8 MB message (about 0.1 s on a quiet machine) and after it is refused."""
    sim, client = sim_system
    pub = _publisher(client)
    huge = _huge(200_000)
    try:
        pub.publish(_traj(J, [(0.0, Z), (20.0, [0.5, -0.3, 0.2])]))
        time.sleep(0.5)
        baseline = _baseline(client)
        before = _count(sim, "ignored trajectory")
        t0 = time.monotonic()
        pub.publish(huge)
        _wait_count(sim, "ignored trajectory", before + 1, timeout=120)
        assert "200000 points, more than max_trajectory_points (1000)" in _last_rejection(sim)
        assert client.reset(timeout=5.0).success
        time.sleep(2 * WINDOW + 0.5)
        assert _count(sim, "ignored trajectory") == before + 1
        _check_windows(client, t0, time.monotonic(), "from the 200,000-point trajectory on",
                       baseline)
    finally:
        client.node.destroy_publisher(pub)
