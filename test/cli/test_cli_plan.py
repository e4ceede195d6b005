"""`flexarm plan`: --local --json output, refused requests, the service path."""
import json
import subprocess
import sys

import pytest

from conftest import RUN_NAMESPACE, ros_env, start_node
from support.ros_helpers import GOAL, cli

KEYS = {"joint_names", "points", "objective", "objective_qc", "method", "planning_time",
        "warnings", "candidate"}


def _plan(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "plan", *args],
                          capture_output=True, text=True, timeout=timeout, env=ros_env())


def test_local_json_keys():
    r = _plan("--local", "--json", "--method", "qc", "--goal", *map(str, GOAL))
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.strip()]
    assert len(lines) == 1
    d = json.loads(lines[0])
    assert set(d) == KEYS
    assert d["method"] == "qc" and d["objective"] == d["objective_qc"] > 0
    assert d["points"][-1]["positions"] == GOAL
    assert "rclpy" not in r.stderr


def test_local_does_not_import_rclpy():
    code = ("import sys\nfrom flexarm_planner import cli\n"
            "rc = cli.main(['plan', '--local', '--json', '--method', 'qc', '--goal', '1', '0', '0'])\n"
            "print('RCLPY', 'rclpy' in sys.modules, rc, file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "RCLPY False 0" in r.stderr, r.stderr


@pytest.mark.parametrize("args, message", [
    (["--goal", "1.0", "0.5", "3.0"], "goal position of joint 3 (joint3) = 3 rad is outside"),
    (["--goal", "1.0", "0.5"], "goal: expected 3 joint positions"),
    (["--goal", "1.0", "0.5", "-1.0", "--duration", "0"], "duration must be positive"),
])
def test_local_bad_request_exits_1_with_message(args, message):
    r = _plan("--local", "--method", "qc", *args)
    assert r.returncode == 1
    assert message in r.stderr
    assert r.stdout == ""
    assert "Traceback" not in r.stderr


def test_no_planner_is_a_clear_error():
    r = _plan("--timeout", "1", "--goal", *map(str, GOAL), "--service", "/nobody/plan_trajectory")
    assert r.returncode == 1
    assert "no planner serves /nobody/plan_trajectory" in r.stderr


@pytest.mark.ros
def test_service_json_same_keys_and_plan_as_local():
    node = start_node(*cli("planner", "--model", "none", "--ros-args", "-r",
                           f"__ns:={RUN_NAMESPACE}"), ready="planner ready", timeout=60)
    service = ("--service", f"{RUN_NAMESPACE}/plan_trajectory")
    try:
        r = _plan("--json", "--method", "qc", "--goal", *map(str, GOAL), *service)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        local = json.loads(_plan("--local", "--json", "--method", "qc", "--goal",
                                 *map(str, GOAL)).stdout)
        assert set(d) == set(local) == KEYS
        assert d["points"] == local["points"]
        assert d["objective"] == local["objective"]
        bad = _plan("--method", "qc", "--goal", "1.0", "0.5", "3.0", *service)
        assert bad.returncode == 1 and "outside the joint limits" in bad.stderr
    finally:
        node.stop()
