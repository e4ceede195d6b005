"""Message conversions (flexarm_planner.ros.conversions): pure unit tests, no nodes."""
import math

import numpy as np
import pytest

from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from flexarm_interfaces.srv import PlanTrajectory  # noqa: E402
from flexarm_planner.physics.arm import default_arm  # noqa: E402
from flexarm_planner.errors import ErrorCode, PlanningRequestError  # noqa: E402
from flexarm_planner.planning.planner import Candidate, CandidateSource, PlanOutcome  # noqa: E402
from flexarm_planner.planning.planner import Planner  # noqa: E402
from flexarm_planner.ros.conversions import (calm_result_to_response,  # noqa: E402
                                             duration_from_msg, duration_to_msg,
                                             error_to_response, point_to_state,
                                             request_to_calm_args, request_to_plan_args,
                                             response_to_dict, response_to_result,
                                             result_to_response, trajectory_from_msg,
                                             trajectory_to_msg)
from flexarm_planner.physics.trajectory import Trajectory  # noqa: E402

NAMES = ["joint1", "joint2", "joint3"]


def _traj():
    rng = np.random.default_rng(0)
    knots = rng.normal(size=(5, 3, 3))
    return Trajectory([0.0, 0.25, 0.5, 0.75, 1.0], knots, NAMES)


def test_duration_round_trip():
    for s in (0.0, 0.25, 1.0, 2.5, 1e-9, 12.345678901):
        d = duration_to_msg(s)
        assert 0 <= d.nanosec < 1_000_000_000
        assert duration_from_msg(d) == pytest.approx(s, abs=1e-9)


def test_trajectory_round_trip_exact():
    t = _traj()
    msg = trajectory_to_msg(t)
    assert list(msg.joint_names) == NAMES
    assert len(msg.points) == 5
    assert list(msg.points[2].velocities) == t.knots[2, :, 1].tolist()
    back = trajectory_from_msg(msg)
    assert back == t  # knot times are exact in nanoseconds here, knots exact float64


def test_trajectory_reordered_to_expected_names():
    t = _traj()
    msg = trajectory_to_msg(t)
    perm = [2, 0, 1]
    msg.joint_names = [NAMES[i] for i in perm]
    for p, k in zip(msg.points, t.knots):
        p.positions = k[perm, 0].tolist()
        p.velocities = k[perm, 1].tolist()
        p.accelerations = k[perm, 2].tolist()
    back = trajectory_from_msg(msg, NAMES)
    assert back.joint_names == NAMES
    np.testing.assert_array_equal(back.knots, t.knots)


def test_trajectory_empty_velocities_mean_zero():
    msg = JointTrajectory(joint_names=NAMES)
    msg.points = [JointTrajectoryPoint(positions=[0.0] * 3, time_from_start=duration_to_msg(0)),
                  JointTrajectoryPoint(positions=[1.0, 2.0, 3.0],
                                       time_from_start=duration_to_msg(1.0))]
    t = trajectory_from_msg(msg)
    assert np.all(t.knots[:, :, 1:] == 0.0)
    assert t.knots[1, :, 0].tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("mutate, needle", [
    (lambda m: setattr(m, "joint_names", ["joint1", "joint2"]), "expected 3"),
    (lambda m: setattr(m, "joint_names", ["joint1", "joint2", "elbow"]), "unknown joint(s) ['elbow']"),
    (lambda m: setattr(m.points[1], "positions", [0.0, 1.0]), "point 1.positions: expected 3"),
    (lambda m: setattr(m.points[1], "velocities", [0.0]), "point 1.velocities: expected 3"),
    (lambda m: setattr(m.points[1], "positions", [0.0, math.nan, 1.0]), "non-finite"),
    (lambda m: setattr(m.points[2], "time_from_start", duration_to_msg(0.1)), "strictly increasing"),
    (lambda m: setattr(m, "points", m.points[:1]), "at least 2 points"),
])
def test_trajectory_from_msg_errors(mutate, needle):
    msg = trajectory_to_msg(_traj())
    mutate(msg)
    with pytest.raises(ValueError) as e:
        trajectory_from_msg(msg, NAMES)
    assert needle in str(e.value)


def test_point_to_state():
    p = JointTrajectoryPoint(positions=[1.0, 2.0, 3.0])
    s = point_to_state(p, "start")
    assert s.shape == (3, 3) and s[:, 0].tolist() == [1.0, 2.0, 3.0] and not s[:, 1:].any()
    p.velocities = [0.1, 0.2, 0.3]
    p.accelerations = [1.0, 1.0, 1.0]
    s = point_to_state(p, "goal")
    assert s[:, 1].tolist() == [0.1, 0.2, 0.3] and s[:, 2].tolist() == [1.0] * 3


