"""Property-based requests over DDS (issue 14): FLEXARM_DDS_EXAMPLES generated requests to a
real planner node (100 in the suite; the issue's figure, 200, with FLEXARM_DDS_EXAMPLES=200);
every one is answered, none with an internal error, each with the outcome the pure validator
gives for it, and the node keeps serving."""
import os

import pytest
from hypothesis import HealthCheck, assume, given, settings

from support.request_strategies import request_fields
from support.ros_helpers import node_and_client

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EXAMPLES = int(os.environ.get("FLEXARM_DDS_EXAMPLES", "100"))
NS = "/props"


@pytest.fixture(scope="module")
def planner_system():
    with node_and_client("planner", "--pso-particles", "4", "--pso-iterations", "2",
                         "--pso-polish", "0", namespace=NS, client_name="test_ros_properties",
                         start_timeout=90, wait_timeout=60, retries=0) as system:
        yield system


def _ros_request(fields):
    from flexarm_interfaces.srv import PlanTrajectory

    req = PlanTrajectory.Request()
    for name in ("start", "goal"):
        pos, vel, acc = fields[name]
        point = getattr(req, name)
        point.positions, point.velocities, point.accelerations = pos, vel, acc
    req.duration = float(fields["duration"])
    req.method = fields["method"]
    req.seed = fields["seed"]
    req.joint_names = list(fields["joint_names"])
    return req


def _local_outcome(req):
    """(accepted, refusal message) of the pure validator for the node's view of ``req``."""
    from flexarm_planner.errors import PlanningRequestError
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.request import validate_request
    from flexarm_planner.ros.conversions import request_to_plan_args

    try:
        validate_request(default_arm(), **request_to_plan_args(req, "bpnn"))
        return True, ""
    except PlanningRequestError as exc:
        return False, str(exc)


def test_generated_requests_over_dds(planner_system):
    from flexarm_planner.errors import ErrorCode

    node, client = planner_system
    seen = {"accepted": 0, "refused": 0}

    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(request_fields(uint32_seed=True))
    def one(fields):
        assume("\x00" not in fields["method"])  # a ROS string ends at NUL
        # duration 0 is the fastest calm move, a search (test_ros_planner.py tests it)
        assume(fields["duration"] != 0.0)
        req = _ros_request(fields)
        accepted, why = _local_outcome(req)
        resp = client.plan(req, timeout=60.0, retries=0)
        assert resp.error_code != ErrorCode.INTERNAL_ERROR, resp.message
        assert "internal planner error" not in resp.message
        assert resp.success == accepted, (resp.message, why)
        if accepted:
            assert resp.error_code == ErrorCode.SUCCESS and len(resp.trajectory.points) >= 2
        else:
            assert resp.error_code == ErrorCode.INVALID_REQUEST and why in resp.message
        seen["accepted" if accepted else "refused"] += 1

    one()
    assert node.proc.poll() is None, node.output
    assert seen["accepted"] >= 0.2 * EXAMPLES and seen["refused"] >= 0.2 * EXAMPLES, seen
    from flexarm_planner.ros.client import plan_request

    assert client.plan(plan_request([1.0, 0.5, -1.0], method="bpnn"), timeout=30).success
