"""The load benchmark in small (issue 14): 4 client processes x 100 requests (bpnn, qc and
invalid ones) against a real planner; fails on any lost response or internal error."""
import json
import subprocess
import sys

import pytest

from conftest import REPO, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_four_clients_hundred_requests_nothing_lost(tmp_path):
    out = tmp_path / "load.json"
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_load.py"), "--clients",
                        "4", "--requests", "100", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, env=ros_env())
    assert out.exists(), r.stdout + r.stderr
    s = json.loads(out.read_text())
    assert s["requests"] == 400
    assert s["lost"] == 0, s["lost_at"]
    assert s["internal"] == 0 and s["failed"] == 0 and s["accepted_invalid"] == 0, s["examples"]
    assert r.returncode == 0, r.stdout + r.stderr
