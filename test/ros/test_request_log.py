"""The planner node's request log (flexarm_planner/ros/request_log.py, no ROS): which answers
get their own INFO line, and the periodic summary's counts and planning-time figures."""
import threading

import pytest

from flexarm_planner.ros.request_log import (FAILED, REFUSED, RequestLog, is_notable)


@pytest.mark.parametrize("method, fallback, warnings, cut, executed, notable", [
    ("bpnn", False, [], False, False, False),
    ("qc", False, (), False, False, False),
    ("pso", False, [], False, False, True),
    ("bpnn", True, ["outside the domain"], False, False, True),
    ("bpnn", False, ["via-point positions clipped"], False, False, True),
    ("bpnn", False, [], True, False, True),
    ("qc", False, [], False, True, True),
])
def test_routine_answers_are_not_notable_the_rest_are(method, fallback, warnings, cut, executed,
                                                      notable):
    assert is_notable(method, fallback, warnings, cut, executed) is notable


def test_summary_counts_outcomes_and_planning_times_then_starts_afresh():
    log = RequestLog()
    assert log.summary(10.0) is None  # nothing answered: no line
    for ms in (1.0, 2.0, 3.0, 4.0):
        log.add("bpnn", ms * 1e-3)
    log.add("qc", 0.5e-3)
    log.add(REFUSED)
    log.add(FAILED)
    line = log.summary(10.0)
    assert line.startswith("answered 7 requests in the last 10 s (bpnn 4, ")
    assert "qc 1" in line and "refused 1" in line and "failed 1" in line
    # median of 0.5, 1, 2, 3, 4 ms is 2 ms; the max 4 ms
    assert "planning time p50 2.00 ms" in line and "max 4.00 ms" in line
    assert log.summary(10.0) is None  # counted afresh


def test_refusals_alone_have_no_planning_time_and_one_request_is_singular():
    log = RequestLog()
    log.add(REFUSED)
    assert log.summary(5.0) == "answered 1 request in the last 5 s (refused 1)"


def test_concurrent_adds_are_all_counted():
    log = RequestLog()
    threads = [threading.Thread(target=lambda: [log.add("bpnn", 1e-3) for _ in range(500)])
               for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert log.summary(1.0).startswith("answered 4000 requests")
