"""A client of the running flexarm system (planner + simulator), used by the demo, the tests and
the benchmark: plan, execute on the simulator's ``follow_joint_trajectory`` action, reset the
simulator, wait for motion summaries, record vibration.

The client node spins in a background thread with its own rclpy Context.

Lost responses: planning is idempotent, so a PlanTrajectory request that gets no response within
its attempt timeout is sent again, a bounded number of times (:func:`call_with_retries`), and
each retry is logged.  All clients use the service QoS of :mod:`flexarm_planner.ros.qos`
(KEEP_LAST 1000, not the default 10, which loses responses under concurrency).
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Optional

import numpy as np
import rclpy
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from flexarm_interfaces.action import FollowJointTrajectory
from flexarm_interfaces.msg import JointTolerance, MotionSummary, VibrationState
from flexarm_interfaces.srv import PlanTrajectory
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from flexarm_planner.errors import ErrorCode, FlexarmError
from flexarm_planner.identification.recording import Recording
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.planning.planner import PlanResult
from flexarm_planner.ros.conversions import response_to_result, trajectory_to_msg
from flexarm_planner.ros.qos import service_qos

__all__ = ["SystemClient", "plan_request", "follow_goal", "GoalRejected", "PlanningFailed",
           "Execution",
           "call_with_retries", "attempt_timeout_for", "DEFAULT_RETRIES", "QUICK_ATTEMPT_TIMEOUT"]

#: Retries of a PlanTrajectory request that timed out (so at most 1 + DEFAULT_RETRIES attempts).
DEFAULT_RETRIES = 2
#: Attempt timeout [s] of quick requests (qc, bpnn, empty method): they plan in milliseconds,
#: so no response within this time means a lost request or response, or a planner that is down.
QUICK_ATTEMPT_TIMEOUT = 10.0


def attempt_timeout_for(method: str, total: float, duration: float | None = None) -> float:
    """Seconds one attempt waits: ``total`` for pso (a search may take minutes) and for the
    fastest calm move (``duration`` 0: a plan per duration tried), else
    min(total, QUICK_ATTEMPT_TIMEOUT)."""
    if method.strip() == "pso" or duration == 0.0:
        return float(total)
    return min(float(total), QUICK_ATTEMPT_TIMEOUT)


def call_with_retries(client, request, wait: Callable[[object, float], bool],
                      attempt_timeout: float, retries: int = DEFAULT_RETRIES,
                      log: Optional[Callable[[str], None]] = None):
    """Send ``request`` on ``client`` (an rclpy Client); return the response.

    ``wait(future, seconds) -> bool`` waits for the future (spinning, or on an event set by a
    spinning thread).  A request without a response within ``attempt_timeout`` is withdrawn
    (``remove_pending_request``: a late answer is then dropped) and sent again, at most
    ``retries`` times, after waiting up to ``attempt_timeout`` for the service if it is gone
    (a restarting planner); ``log`` gets one line per retry.  Only for idempotent requests.
    Raises TimeoutError after the last attempt."""
    attempts = int(retries) + 1
    for attempt in range(1, attempts + 1):
        fut = client.call_async(request)
        if wait(fut, attempt_timeout) and fut.done():
            return fut.result()
        client.remove_pending_request(fut)
        if attempt == attempts:
            break
        if log is not None:
            log(f"no response from {client.srv_name} within {attempt_timeout:g} s (attempt "
                f"{attempt} of {attempts}); sending the request again (planning is idempotent)")
        if not client.service_is_ready():  # the planner is down (restarting?): wait for it
            if log is not None:
                log(f"{client.srv_name} is not available; waiting up to {attempt_timeout:g} s "
                    "for it to come back")
            client.wait_for_service(timeout_sec=attempt_timeout)
    raise TimeoutError(f"no response from {client.srv_name} within {attempt_timeout:g} s "
                       f"({attempts} attempt{'s' if attempts > 1 else ''})")


class GoalRejected(FlexarmError, RuntimeError):
    """The simulator refused a follow_joint_trajectory goal at acceptance (its log says why)."""


class PlanningFailed(FlexarmError, RuntimeError):
    """The planner answered without success: ``code`` is the response's error_code (an
    :class:`~flexarm_planner.errors.ErrorCode`; INTERNAL_ERROR for one this client does not
    know), ``response`` the response (an EXECUTION_FAILED one still carries the plan), the
    message the response's."""

    def __init__(self, response):
        super().__init__(str(response.message))
        try:
            self.code = ErrorCode(int(response.error_code))
        except ValueError:  # a code of a newer planner
            self.code = ErrorCode.INTERNAL_ERROR
        self.response = response


