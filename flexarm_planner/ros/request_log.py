"""What the planner node logs per request, and its periodic summary (no ROS imports).

An rclpy log call is costly in Python (rclpy's ``RcutilsLogger.log`` finds its caller with
``inspect`` on every call its level lets through; ``benchmarks/bench_logging.py`` measures it):
at hundreds of requests a second one INFO line per answer took a large share of the planner
node's CPU (figures: docs/robustness.md, "The general model, and logging under load").
So by default (``request_log: notable``) a routine answer (a successful ``qc`` or ``bpnn``
plan, no fallback, no warning, no deadline cut, not executed) is logged at DEBUG, and every
``log_summary_period`` seconds one INFO line sums up the answers since the last one
(:meth:`RequestLog.summary`).  ``request_log: all`` logs every answer at INFO as before.
Refusals and failures are always logged (WARNING / ERROR).
"""
from __future__ import annotations

import collections
import threading
from typing import Optional

import numpy as np

__all__ = ["REQUEST_LOG_MODES", "REFUSED", "FAILED", "is_notable", "RequestLog"]

#: values of the planner parameter ``request_log``
REQUEST_LOG_MODES = ("notable", "all")
#: outcome keys of answers that are not plans
REFUSED = "refused"
FAILED = "failed"
#: planning times kept per summary period (a bounded sample: the summary's percentiles are of
#: the latest ones beyond this)
MAX_TIMES = 100_000


def is_notable(method: str, fallback: bool, warnings, deadline_reached: bool,
               executed: bool) -> bool:
    """Whether a successful answer deserves its own INFO line under ``request_log: notable``:
    a PSO search (slow, rare), any fallback, warning or deadline cut, or an executed plan."""
    return method == "pso" or fallback or bool(warnings) or deadline_reached or executed


class RequestLog:
    """Thread-safe counts of the node's answers since the last summary, by outcome (the method
    that answered, :data:`REFUSED` or :data:`FAILED`), and the planning times of the plans."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: collections.Counter = collections.Counter()
        self._times: collections.deque = collections.deque(maxlen=MAX_TIMES)

    def add(self, outcome: str, planning_time: Optional[float] = None) -> None:
        """Count one answer; ``planning_time`` (s) for a plan."""
        with self._lock:
            self._counts[outcome] += 1
            if planning_time is not None:
                self._times.append(float(planning_time))

    def summary(self, period: float) -> Optional[str]:
        """One line about the answers counted since the last call, which it starts afresh;
        None when there were none.  ``period``: the seconds it covers (for the text)."""
        with self._lock:
            counts, times = self._counts, np.asarray(self._times)
            self._counts, self._times = collections.Counter(), collections.deque(maxlen=MAX_TIMES)
        total = sum(counts.values())
        if total == 0:
            return None
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
        line = f"answered {total} request{'s' if total != 1 else ''} in the last {period:g} s ({kinds})"
        if len(times):
            p50, p99 = np.percentile(times, [50, 99]) * 1e3
            line += (f"; planning time p50 {p50:.2f} ms, p99 {p99:.2f} ms, max "
                     f"{times.max() * 1e3:.2f} ms")
        return line