@pytest.mark.parametrize("field, values, needle", [
    ("velocities", [1.0], "start.velocities: expected 3 values (one per position) or none (= zero), got 1"),
    ("accelerations", [1.0] * 4, "start.accelerations: expected 3 values"),
])
def test_point_to_state_velocities_and_accelerations_follow_the_positions(field, values, needle):
    p = JointTrajectoryPoint(positions=[0.0, 0.0, 0.0])
    setattr(p, field, values)
    with pytest.raises(PlanningRequestError) as e:
        point_to_state(p, "start")
    assert needle in str(e.value)


def test_point_to_state_only_converts():
    """The joint count is the core's check (one wording, validate_request), not the conversion's."""
    p = JointTrajectoryPoint(positions=[1.0, 2.0], velocities=[0.5, 0.25])
    np.testing.assert_array_equal(point_to_state(p, "goal"), [[1.0, 0.5, 0.0], [2.0, 0.25, 0.0]])
    assert point_to_state(JointTrajectoryPoint(), "goal").shape == (0, 3)


def _request(**kw):
    r = PlanTrajectory.Request()
    r.start.positions = [0.0, 0.0, 0.0]
    r.goal.positions = [1.0, 0.5, -1.0]
    r.duration = 1.0
    for k, v in kw.items():
        setattr(r, k, v)
    return r


def test_request_to_plan_args_defaults():
    a = request_to_plan_args(_request(), "bpnn")
    assert a["method"] == "bpnn" and a["seed"] == 0 and a["joint_names"] is None
    assert a["duration"] == 1.0
    assert a["goal"][:, 0].tolist() == [1.0, 0.5, -1.0]
    a = request_to_plan_args(_request(method="pso", seed=7, joint_names=NAMES), "bpnn")
    assert a["method"] == "pso" and a["seed"] == 7 and a["joint_names"] == NAMES


def test_an_allowed_planning_time_of_zero_is_the_nodes_default():
    assert request_to_plan_args(_request(), "qc", 30.0)["allowed_planning_time"] == 30.0
    assert request_to_plan_args(_request(), "qc")["allowed_planning_time"] is None
    a = request_to_plan_args(_request(allowed_planning_time=0.25), "qc", 30.0)
    assert a["allowed_planning_time"] == 0.25


@pytest.mark.parametrize("kw, match", [
    (dict(joint_names=["joint1", "joint2"]), r"joint_names: expected 3 joints \['joint1', "),
    (dict(goal=JointTrajectoryPoint(positions=[1.0, 0.5])), "goal: expected 3 joints, got 2"),
    (dict(duration=math.nan), "duration must be a finite number of seconds, got nan"),
    (dict(allowed_planning_time=-0.5), "allowed_planning_time must be a positive, finite number "
                                       "of seconds, got -0.5"),
    (dict(allowed_planning_time=math.inf), "allowed_planning_time must be a positive, finite "
                                           "number of seconds, got inf"),
])
def test_converted_requests_are_checked_by_the_core_alone(kw, match):
    args = request_to_plan_args(_request(**kw), "qc")  # converts without complaint
    with pytest.raises(PlanningRequestError, match=match):
        Planner(default_arm()).request(**args)


def test_every_error_code_is_a_service_constant_of_the_same_value():
    """The srv's constants are ErrorCode's (those a node answers; the others are client-side)."""
    R = PlanTrajectory.Response
    answered = {"SUCCESS", "INVALID_REQUEST", "NO_MODEL", "BUSY", "INTERNAL_ERROR",
                "EXECUTION_FAILED"}
    for code in ErrorCode:
        if code.name in answered:
            assert getattr(R, code.name) == code.value
        else:
            assert not hasattr(R, code.name)
    resp = error_to_response(ErrorCode.BUSY, "busy", R())
    assert (resp.success, resp.error_code, resp.message) == (False, R.BUSY, "busy")
    with pytest.raises(ValueError, match="failure code"):
        error_to_response(ErrorCode.SUCCESS, "", R())


def test_every_plan_outcome_is_a_service_constant_of_the_same_value():
    R = PlanTrajectory.Response
    constants = {k.removeprefix("OUTCOME_"): getattr(R, k) for k in dir(R)
                 if k.startswith("OUTCOME_")}
    assert constants == {o.name: o.value for o in PlanOutcome}
    assert R().outcome == PlanOutcome.PLANNED  # (the default of a response)