def follow_goal(trajectory, path_tolerance=None, goal_tolerance=None,
                goal_time_tolerance: float = 0.0) -> FollowJointTrajectory.Goal:
    """A FollowJointTrajectory goal: ``trajectory`` a trajectory_msgs/JointTrajectory;
    tolerances as {joint name: position tolerance [rad]} or {name: (position, velocity)}."""
    from flexarm_planner.ros.conversions import duration_to_msg

    def tolerances(spec):
        out = []
        for name, value in (spec or {}).items():
            pos, vel = (value, 0.0) if not isinstance(value, (tuple, list)) else value
            out.append(JointTolerance(name=name, position=float(pos), velocity=float(vel)))
        return out

    goal = FollowJointTrajectory.Goal()
    goal.trajectory = trajectory
    goal.path_tolerance = tolerances(path_tolerance)
    goal.goal_tolerance = tolerances(goal_tolerance)
    goal.goal_time_tolerance = duration_to_msg(goal_time_tolerance)
    return goal


class Execution:
    """A goal accepted by the simulator: ``feedback`` collects its feedback messages,
    :meth:`result` waits for its result (FollowJointTrajectory.Result) and ``status``
    (action_msgs/GoalStatus code), :meth:`cancel` asks the simulator to stop."""

    def __init__(self, handle, feedback: list):
        self.handle = handle
        self.feedback = feedback
        self._done = threading.Event()
        self._result = None
        handle.get_result_async().add_done_callback(self._on_result)

    def _on_result(self, fut) -> None:
        self._result = fut.result()
        self._done.set()

    def result(self, timeout: float):
        if not self._done.wait(timeout):
            raise TimeoutError(f"no follow_joint_trajectory result within {timeout:g} s")
        return self._result.result

    @property
    def status(self) -> int:
        return self._result.status if self._result is not None else 0

    def cancel(self, timeout: float = 10.0) -> None:
        ev = threading.Event()
        self.handle.cancel_goal_async().add_done_callback(lambda _f: ev.set())
        if not ev.wait(timeout):
            raise TimeoutError(f"no cancel response within {timeout:g} s")


def plan_request(goal, start=None, duration=1.0, method="", seed=0, *, execute=False,
                 joint_names=None, allowed_planning_time=0.0,
                 residual_tolerance=0.0, payload=0.0, stiffness_uncertainty=0.0,
                 payload_band=(0.0, 0.0)) -> PlanTrajectory.Request:
    """A PlanTrajectory request from rest at ``start`` (default zeros) to rest at ``goal``;
    ``allowed_planning_time`` s, 0 = the node's default; ``duration`` 0 = the fastest calm
    move with ``residual_tolerance`` m (0 = the node's default); ``payload`` kg at the tip
    (0 = none); the robustness band ``stiffness_uncertainty`` (relative) and ``payload_band``
    (lower, upper) kg (0 = the node's default; docs/uncertainty.md)."""
    req = PlanTrajectory.Request()
    req.goal.positions = [float(x) for x in goal]
    req.start.positions = [float(x) for x in (start if start is not None else [0.0] * len(goal))]
    req.duration = float(duration)
    req.method = method
    req.seed = int(seed)
    req.execute = bool(execute)
    req.allowed_planning_time = float(allowed_planning_time)
    req.residual_tolerance = float(residual_tolerance)
    req.payload = float(payload)
    req.stiffness_uncertainty = float(stiffness_uncertainty)
    req.payload_lower, req.payload_upper = (float(x) for x in payload_band)
    if joint_names:
        req.joint_names = list(joint_names)
    return req


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def recording_from_messages(commanded: list, vibration: list, joint_names: list[str]
                            ) -> Recording:
    """A :class:`Recording` of the samples whose commanded joint state (sensor_msgs/JointState)
    and vibration (VibrationState) carry the same stamp, in time order, columns in the order
    of ``joint_names``.  The joint torques (``effort``) are kept when every matched commanded
    joint state carries one per joint.  Raises RuntimeError when fewer than 2 samples match."""
    by_stamp = {}
    for m in commanded:
        order = [list(m.name).index(j) for j in joint_names]
        effort = (np.asarray(m.effort, float)[order] if len(m.effort) == len(m.name)
                  else None)
        by_stamp[_stamp_ns(m)] = (np.asarray(m.position, float)[order], effort)
    rows = []
    for v in vibration:
        ns = _stamp_ns(v)
        if ns in by_stamp:
            order = [list(v.joint_names).index(j) for j in joint_names]
            theta, effort = by_stamp[ns]
            rows.append((ns, theta, np.asarray(v.deflection, float)[order], effort))
    rows.sort(key=lambda r: r[0])
    unique = [r for i, r in enumerate(rows) if i == 0 or r[0] != rows[i - 1][0]]
    if len(unique) < 2:
        raise RuntimeError(f"recorded {len(unique)} samples with both a commanded joint state "
                           "and a vibration message: is the simulator publishing?")
    t0 = unique[0][0]
    effort = (np.stack([r[3] for r in unique]) if all(r[3] is not None for r in unique)
              else None)
    return Recording(np.array([(r[0] - t0) * 1e-9 for r in unique]),
                     np.stack([r[1] for r in unique]), np.stack([r[2] for r in unique]),
                     effort)


