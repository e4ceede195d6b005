"""The planner node over real DDS: round trips per method, bad requests, concurrency.

The node runs in its own process (``flexarm planner``); the client is in the pytest process.
"""
import math
import re
import threading
import time

import numpy as np
import pytest

from conftest import REPO, RUN_NAMESPACE, NodeProcess
from support.ros_helpers import GOAL, cli, make_tiny_model, node_and_client

pytestmark = pytest.mark.ros

PSO = dict(particles=99, iterations=80, polish_iterations=0)  # about 1-2 s per request


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return make_tiny_model(tmp_path_factory.mktemp("model") / "tiny.npz")


@pytest.fixture(scope="module")
def planner(tiny_model):
    from flexarm_planner.resources import default_payload_model_path

    with node_and_client("planner", "--model", str(tiny_model),
                         "--pso-particles", str(PSO["particles"]),
                         "--pso-iterations", str(PSO["iterations"]),
                         "--pso-polish", str(PSO["polish_iterations"]),
                         "--ros-args", "-p",
                         f"payload_model_file:={default_payload_model_path()}",
                         client_name="test_planner_client") as system:
        yield system


@pytest.fixture(scope="module")
def core(tiny_model):
    """The node's planner in this process: the tiny model and, as the node's
    payload_model_file names it, the shipped payload model."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.planning.pso import PsoSettings
    from flexarm_planner.resources import default_payload_model_path

    return Planner(default_arm(), model=tiny_model, pso=PsoSettings(**PSO),
                   payload_model=default_payload_model_path())


def _moving_goal():
    """GOAL with joint 1 still moving at 0.5 rad/s (a JointTrajectoryPoint)."""
    from trajectory_msgs.msg import JointTrajectoryPoint

    return JointTrajectoryPoint(positions=GOAL, velocities=[0.5, 0.0, 0.0])


def _req(**kw):
    from flexarm_planner.ros.client import plan_request

    kw.setdefault("goal", GOAL)
    goal = kw.pop("goal")
    if not isinstance(goal, list):  # a full state
        req = plan_request(GOAL, **kw)
        req.goal = goal
        return req
    return plan_request(goal, **kw)


@pytest.mark.parametrize("method, seed", [("qc", 0), ("pso", 5), ("bpnn", 0)])
def test_round_trip_matches_core(planner, core, method, seed):
    """Over real DDS the response carries the core's plan, and its outcome and candidate as
    fields (the client reads them back into the core's PlanResult)."""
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
    assert resp.outcome == expected.outcome.value == resp.OUTCOME_PLANNED
    fields = expected.candidate.fields()
    assert {k: getattr(resp, k) for k in fields} == fields
    assert resp.candidate_source == {"bpnn": "network"}.get(method, method)
    if method != "qc":
        assert len(got.knot_times) == 5
    # the client's record: the core's result read back from the fields
    result = client.plan_result(_req(method=method, seed=seed))
    assert (result.outcome, result.candidate, result.fallback) == (
        expected.outcome, expected.candidate, expected.fallback)
    assert result.trajectory.knots.tolist() == expected.trajectory.knots.tolist()
    assert result.to_dict().keys() == expected.to_dict().keys()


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
    ("zero duration, moving goal", dict(duration=0.0, goal=_moving_goal()),
     "the fastest calm move needs a goal at rest: goal velocity of joint 1 (joint1) is 0.5"),
    ("negative duration", dict(duration=-1.0), "duration must be positive, got -1 s"),
    ("unknown method", dict(method="rrt"), "method 'rrt' is unknown; choose one of qc, pso, bpnn"),
    ("negative allowed planning time", dict(allowed_planning_time=-1.0),
     "allowed_planning_time must be a positive, finite number of seconds, got -1.0"),
    ("negative payload", dict(payload=-1.0), "payload must be >= 0 kg (0: none), got -1 kg"),
    ("payload not a number", dict(payload=float("nan")),
     "payload must be a finite mass in kg, got nan"),
    ("payload too heavy", dict(payload=5000.0, duration=0.3),
     "carrying a payload of 5000 kg cannot keep the arm's motor limits"),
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
    node.wait_for_line(f"refused request: {resp.message}", timeout=10)
    assert node.output.count(f"refused request: {resp.message}") == 1, node.output[-2000:]


def test_pso_in_flight_does_not_block_quick_requests(planner):
    """While PSO searches are being served, qc and bpnn requests are answered.  Proved by
    events, not wall-clock windows: the node refuses a third PSO request as "busy" only while
    its max_concurrent_pso (2) searches run, so qc and bpnn answered between two such
    refusals were answered during the searches.  (The timing is benchmarks/bench_ros.py's.)"""
    _, client = planner

    def busy() -> bool:
        resp = client.plan(_req(method="pso", seed=99))
        return not resp.success and resp.error_code == resp.BUSY

    for attempt in range(5):
        answers = []
        searches = [threading.Thread(target=lambda s=s: answers.append(
            client.plan(_req(method="pso", seed=s)))) for s in (11, 12)]
        for t in searches:
            t.start()
        # a probe that is not refused ran a search of its own (and finished it), so "busy"
        # means that the two searches of the threads are running now
        before = False
        while not before and any(t.is_alive() for t in searches):
            before = busy()
        quick = [client.plan(_req(method=m)) for m in ("qc", "bpnn")] if before else []
        after = before and busy()
        for t in searches:
            t.join(120)
        assert not any(t.is_alive() for t in searches)
        assert all(r.success or r.message.startswith("busy") for r in answers), answers
        if after:
            assert [(r.success, r.method) for r in quick] == [(True, "qc"), (True, "bpnn")], \
                [r.message for r in quick]
            return  # both quick answers came while both searches were running
    pytest.fail("the searches never stayed busy around the quick requests in 5 attempts")


def test_the_service_reports_a_search_cut_by_the_allowed_planning_time(planner):
    """A pso request (1-2 s of search here) allowed 0.2 s: its best so far, in time, and the
    response says the deadline cut it."""
    _, client = planner
    resp = client.plan(_req(method="pso", seed=3, allowed_planning_time=0.2))
    assert resp.success and resp.error_code == resp.SUCCESS, resp.message
    assert resp.deadline_reached and resp.allowed_planning_time == 0.2
    assert resp.planning_time <= 0.2 + 0.05  # the planner's own clock; overhead as in the core
    assert any("allowed planning time of 0.2 s ended the PSO search" in w for w in resp.warnings)
    assert resp.outcome == resp.OUTCOME_DEADLINE_CUT and resp.candidate_source == "pso"
    assert "the allowed planning time of 0.2 s cut the search" in resp.message
    assert resp.objective <= resp.objective_qc and not resp.negligible_vibration


def test_an_allowed_planning_time_of_zero_is_the_nodes_default(planner):
    from flexarm_planner.ros.params import DEFAULT_ALLOWED_PLANNING_TIME

    _, client = planner
    resp = client.plan(_req(method="qc"))
    assert resp.success and resp.allowed_planning_time == DEFAULT_ALLOWED_PLANNING_TIME
    assert not resp.deadline_reached


@pytest.mark.parametrize("method", ["pso", "bpnn"])
def test_a_60_s_request_is_answered_with_qc_at_once(planner, method):
    _, client = planner
    # the quickest of 3: the node's clock is wall time, and a busy machine may deschedule it
    # for longer than the answer takes (a search would take seconds in every one)
    resp = min((client.plan(_req(method=method, duration=60.0)) for _ in range(3)),
               key=lambda r: r.planning_time)
    assert resp.success and resp.error_code == resp.SUCCESS, resp.message
    assert resp.negligible_vibration and resp.outcome == resp.OUTCOME_NEGLIGIBLE_VIBRATION
    assert resp.candidate_source == "qc" and not resp.fallback
    assert resp.planning_time < 0.010 and list(resp.warnings) == []
    assert resp.objective == resp.objective_qc
    assert "the quintic's vibration is negligible" in resp.message
    assert "no search" in resp.message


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
    assert "cannot use model" in node.output and "train a model for this arm" in node.output
    assert "Traceback" not in node.output


def test_a_payload_model_for_another_arm_fails_start(tiny_model):
    """payload_model_file for another arm fails the start with the file and the reason, as
    model_file does (one that declares no payload is refused by the same path: the Planner's
    ModelFileError, test/planning/test_payload_model.py)."""
    path = REPO / "models" / "two_link_lab.npz"
    reason = "model is for a 2-joint arm, this arm has 3"
    node = NodeProcess(cli("planner", "--model", str(tiny_model), "--ros-args", "-p",
                           f"payload_model_file:={path}"))
    try:
        rc = node.proc.wait(60)
    finally:
        node.stop()
    assert rc == 1, node.output
    assert f"cannot use payload model {path}" in node.output and reason in node.output, \
        node.output
    assert "Traceback" not in node.output


def _planner_in(namespace: str, *args: str):
    """A planner node of its own (``flexarm planner ARGS``) in ``namespace`` and a client of it:
    the module's planner may still be serving RUN_NAMESPACE/plan_trajectory, and a client must not
    reach that one instead.  Yields (node, client)."""
    return node_and_client("planner", *args, namespace=namespace,
                           client_name=f"test{namespace.replace('/', '_')}_client")


def test_no_model_starts_with_bpnn_disabled(tmp_path):
    with _planner_in(RUN_NAMESPACE + "_nomodel", "--model", "none") as (node, client):
        assert "method 'bpnn' is disabled" in node.output
        resp = client.plan(_req(method="bpnn"))
        assert not resp.success and "needs a trained model" in resp.message
        assert resp.error_code == resp.NO_MODEL


def test_bpnn_exemplars_parameter_reaches_the_planner(tiny_model):
    """-p bpnn_exemplars:=0: the node plans with the network alone, as the core does."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner

    with _planner_in(RUN_NAMESPACE + "_noex", "--model", str(tiny_model), "--ros-args", "-p",
                     "bpnn_exemplars:=0") as (node, client):
        assert "0 scored per bpnn plan" in node.output
        resp = client.plan(_req(method="bpnn"))
        expected = Planner(default_arm(), model=tiny_model, exemplars=0).plan(
            [0.0, 0.0, 0.0], GOAL, 1.0, "bpnn")
        assert resp.success and resp.candidate == str(expected.candidate)
        assert resp.candidate_source != "exemplar" and resp.candidate_exemplar == 0
        assert resp.objective == expected.objective


def test_execute_without_a_simulator_fails_and_keeps_the_plan():
    """execute sends the plan to the simulator's follow_joint_trajectory action: with none
    there the answer is EXECUTION_FAILED, with the plan."""
    with _planner_in("/flexarm_nosim", "--model", "none", "--ros-args", "-p",
                     "execute_timeout:=0.5") as (node, client):
        req = _req(method="qc")
        req.execute = True
        resp = client.plan(req)
        assert not resp.success and resp.error_code == resp.EXECUTION_FAILED
        assert resp.outcome == resp.OUTCOME_PLANNED and resp.candidate_source == "qc"
        assert resp.message.startswith("planned with qc")
        assert "not executed: no simulator serves /flexarm_nosim/follow_joint_trajectory" in \
            resp.message
        assert len(resp.trajectory.points) == 2


@pytest.mark.parametrize("method", ["qc", "bpnn"])
def test_a_payload_is_planned_for_as_the_core_plans_it(planner, core, method):
    # the request's payload reaches the core: the same plan, quintic baseline and fallback
    _, client = planner
    resp = client.plan(_req(method=method, payload=50.0))
    assert resp.success, resp.message
    ref = core.plan([0.0] * 3, GOAL, 1.0, method, payload=50.0)
    assert resp.objective_qc == pytest.approx(ref.objective_qc, rel=1e-12)
    assert resp.objective_qc != pytest.approx(core.plan([0.0] * 3, GOAL, 1.0, "qc").objective)
    assert resp.objective == pytest.approx(ref.objective, rel=1e-9)
    assert resp.outcome == ref.outcome.value
    if method == "bpnn":  # the node's payload model plans it, on the network path
        assert not resp.fallback and resp.outcome != resp.OUTCOME_OUTSIDE_DOMAIN
        assert not any("payload range" in w for w in resp.warnings), resp.warnings


def test_payload_model_file_default_beside_a_model_of_ones_own_is_none(tiny_model):
    """payload_model_file empty (its default) beside a model_file of one's own: no payload
    model (the startup line says so; resources.payload_model_choice, tested in
    test/test_resources.py), and the tiny model, trained without payloads, answers a payload
    with the seeded short PSO."""
    with _planner_in(RUN_NAMESPACE + "_nopayload", "--model", str(tiny_model), "--ros-args",
                     "-p", "warm_up:=false") as (node, client):
        assert "payload model none" in node.output
        resp = client.plan(_req(method="bpnn", payload=50.0))
        assert resp.success, resp.message
        assert resp.fallback and any("payload 50 kg is outside the model's payload range"
                                     in w for w in resp.warnings), resp.warnings
        assert resp.outcome in (resp.OUTCOME_OUTSIDE_DOMAIN, resp.OUTCOME_SCALED_CORRECTION,
                                resp.OUTCOME_QC_NOT_BEATEN)


def test_the_shipped_models_plan_payloads_with_the_shipped_payload_model():
    """Both model parameters empty (the shipped node): the startup line names the shipped
    payload model and its range, and a payload is planned on the network path."""
    from flexarm_planner.resources import default_payload_model_path

    with _planner_in(RUN_NAMESPACE + "_shipped", "--ros-args", "-p", "warm_up:=false") as (
            node, client):
        assert (f"payload model {default_payload_model_path()} (payload range 0-250 kg)"
                in node.output), node.output
        resp = client.plan(_req(method="bpnn", payload=50.0))
        assert resp.success, resp.message
        assert not resp.fallback and resp.outcome != resp.OUTCOME_OUTSIDE_DOMAIN
        assert not any("payload range" in w for w in resp.warnings), resp.warnings


def test_a_robustness_band_is_planned_for_as_the_core_plans_it(planner, core):
    """The request's band fields reach the core: the same plan as Planner.plan(band=...),
    its note in the message."""
    from flexarm_planner.planning.band import RobustnessBand

    _, client = planner
    resp = client.plan(_req(method="bpnn", stiffness_uncertainty=0.2, payload_band=(0.0, 0.2)))
    assert resp.success, resp.message
    ref = core.plan([0.0] * 3, GOAL, 1.0, "bpnn", band=RobustnessBand(0.2, 0.0, 0.2))
    assert resp.objective == pytest.approx(ref.objective, rel=1e-9)
    assert resp.candidate == str(ref.candidate) and resp.outcome == ref.outcome.value
    assert "planned for the robustness band (stiffness +-20 %, payload 0-0.2 kg; 10 arms)" \
        in resp.message


@pytest.mark.parametrize("kw, match", [
    ({"stiffness_uncertainty": 0.9}, r"stiffness_uncertainty must be in \[0, 0.5\]"),
    ({"payload_band": (0.3, 0.1)}, "payload_upper must not be below payload_lower"),
    ({"payload": 0.5, "payload_band": (0.0, 0.2)}, "payload 0.5 kg is outside the request's "
                                                   "payload band"),
    ({"stiffness_uncertainty": 0.1, "duration": 0.0}, "not planned for by the fastest calm "
                                                      "move"),
])
def test_a_bad_band_is_refused_and_the_node_keeps_serving(planner, kw, match):
    import re

    _, client = planner
    resp = client.plan(_req(method="bpnn", **kw))
    assert not resp.success and resp.error_code == resp.INVALID_REQUEST
    assert re.search(match, resp.message), resp.message
    assert client.plan(_req(method="qc")).success


def test_a_request_beyond_the_motor_limits_is_refused_with_the_shortest_duration(planner):
    _, client = planner
    resp = client.plan(_req(method="qc", goal=[2.0, -2.0, 2.0], duration=0.2))
    assert not resp.success and resp.error_code == resp.INVALID_REQUEST
    assert "cannot keep the arm's motor limits" in resp.message
    assert "the shortest feasible duration is" in resp.message


def test_default_allowed_planning_time_parameter_applies_to_requests_with_zero():
    """flexarm planner --default-allowed-planning-time 0.15 (the parameter of
    config/planner.yaml): a pso request with allowed_planning_time 0 is cut at 0.15 s."""
    with _planner_in("/flexarm_allowed", "--model", "none", "--pso-polish", "0",
                     "--default-allowed-planning-time", "0.15") as (node, client):
        assert "default allowed planning time 0.15 s" in node.output
        resp = client.plan(_req(method="pso"))
        assert resp.success and resp.allowed_planning_time == 0.15 and resp.deadline_reached
        assert resp.planning_time <= 0.15 + 0.05
        own = client.plan(_req(method="pso", allowed_planning_time=0.1))
        assert own.success and own.allowed_planning_time == 0.1


#: How far above its tolerance the calm move's residual may be on the coupled simulator: the
#: node predicts it with the coupled model at a 2 ms RK4 step (model "both"), the simulator
#: steps at 0.1 ms; the two agree to about 1e-4 relative (test/planning/test_calm.py), so 1 %.
CALM_MARGIN = 0.01


def _calm_on_the_simulator(resp, tolerance):
    """The answer's residual on the coupled model at the simulator's 0.1 ms step, m."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.physics.coupled import simulate
    from flexarm_planner.planning.calm import CalmSettings
    from flexarm_planner.ros.conversions import trajectory_from_msg

    traj = trajectory_from_msg(resp.trajectory)
    assert traj.duration == pytest.approx(resp.duration, abs=1e-9)
    return simulate(default_arm(), traj, 1e-4, t_after=CalmSettings().window).metrics()[
        "residual_amplitude"]


def test_fastest_calm_move_meets_its_tolerance_on_the_coupled_simulator(planner, core):
    from flexarm_planner.planning.calm import fastest_calm_move

    _, client = planner
    resp = client.plan(_req(method="qc", duration=0.0, residual_tolerance=0.1))
    assert resp.success and resp.error_code == resp.SUCCESS, resp.message
    assert resp.message.startswith("fastest calm move (qc): ")
    expected = fastest_calm_move(core, [0.0, 0.0, 0.0], GOAL, "qc", 0.1)
    assert resp.duration == expected.duration and resp.residual_amplitude == expected.residual
    assert resp.residual_tolerance == 0.1 and resp.residual_amplitude <= 0.1
    assert resp.duration >= expected.shortest_feasible
    assert _calm_on_the_simulator(resp, 0.1) <= 0.1 * (1 + CALM_MARGIN)
    # a tolerance of 0 is the node's calm.residual_tolerance (config/planner.yaml: 0.2 m)
    default = client.plan(_req(method="qc", duration=0.0))
    assert default.success and default.residual_tolerance == 0.2
    assert default.duration < resp.duration and default.residual_amplitude <= 0.2
    # a plan with a duration states it, and no residual
    plain = client.plan(_req(method="qc"))
    assert plain.success and plain.duration == 1.0 and math.isnan(plain.residual_amplitude)


@pytest.mark.slow
def test_fastest_calm_pso_move_meets_its_tolerance_on_the_coupled_simulator(tiny_model):
    # A planner of its own with a small swarm: the calm search runs one PSO per duration it
    # tries, and at the module's 99 x 80 this test took two minutes of the suite (2026-12-16).
    # What it checks (the tolerance over the service, met on the simulator) needs no better PSO.
    with node_and_client("planner", "--model", str(tiny_model), "--pso-particles", "20",
                         "--pso-iterations", "10", "--pso-polish", "0",
                         namespace=f"{RUN_NAMESPACE}/calm_pso",
                         client_name="test_calm_pso_client") as (_, client):
        resp = client.plan(_req(method="pso", seed=4, duration=0.0, residual_tolerance=0.15,
                                allowed_planning_time=600.0))
    assert resp.success, resp.message
    assert resp.method == "pso" and resp.residual_amplitude <= 0.15
    assert _calm_on_the_simulator(resp, 0.15) <= 0.15 * (1 + CALM_MARGIN)


@pytest.mark.parametrize("kw, match", [
    (dict(duration=1.0, residual_tolerance=0.1),
     r"residual_tolerance \(0.1 m\) applies only to the fastest calm move \(duration 0\)"),
    (dict(duration=0.0, residual_tolerance=-0.1), r"residual_tolerance must be positive"),
    (dict(duration=0.0, residual_tolerance=1e-7),
     r"no duration from 0.435 s \(the shortest within the motor limits\) to 10.000 s meets "
     r"the residual tolerance 1e-07 m with method qc"),
])
def test_bad_calm_requests_are_refused_and_the_node_keeps_serving(planner, kw, match):
    import re

    _, client = planner
    resp = client.plan(_req(method="qc", **kw))
    assert not resp.success and resp.error_code == resp.INVALID_REQUEST
    assert re.search(match, resp.message), resp.message
    assert client.plan(_req(method="qc")).success


def test_the_shipped_config_declares_the_calm_parameters_at_the_core_defaults():
    import yaml

    from flexarm_planner.planning.calm import DEFAULT_RESIDUAL_TOLERANCE, CalmSettings
    from flexarm_planner.resources import share_file

    params = yaml.safe_load(share_file("config/planner.yaml").read_text())["/**"][
        "ros__parameters"]
    core = CalmSettings()
    assert params["calm"] == {"residual_tolerance": DEFAULT_RESIDUAL_TOLERANCE,
                              "residual_model": core.model, "window": core.window,
                              "growth": core.growth, "resolution": core.resolution,
                              "max_duration": core.max_duration}


def test_routine_answers_are_summed_up_and_notable_ones_logged_each():
    """request_log notable (default): qc answers leave no INFO line of their own, a refusal
    its WARNING, and the summary every log_summary_period s counts them; request_log all logs
    each answer at INFO."""
    with _planner_in("/flexarm_log", "--model", "none", "--ros-args", "-p",
                     "log_summary_period:=0.5") as (node, client):
        for _ in range(3):
            assert client.plan(_req(method="qc")).success
        assert not client.plan(_req(method="qc", duration=-1.0)).success
        # the four may fall into two periods: add up the summaries' counts
        counts = {"qc": 0, "refused": 0}
        deadline = time.monotonic() + 10
        while sum(counts.values()) < 4:
            assert time.monotonic() < deadline, node.output
            time.sleep(0.1)
            counts = {k: sum(int(m) for m in re.findall(rf"\b{k} (\d+)\b", "\n".join(
                ln for ln in node.lines if "in the last 0.5 s (" in ln))) for k in counts}
        assert counts == {"qc": 3, "refused": 1}
        assert "planning time p50" in node.output
        assert "planned with qc" not in node.output
        assert "refused request: " in node.output
    with _planner_in("/flexarm_logall", "--model", "none", "--ros-args", "-p",
                     "request_log:=all", "-p", "log_summary_period:=0.0") as (node, client):
        assert client.plan(_req(method="qc")).success
        node.wait_for_line("planned with qc", timeout=10)


def test_robustness_parameters_give_the_band_of_requests_that_name_none(tiny_model):
    """-p robustness.stiffness_uncertainty:=0.1: a request without a band is planned for the
    node's (as the core plans it with that band); one with its own band keeps its own."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.band import RobustnessBand
    from flexarm_planner.planning.planner import Planner

    core = Planner(default_arm(), model=tiny_model)
    with _planner_in(RUN_NAMESPACE + "_band", "--model", str(tiny_model), "--ros-args", "-p",
                     "robustness.stiffness_uncertainty:=0.1") as (node, client):
        resp = client.plan(_req(method="bpnn"))
        assert resp.success, resp.message
        ref = core.plan([0.0] * 3, GOAL, 1.0, "bpnn", band=RobustnessBand(0.1))
        assert resp.objective == pytest.approx(ref.objective, rel=1e-9)
        assert "robustness band (stiffness +-10 %; 5 arms)" in resp.message
        own = client.plan(_req(method="bpnn", stiffness_uncertainty=0.3))
        assert "robustness band (stiffness +-30 %; 5 arms)" in own.message


def test_bpnn_coupled_guard_parameter_reaches_the_planner():
    """Under -p bpnn_refine_model:=paper the node guards bpnn plans (the response's message
    carries the guard's note); -p bpnn_coupled_guard:=false answers as the core does with
    Planner(refine_model='paper', coupled_guard=False)."""
    # a 1.7 s move whose paper-refined plan rings on the coupled arm (test_coupled_guard.py)
    start, goal, T = [-1.0503, 1.9595, -0.2941], [0.1442, 0.5576, -2.017], 1.707
    _switch_reaches_the_planner("bpnn_coupled_guard", "coupled guard", "the coupled guard",
                                (start, goal, T), refine_model="paper",
                                outcome="GUARD_REFINED")


def test_bpnn_blended_refinement_parameters_reach_the_planner():
    """-p bpnn_blended_steps:=1 -p bpnn_linear_step:=0.02 (the default refine model,
    linearized): the node takes that many blended steps at that step, as the core does with
    Planner(blended_steps=1, linear_step=0.02), and its ready line says so."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path

    with _planner_in(RUN_NAMESPACE + "_linref", "--ros-args", "-p", "bpnn_blended_steps:=1",
                     "-p", "bpnn_linear_step:=0.02") as (node, client):
        assert ("refinement 5 steps on the paper model + 1 blended (linearized, linearised "
                "step 20 ms), coupled guard off, coupled check on") in node.output
        goal = [1.0, -0.5, 0.8]
        resp = client.plan(_req(method="bpnn", goal=goal, duration=1.4))
        expected = Planner(default_arm(), model=default_model_path(), blended_steps=1,
                           linear_step=0.02).plan([0.0, 0.0, 0.0], goal, 1.4, "bpnn")
        default = Planner(default_arm(), model=default_model_path()).plan(
            [0.0, 0.0, 0.0], goal, 1.4, "bpnn")
        assert expected.objective != default.objective  # (the parameters change the plan)
        assert resp.success and resp.candidate == str(expected.candidate)
        assert resp.objective == expected.objective


def test_bpnn_coupled_check_parameter_reaches_the_planner():
    """-p bpnn_coupled_check:=false answers as the core does with Planner(coupled_check=False);
    the default checks the plan on the coupled model and the response's message carries the
    check's note when it replaced the plan (test_coupled_check.py)."""
    # 3.3 rad in 0.91 s: the refined plan rings on the coupled arm, an earlier step does not
    start, goal, T = [1.196, -0.6684, -0.2345], [-2.1268, 0.6023, 0.2043], 0.91
    _switch_reaches_the_planner("bpnn_coupled_check", "coupled check",
                                "the coupled model (RK4 at 2 ms)", (start, goal, T),
                                outcome="CHECK_EARLIER_STEP")


def _switch_reaches_the_planner(param: str, ready: str, note: str, request, outcome: str,
                                **planner_kwargs):
    """A boolean planner parameter ``param`` (bpnn_<kwarg>), with ``planner_kwargs`` as node
    parameters too: each value answers ``request`` = (start, goal, T) as the core's Planner
    with it does, the ready line says "<ready> on|off", and the response's outcome is
    ``outcome`` (OUTCOME_<outcome>), its message carrying ``note``, only when the switch is on
    (the request is one where it matters; off: OUTCOME_PLANNED)."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path

    start, goal, T = request
    kwarg = param.removeprefix("bpnn_")
    core = {on: Planner(default_arm(), model=default_model_path(), **planner_kwargs,
                        **{kwarg: on}).plan(start, goal, T, "bpnn")
            for on in (True, False)}
    assert core[True].candidate != core[False].candidate
    assert (core[True].outcome.name, core[False].outcome.name) == (outcome, "PLANNED")
    extra = [a for k, v in planner_kwargs.items() for a in ("-p", f"bpnn_{k}:={v}")]
    for on in (True, False):
        with _planner_in(RUN_NAMESPACE + f"_{kwarg}_{on}".lower(), "--ros-args", *extra, "-p",
                         f"{param}:={str(on).lower()}") as (node, client):
            assert f"{ready} {'on' if on else 'off'}" in node.output
            resp = client.plan(_req(method="bpnn", start=start, goal=goal, duration=T))
            assert resp.success and resp.candidate == str(core[on].candidate)
            assert resp.objective == core[on].objective
            assert resp.outcome == getattr(resp, f"OUTCOME_{outcome if on else 'PLANNED'}")
            assert resp.refinement_steps == core[on].candidate.refined
            assert (note in resp.message) is on