def test_result_response_dict_matches_core_to_dict():
    arm = default_arm()
    res = Planner(arm).plan([0, 0, 0], [1.0, 0.5, -1.0], 1.0, "qc")
    resp = result_to_response(res, PlanTrajectory.Response(), "ok")
    assert resp.success and resp.method == "qc" and resp.objective == res.objective
    assert resp.error_code == PlanTrajectory.Response.SUCCESS and resp.fallback is False
    assert resp.outcome == resp.OUTCOME_PLANNED
    assert (resp.candidate_source, resp.candidate_head, resp.candidate_exemplar,
            resp.candidate_scale, resp.refinement_steps) == ("qc", 0, 0, 0.0, 0)
    d = response_to_dict(resp)
    assert d == res.to_dict()
    assert d["allowed_planning_time"] is None and resp.allowed_planning_time == 0.0
    assert d["outcome"] == "PLANNED" and d["candidate_source"] == "qc"


@pytest.mark.parametrize("candidate, outcome", [
    (Candidate(CandidateSource.NETWORK, head=3, refined=5), PlanOutcome.CHECK_EARLIER_STEP),
    (Candidate(CandidateSource.EXEMPLAR, exemplar=2, refined=1), PlanOutcome.GUARD_UNREFINED),
    (Candidate(CandidateSource.NETWORK, scale=0.25), PlanOutcome.SCALED_CORRECTION),
    (Candidate(CandidateSource.PSO), PlanOutcome.OUTSIDE_DOMAIN),
    (Candidate(CandidateSource.QC, refined=2), PlanOutcome.PLANNED),
])
def test_the_outcome_and_the_candidate_travel_as_fields(candidate, outcome):
    """result_to_response writes them, response_to_result reads them back (not the candidate
    string, which says the same in words)."""
    import dataclasses

    res = Planner(default_arm()).plan([0, 0, 0], [1.0, 0.5, -1.0], 1.0, "qc")
    res = dataclasses.replace(res, candidate=candidate, outcome=outcome,
                              fallback=outcome.fallback, allowed_planning_time=2.0)
    resp = result_to_response(res, PlanTrajectory.Response(), "ok")
    assert resp.outcome == outcome.value and resp.candidate == str(candidate)
    assert resp.candidate_head == (candidate.head if candidate.source.value == "network" else 0)
    assert resp.candidate_exemplar == (candidate.exemplar or 0)
    assert resp.refinement_steps == candidate.refined
    resp.candidate = "(not read)"
    back = response_to_result(resp)
    assert back.outcome is outcome and back.candidate == candidate
    assert back.trajectory == res.trajectory and back.warnings == res.warnings
    assert (back.objective, back.objective_qc, back.method, back.fallback,
            back.allowed_planning_time) == (res.objective, res.objective_qc, "qc",
                                            outcome.fallback, 2.0)
    assert response_to_dict(resp) == res.to_dict()


def test_a_response_without_a_plan_or_of_an_unknown_outcome_is_not_read_as_a_result():
    R = PlanTrajectory.Response
    with pytest.raises(ValueError, match=r"carries no plan \(error_code 2: no model\)"):
        response_to_result(error_to_response(ErrorCode.NO_MODEL, "no model", R()))
    res = Planner(default_arm()).plan([0, 0, 0], [1.0, 0.5, -1.0], 1.0, "qc")
    resp = result_to_response(res, R(), "ok")
    resp.outcome = 200
    with pytest.raises(ValueError, match="unknown outcome 200"):
        response_to_result(resp)


def test_the_response_reports_the_allowance_the_cut_and_a_negligible_request():
    arm = default_arm()
    cut = Planner(arm).plan([0, 0, 0], [1.0, 0.5, -1.0], 1.0, "pso", allowed_planning_time=0.05)
    resp = result_to_response(cut, PlanTrajectory.Response(), "ok")
    assert resp.allowed_planning_time == 0.05 and resp.deadline_reached
    assert resp.outcome == resp.OUTCOME_DEADLINE_CUT and resp.candidate_source == "pso"
    assert not resp.negligible_vibration and response_to_dict(resp) == cut.to_dict()
    slow = Planner(arm).plan([0, 0, 0], [1.0, 0.5, -1.0], 60.0, "pso", allowed_planning_time=1.0)
    resp = result_to_response(slow, PlanTrajectory.Response(), "ok")
    assert resp.negligible_vibration and not resp.deadline_reached
    assert resp.outcome == resp.OUTCOME_NEGLIGIBLE_VIBRATION and resp.candidate_source == "qc"
    assert response_to_dict(resp) == slow.to_dict()


def test_a_calm_request_converts_with_the_node_defaults():
    req = PlanTrajectory.Request()
    req.goal.positions = [1.0, 0.5, -1.0]
    req.start.positions = [0.0, 0.0, 0.0]
    req.duration = 0.0
    args = request_to_calm_args(req, "qc", 30.0, 0.2)
    assert "duration" not in args
    assert (args["method"], args["tolerance"], args["allowed_planning_time"]) == ("qc", 0.2, 30.0)
    req.residual_tolerance = 0.05
    assert request_to_calm_args(req, "qc", 30.0, 0.2)["tolerance"] == 0.05


