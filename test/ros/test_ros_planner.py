"""The planner node over real DDS: round trips per method, bad requests, concurrency.

The node runs in its own process (``flexarm planner``); the client is in the pytest process.
"""
import contextlib
import math
import threading
import time

import numpy as np
import pytest

from conftest import NodeProcess, start_node
from support.ros_helpers import GOAL, cli, make_tiny_model

pytestmark = pytest.mark.ros

PSO = dict(particles=99, iterations=80, polish_iterations=0)  # about 1-2 s per request


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return make_tiny_model(tmp_path_factory.mktemp("model") / "tiny.npz")


@pytest.fixture(scope="module")
def planner(tiny_model):
    node = start_node(*cli("planner", "--model", str(tiny_model),
                           "--pso-particles", str(PSO["particles"]),
                           "--pso-iterations", str(PSO["iterations"]),
                           "--pso-polish", str(PSO["polish_iterations"])),
                      ready="planner ready", timeout=60)
    from flexarm_planner.ros.client import SystemClient

    client = SystemClient(name="test_planner_client")
    client.wait_for_system(30, sim=False)
    yield node, client
    client.close()
    node.stop()


@pytest.fixture(scope="module")
def core(tiny_model):
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.planning.pso import PsoSettings

    return Planner(default_arm(), model=tiny_model, pso=PsoSettings(**PSO))


def _req(**kw):
    from flexarm_planner.ros.client import plan_request

    kw.setdefault("goal", GOAL)
    return plan_request(**kw)


@pytest.mark.parametrize("method, seed", [("qc", 0), ("pso", 5), ("bpnn", 0)])
def test_round_trip_matches_core(planner, core, method, seed):
    from flexarm_planner.ros.conversions import trajectory_from_msg

    _, client = planner
    resp = client.plan(_req(method=method, seed=seed))
    assert resp.success, resp.message
    expected = core.plan([0.0, 0.0, 0.0], GOAL, 1.0, method, seed=seed)
    got = trajectory_from_msg(resp.trajectory)
    assert resp.method == expected.method
    assert got.joint_names == expected.trajectory.joint_names
    np.testing.assert_array_equal(got.knots, expected.trajectory.knots)
    np.testing.assert_allclose(got.knot_times, expected.trajectory.knot_times, rtol=0, atol=1e-9)
    assert resp.objective == expected.objective
    assert resp.objective_qc == expected.objective_qc
    assert list(resp.warnings) == expected.warnings
    assert resp.candidate == str(expected.candidate) and resp.candidate
    assert resp.fallback == expected.fallback
    assert resp.error_code == resp.SUCCESS
    if method != "qc":
        assert len(got.knot_times) == 5


BAD = [
    ("wrong joint count (positions)", dict(start=[0.0, 0.0, 0.0], goal=[1.0, 0.5]),
     "goal: expected 3 joints, got 2"),
    ("wrong joint count (names)", dict(joint_names=["joint1", "joint2"]),
     "joint_names: expected 3 joints ['joint1', 'joint2', 'joint3'], got 2"),
    ("wrong joint names", dict(joint_names=["shoulder", "elbow", "wrist"]),
     "joint_names: expected ['joint1', 'joint2', 'joint3'] in this order"),
    ("NaN", dict(goal=[1.0, math.nan, -1.0]),
     "goal position of joint 2 (joint2) is not a finite number: nan"),
    ("out of limit", dict(goal=[1.0, 0.5, 3.0]),
     "goal position of joint 3 (joint3) = 3 rad is outside the joint limits"),
    ("zero duration", dict(duration=0.0), "duration must be positive, got 0 s"),
    ("negative duration", dict(duration=-1.0), "duration must be positive, got -1 s"),
    ("unknown method", dict(method="rrt"), "method 'rrt' is unknown; choose one of qc, pso, bpnn"),
]


@pytest.mark.parametrize("label, kw, message", BAD, ids=[b[0] for b in BAD])
def test_bad_request_then_good(planner, label, kw, message):
    node, client = planner
    resp = client.plan(_req(method=kw.pop("method", "qc"), **kw))
    assert resp.success is False
    assert resp.error_code == resp.INVALID_REQUEST
    assert message in resp.message
    good = client.plan(_req(method="qc"))
    assert good.success, good.message
    assert good.error_code == good.SUCCESS
    time.sleep(0.2)
    assert node.output.count(f"refused request: {resp.message}") == 1, node.output[-2000:]