class SystemClient:
    """Client of the planner and the simulator.  ``retries``: how often a planning request
    without a response is sent again (each retry logged as a warning of the client node)."""

    def __init__(self, namespace: str = "/flexarm", name: str = "flexarm_client",
                 retries: int = DEFAULT_RETRIES):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.retries = int(retries)
        self.retried = 0  # retries made so far (for tests and benchmarks)
        ns = namespace.rstrip("/")
        self.plan_client = self.node.create_client(PlanTrajectory, f"{ns}/plan_trajectory",
                                                   qos_profile=service_qos())
        self.reset_client = self.node.create_client(Trigger, f"{ns}/reset")
        self.follow_client = ActionClient(self.node, FollowJointTrajectory,
                                          f"{ns}/follow_joint_trajectory")
        self._cond = threading.Condition()
        self.summaries: list[MotionSummary] = []
        self.vibration: list[VibrationState] = []
        self.joint_state_times: list[float] = []   # monotonic receipt times
        self.joint_state_stamps: list[float] = []  # header stamps (the simulator's clock)
        self.record_vibration = False
        self.node.create_subscription(MotionSummary, f"{ns}/motion_summary", self._on_summary, 10)
        self.node.create_subscription(VibrationState, f"{ns}/vibration", self._on_vibration, 100)
        self.node.create_subscription(JointState, f"{ns}/joint_states", self._on_joint_state, 100)
        self.commanded: list[JointState] = []  # recorded with record_vibration
        self.node.create_subscription(JointState, f"{ns}/commanded_joint_states",
                                      self._on_commanded, 100)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - shutdown
            pass

    def _on_summary(self, msg):
        with self._cond:
            self.summaries.append(msg)
            self._cond.notify_all()

    def _on_vibration(self, msg):
        if self.record_vibration:
            with self._cond:
                self.vibration.append(msg)

    def _on_commanded(self, msg):
        if self.record_vibration:
            with self._cond:
                self.commanded.append(msg)

    def _on_joint_state(self, msg):
        with self._cond:
            self.joint_state_times.append(time.monotonic())
            self.joint_state_stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            self._cond.notify_all()

    # ------------------------------------------------------------------ waiting
    def wait_for_system(self, timeout: float = 60.0, planner: bool = True, sim: bool = True) -> None:
        deadline = time.monotonic() + timeout
        if planner and not self.plan_client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"no planner service within {timeout:g} s")
        if sim:
            if not self.reset_client.wait_for_service(
                    timeout_sec=max(0.1, deadline - time.monotonic())):
                raise TimeoutError(f"no simulator within {timeout:g} s")
            if not self.follow_client.wait_for_server(
                    timeout_sec=max(0.1, deadline - time.monotonic())):
                raise TimeoutError(f"no follow_joint_trajectory action within {timeout:g} s")
            with self._cond:
                n = len(self.joint_state_times)
                if not self._cond.wait_for(lambda: len(self.joint_state_times) > n + 2,
                                           max(0.1, deadline - time.monotonic())):
                    raise TimeoutError("the simulator publishes no joint_states")

    def wait_for_joint_states(self, count: int, timeout: float) -> bool:
        """Block until ``count`` more joint_states have arrived; False after ``timeout`` s."""
        with self._cond:
            n = len(self.joint_state_times)
            return self._cond.wait_for(lambda: len(self.joint_state_times) >= n + count, timeout)

    @staticmethod
    def _wait(fut, timeout: float) -> bool:
        ev = threading.Event()
        fut.add_done_callback(lambda _f: ev.set())
        return ev.wait(timeout)

    def _call(self, client, request, timeout: float):
        return call_with_retries(client, request, self._wait, timeout, retries=0)

    def _log_retry(self, line: str) -> None:
        self.retried += 1
        self.node.get_logger().warning(line)

    def plan(self, request, timeout: float = 300.0, retries: Optional[int] = None):
        """The PlanTrajectory response.  Each attempt waits attempt_timeout_for(method,
        timeout); a request without a response is sent again up to ``retries`` times (default
        self.retries).  Raises TimeoutError when no attempt got a response."""
        return call_with_retries(self.plan_client, request, self._wait,
                                 attempt_timeout_for(request.method, timeout,
                                                     request.duration),
                                 self.retries if retries is None else int(retries),
                                 self._log_retry)

    def plan_result(self, request, timeout: float = 300.0,
                    retries: Optional[int] = None) -> PlanResult:
        """Plan as :meth:`plan` does and read the response back into the planner's
        PlanResult (:func:`~flexarm_planner.ros.conversions.response_to_result`: the outcome
        and the candidate from their fields).  Raises PlanningFailed when the planner did not
        plan, TimeoutError as :meth:`plan`."""
        resp = self.plan(request, timeout, retries)
        if not resp.success:
            raise PlanningFailed(resp)
        return response_to_result(resp)

    def reset(self, timeout: float = 10.0):
        return self._call(self.reset_client, Trigger.Request(), timeout)

    def follow(self, goal: FollowJointTrajectory.Goal, timeout: float = 10.0) -> Execution:
        """Send a follow_joint_trajectory goal; the accepted goal's :class:`Execution`.
        Raises GoalRejected if the simulator refuses it."""
        feedback: list = []
        ev = threading.Event()
        fut = self.follow_client.send_goal_async(goal, feedback_callback=lambda m: feedback.append(
            m.feedback))
        fut.add_done_callback(lambda _f: ev.set())
        if not ev.wait(timeout):
            raise TimeoutError(f"no goal response from follow_joint_trajectory within {timeout:g} s")
        handle = fut.result()
        if not handle.accepted:
            raise GoalRejected("the simulator rejected the follow_joint_trajectory goal "
                               "(its log gives the reason)")
        return Execution(handle, feedback)

    def wait_summary(self, after: int, timeout: float) -> MotionSummary:
        """The first motion summary with index >= ``after`` (len(self.summaries) before)."""
        with self._cond:
            if not self._cond.wait_for(lambda: len(self.summaries) > after, timeout):
                raise TimeoutError(f"no motion_summary within {timeout:g} s")
            return self.summaries[after]

    def execute_and_measure(self, request, settle_timeout: float = 30.0):
        """Reset the simulator, plan (without the planner's execute), execute the plan as a
        follow_joint_trajectory goal and wait for its result.
        Returns (response, summary, vibration messages recorded during the motion); the
        summary is the result's.  A lost planning response is retried (``self.retries``
        times: planning without execute is idempotent).  Raises RuntimeError if planning or
        execution fails."""
        self.reset()
        time.sleep(0.05)
        request.execute = False
        resp = self.plan(request)
        if not resp.success:
            raise RuntimeError(f"planning failed: {resp.message}")
        result, vib, _ = self._follow_recording(resp.trajectory,
                                                request.duration + settle_timeout)
        return resp, result.summary, vib

    def _follow_recording(self, trajectory_msg, timeout: float):
        """Execute a trajectory message as a goal, recording the vibration and commanded joint
        states meanwhile; (result, vibration messages, commanded joint states).  Raises
        RuntimeError if the execution fails."""
        with self._cond:
            self.vibration, self.commanded = [], []
        self.record_vibration = True
        try:
            result = self.follow(follow_goal(trajectory_msg)).result(timeout)
        finally:
            self.record_vibration = False
        if result.error_code != FollowJointTrajectory.Result.SUCCESSFUL:
            raise RuntimeError(f"execution failed ({result.error_code}): {result.error_string}")
        with self._cond:
            return result, list(self.vibration), list(self.commanded)

    def record_response(self, trajectory: Trajectory, settle_timeout: float = 30.0
                        ) -> tuple[Recording, "FollowJointTrajectory.Result"]:
        """Execute ``trajectory`` on the follow_joint_trajectory action and record what the
        arm's sensors give meanwhile: the commanded joint states and the vibration topic's
        deflection (a strain gauge per link), joined on their stamps (the arm's clock).

        Raises RuntimeError if the execution fails or too little was recorded."""
        result, vib, cmd = self._follow_recording(trajectory_to_msg(trajectory),
                                                  trajectory.duration + settle_timeout)
        return recording_from_messages(cmd, vib, list(trajectory.joint_names)), result

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self._thread.join(2.0)