def test_the_calm_response_states_the_chosen_duration_and_residual():
    from flexarm_planner.planning.calm import CalmSettings, fastest_calm_move

    planner = Planner(default_arm())
    res = fastest_calm_move(planner, [0, 0, 0], [1.0, 0.5, -1.0], "qc", 0.1)
    resp = calm_result_to_response(res, PlanTrajectory.Response(), "ok")
    assert resp.success and resp.error_code == PlanTrajectory.Response.SUCCESS
    assert (resp.duration, resp.residual_amplitude, resp.residual_tolerance) == (
        res.duration, res.residual, 0.1)
    assert resp.planning_time == res.planning_time and resp.objective == res.plan.objective
    assert trajectory_from_msg(resp.trajectory).duration == pytest.approx(res.duration, abs=1e-9)
    plain = result_to_response(res.plan, PlanTrajectory.Response(), "ok")
    assert plain.duration == pytest.approx(res.duration, abs=1e-12)
    assert math.isnan(plain.residual_amplitude) and math.isnan(plain.residual_tolerance)
    missed = fastest_calm_move(planner, [0, 0, 0], [1.0, 0.5, -1.0], "qc", 1e-6,
                               settings=CalmSettings(max_duration=0.6))
    with pytest.raises(ValueError, match="needs a result that met its tolerance, got not_met"):
        calm_result_to_response(missed, PlanTrajectory.Response())


def _joint_state(ns, names, position, effort=()):
    from sensor_msgs.msg import JointState
    m = JointState(name=list(names), position=list(position), effort=list(effort))
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return m


def _vibration(ns, names, deflection):
    from flexarm_interfaces.msg import VibrationState
    v = VibrationState(joint_names=list(names), deflection=list(deflection))
    v.header.stamp.sec, v.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return v


def test_recording_joins_stamps_reorders_joints_and_keeps_the_efforts():
    from flexarm_planner.ros.client import recording_from_messages
    # joints published in another order than the arm's; one vibration sample without a match
    commanded = [_joint_state(k * 1_000_000, ["b", "a"], [k, -k], [2.0 * k, -2.0 * k])
                 for k in range(3)]
    vibration = [_vibration(k * 1_000_000, ["a", "b"], [0.1 * k, 0.2 * k]) for k in range(4)]
    rec = recording_from_messages(commanded, vibration, ["a", "b"])
    np.testing.assert_allclose(rec.t, [0.0, 1e-3, 2e-3])
    np.testing.assert_allclose(rec.theta[:, 0], [0.0, -1.0, -2.0])
    np.testing.assert_allclose(rec.deflection[2], [0.2, 0.4])
    np.testing.assert_allclose(rec.effort[:, 0], [0.0, -2.0, -4.0])
    # an arm that does not report effort (empty arrays): the recording has none
    commanded = [_joint_state(k * 1_000_000, ["a", "b"], [k, k]) for k in range(3)]
    assert recording_from_messages(commanded, vibration, ["a", "b"]).effort is None


def test_request_band_reads_the_three_fields_zero_meaning_the_nodes():
    from flexarm_interfaces.srv import PlanTrajectory

    from flexarm_planner.planning.band import RobustnessBand
    from flexarm_planner.ros.conversions import request_band

    node = RobustnessBand(0.1, 0.0, 0.3)
    req = PlanTrajectory.Request()
    assert request_band(req, node) is None  # all 0: the planner's settings decide
    req.stiffness_uncertainty = 0.25
    assert request_band(req, node) == RobustnessBand(0.25, 0.0, 0.3)
    req.stiffness_uncertainty, req.payload_lower, req.payload_upper = 0.0, 0.1, 0.2
    assert request_band(req, node) == RobustnessBand(0.1, 0.1, 0.2)
    req.payload_upper = 0.05
    with pytest.raises(PlanningRequestError, match="payload_upper must not be below"):
        request_band(req, node)


def test_a_response_naming_its_candidate_in_text_only_is_read_from_the_text():
    from flexarm_planner.physics.trajectory import rest_state
    from flexarm_planner.planning.qc import qc_trajectory

    resp = PlanTrajectory.Response()
    resp.success = True
    resp.trajectory.joint_names = ["joint1", "joint2", "joint3"]
    resp.trajectory.points = trajectory_to_msg(
        qc_trajectory(rest_state(np.zeros(3)), rest_state(np.ones(3)), 1.0)).points
    resp.candidate = "network x0.75 +gn2"
    assert response_to_result(resp).candidate == Candidate.parse("network x0.75 +gn2")
    resp.candidate = ""
    with pytest.raises(ValueError, match="names no candidate"):
        response_to_result(resp)