def test_pso_in_flight_does_not_block_quick_requests(planner):
    _, client = planner
    done = {}
    t0 = time.monotonic()

    def call(name, req):
        resp = client.plan(req)
        done[name] = (time.monotonic() - t0, resp.success, resp.method)

    slow = threading.Thread(target=call, args=("pso", _req(method="pso", seed=11)))
    slow.start()
    time.sleep(0.3)  # the PSO search is running now
    for m in ("qc", "bpnn"):
        call(m, _req(method=m))
    slow.join(60)
    assert set(done) == {"pso", "qc", "bpnn"}
    assert all(ok for _, ok, _ in done.values()), done
    assert done["qc"][0] < done["pso"][0] and done["bpnn"][0] < done["pso"][0], done
    # the quick ones were answered within ~0.5 s of being sent, not after the search
    assert done["bpnn"][0] < 1.0 + 0.3, done
    assert done["pso"][0] > done["bpnn"][0] + 0.2, done


def test_pso_beyond_max_concurrent_pso_is_answered_busy(planner):
    """Four PSO requests at once, two searches allowed (max_concurrent_pso = 2): those beyond
    the two running are refused at once with BUSY, the others planned; a qc request sent
    meanwhile is planned."""
    _, client = planner
    answers = []
    go = threading.Barrier(4)

    def call(seed):
        go.wait()
        answers.append(client.plan(_req(method="pso", seed=seed)))

    threads = [threading.Thread(target=call, args=(s,)) for s in (21, 22, 23, 24)]
    for t in threads:
        t.start()
    quick = client.plan(_req(method="qc"))
    for t in threads:
        t.join(120)
    assert len(answers) == 4
    busy = [a for a in answers if not a.success]
    assert busy, "no request was refused while the searches ran"
    assert len(busy) <= 2  # at least two searches run
    for a in busy:
        assert a.error_code == a.BUSY and a.message.startswith("busy: 2 PSO searches"), a.message
    assert all(a.error_code == a.SUCCESS for a in answers if a.success)
    assert quick.success and quick.error_code == quick.SUCCESS


def test_model_for_another_arm_fails_start(tiny_model, tmp_path):
    from flexarm_planner.physics.arm import default_arm, save_arm

    arm_file = tmp_path / "stiff_arm.yaml"
    save_arm(default_arm().scaled(stiffness_factor=2.0), arm_file)
    node = NodeProcess(cli("planner", "--arm", str(arm_file), "--model", str(tiny_model)))
    try:
        rc = node.proc.wait(60)
    finally:
        node.stop()
    assert rc == 1, node.output
    assert "cannot use model" in node.output and "retrain" in node.output
    assert "Traceback" not in node.output


@contextlib.contextmanager
def _planner_in(namespace: str, *args: str):
    """A planner node of its own (``flexarm planner ARGS``) in ``namespace`` and a client of it:
    the module's planner may still be serving /flexarm/plan_trajectory, and a client must not
    reach that one instead.  Yields (node, client)."""
    from flexarm_planner.ros.client import SystemClient

    node = start_node(*cli("planner", *args, "--ros-args", "-r", f"__ns:={namespace}"),
                      ready="planner ready", timeout=60)
    try:
        client = SystemClient(namespace=namespace, name=f"test{namespace.replace('/', '_')}_client")
        try:
            client.wait_for_system(30, sim=False)
            yield node, client
        finally:
            client.close()
    finally:
        node.stop()


def test_no_model_starts_with_bpnn_disabled(tmp_path):
    with _planner_in("/flexarm_nomodel", "--model", "none") as (node, client):
        assert "method 'bpnn' is disabled" in node.output
        resp = client.plan(_req(method="bpnn"))
        assert not resp.success and "needs a trained model" in resp.message
        assert resp.error_code == resp.NO_MODEL


def test_bpnn_exemplars_parameter_reaches_the_planner(tiny_model):
    """-p bpnn_exemplars:=0: the node plans with the network alone, as the core does."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner

    with _planner_in("/flexarm_noex", "--model", str(tiny_model), "--ros-args", "-p",
                     "bpnn_exemplars:=0") as (node, client):
        assert "0 scored per bpnn plan" in node.output
        resp = client.plan(_req(method="bpnn"))
        expected = Planner(default_arm(), model=tiny_model, exemplars=0).plan(
            [0.0, 0.0, 0.0], GOAL, 1.0, "bpnn")
        assert resp.success and resp.candidate == str(expected.candidate)
        assert not resp.candidate.startswith("exemplar")
        assert resp.objective == expected.objective
