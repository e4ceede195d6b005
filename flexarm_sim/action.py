"""The simulator's ``follow_joint_trajectory`` action (flexarm_interfaces/FollowJointTrajectory,
the fields and semantics of control_msgs/FollowJointTrajectory): the ROS glue around
:mod:`flexarm_sim.execution`.

* Acceptance: a goal whose joints, stamp, tolerances or trajectory are not executable is
  rejected (the reason, with its error code, is logged); the trajectory must keep the joint
  limits and the arm's motor limits (velocity, acceleration, torque).
* Execution: the trajectory replaces whatever runs, at once; a goal that was running is aborted
  with INVALID_GOAL and "preempted by a new goal" (a trajectory on the ``joint_trajectory``
  topic or a ``reset`` preempts it likewise).  Feedback at the publish rate: desired
  (commanded theta), actual (link angle phi), error (= the deflection), the point index and
  the VibrationState.  The path tolerances are checked on every recorded sample
  (``sample_period``, 1 ms) until the trajectory's end; a violation aborts with
  PATH_TOLERANCE_VIOLATED naming the joint and stops the arm smoothly.
* End: the goal tolerances must hold at some sample in [T, T + goal_time_tolerance]
  (goal_time_tolerance is capped at settle_time, the span the simulator measures; 0 = at the
  end only), else GOAL_TOLERANCE_VIOLATED; the result comes with the motion summary, after
  ``settle_time``.
* Cancel: the arm stops smoothly (a quintic from the commanded state to rest, within the motor
  limits, :func:`flexarm_sim.execution.stop_trajectory`); the result (status CANCELED,
  SUCCESSFUL) carries the summary of the motion up to the stop.
"""
from __future__ import annotations

import enum
import dataclasses
from typing import Any, Optional

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

from flexarm_interfaces.action import FollowJointTrajectory
from flexarm_interfaces.msg import MotionSummary
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.ros.conversions import duration_from_msg, duration_to_msg, trajectory_from_msg
from flexarm_planner.ros.params import declare_parameters
from flexarm_sim.errors import ExecutionCode, GoalError
from flexarm_sim.execution import (ToleranceEntry, Tolerances, goal_miss, goal_reached,
                                   path_violation, resolve_tolerances, stop_trajectory,
                                   validate_goal_trajectory)
from flexarm_sim.messages import PREPENDED_NOTE, with_start_state
from flexarm_sim.params import ACTION_PARAMETERS
from flexarm_sim.simulator import MotionRecorder

__all__ = ["FollowJointTrajectoryServer", "GoalOutcome", "ACTION_NAME"]

ACTION_NAME = "follow_joint_trajectory"

#: A goal stamp this far ahead of the node's clock is a delayed start (not supported), s.
FUTURE_STAMP_SLACK = 0.05


class GoalOutcome(enum.Enum):
    """How a follow_joint_trajectory goal ends (the goal handle's terminal state); the log line
    and the result's error code come with it."""

    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELED = "canceled"


@dataclasses.dataclass
class _Goal:
    handle: object
    trajectory: Trajectory
    path: Tolerances
    goal: Tolerances
    goal_time: float
    future: Future
    recorder: Optional[MotionRecorder] = None  # the node's recorder of this goal's motion
    scanned: int = 0
    outcome: Optional[tuple[ExecutionCode, str]] = None  # decided at the end of the motion


class FollowJointTrajectoryServer:
    """The action server of one :class:`flexarm_sim.node.SimulatorNode` (which calls
    :meth:`tick` after each publish, :meth:`on_motion_end` when a motion's summary is made and
    :meth:`on_reset` on a reset)."""

    def __init__(self, node: Any):
        self.node = node
        declare_parameters(node, ACTION_PARAMETERS)
        p = node.get_parameter
        self.defaults = {k: float(p(f"action.{k}").value) for k in (
            "path_position_tolerance", "path_velocity_tolerance", "goal_position_tolerance",
            "goal_velocity_tolerance", "goal_time_tolerance")}
        self.stop_time = float(p("action.stop_time").value)
        self.active: Optional[_Goal] = None
        self.server = ActionServer(node, FollowJointTrajectory, ACTION_NAME,
                                   execute_callback=self._execute,
                                   goal_callback=self._on_goal,
                                   cancel_callback=self._on_cancel,
                                   callback_group=ReentrantCallbackGroup())

    @property
    def name(self) -> str:
        return self.node.resolve_topic_name(ACTION_NAME)

    # ------------------------------------------------------------------ acceptance
    def _prepare(self, request) -> tuple[Trajectory, Tolerances, Tolerances, float]:
        """Trajectory (from the current commanded state), path and goal tolerances and goal
        time tolerance of a goal; raises GoalError."""
        node = self.node
        names = list(node.names)
        msg = request.trajectory
        given = list(msg.joint_names)
        if sorted(given) != sorted(names):
            raise GoalError(ExecutionCode.INVALID_JOINTS,
                            f"trajectory joint_names {given} are not the arm's joints {names}")
        if not msg.points:
            raise GoalError(ExecutionCode.INVALID_GOAL, "the trajectory has no points")
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp_ns:
            now_ns = node.get_clock().now().nanoseconds
            end_ns = stamp_ns + int(duration_from_msg(msg.points[-1].time_from_start) * 1e9)
            if end_ns < now_ns:
                raise GoalError(ExecutionCode.OLD_HEADER_TIMESTAMP,
                                f"the trajectory ended {(now_ns - end_ns) * 1e-9:.3f} s ago "
                                "(header.stamp + last time_from_start is in the past)")
            if stamp_ns > now_ns + FUTURE_STAMP_SLACK * 1e9:
                raise GoalError(ExecutionCode.INVALID_GOAL,
                                f"header.stamp is {(stamp_ns - now_ns) * 1e-9:.3f} s in the "
                                "future: delayed starts are not supported (give 0: start now)")
        # a first point after 0 s is reached from the current commanded state
        sent = msg
        msg = with_start_state(msg, names, node.sim.commanded_state())
        note = f" ({PREPENDED_NOTE})" if msg is not sent else ""
        try:
            traj = trajectory_from_msg(msg, names)
        except ValueError as exc:
            raise GoalError(ExecutionCode.INVALID_GOAL, f"{exc}{note}") from None
        try:
            validate_goal_trajectory(node.arm, traj, node.sim.commanded()[0])
        except GoalError as exc:
            raise GoalError(exc.code, f"{exc}{note}") from None
        dflt = self.defaults
        path = resolve_tolerances(names, [_entry(t) for t in request.path_tolerance],
                                  dflt["path_position_tolerance"],
                                  dflt["path_velocity_tolerance"], "path_tolerance")
        goal = resolve_tolerances(names, [_entry(t) for t in request.goal_tolerance],
                                  dflt["goal_position_tolerance"],
                                  dflt["goal_velocity_tolerance"], "goal_tolerance")
        gtt = duration_from_msg(request.goal_time_tolerance)
        if gtt < 0:
            raise GoalError(ExecutionCode.INVALID_GOAL, f"goal_time_tolerance is negative: {gtt}")
        gtt = gtt if gtt > 0 else dflt["goal_time_tolerance"]
        return traj, path, goal, min(gtt, node.settle_time)

    def _on_goal(self, request) -> GoalResponse:
        try:
            traj, *_ = self._prepare(request)
        except GoalError as exc:
            self.node.get_logger().warning(f"rejected follow_joint_trajectory goal: "
                                           f"{exc.code.name}: {exc}")
            return GoalResponse.REJECT
        self.node.get_logger().info(f"accepted follow_joint_trajectory goal: "
                                    f"{len(traj.knot_times)} knots, {traj.duration:.3f} s")
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle) -> CancelResponse:
        return CancelResponse.ACCEPT

    # ------------------------------------------------------------------ execution
    async def _execute(self, goal_handle):
        try:
            traj, path, goal_tol, gtt = self._prepare(goal_handle.request)
        except GoalError as exc:  # the state changed since acceptance (another goal started)
            goal_handle.abort()
            return _result(exc.code, str(exc), None)
        if self.active is not None:
            self._stop(self.active, GoalOutcome.ABORTED, ExecutionCode.INVALID_GOAL,
                       "preempted by a new goal", smooth=False)
        goal = _Goal(goal_handle, traj, path, goal_tol, gtt, Future())
        self.active = goal
        goal.recorder = self.node.execute_trajectory(traj, "follow_joint_trajectory goal")
        await goal.future
        status, result = goal.future.result()
        if status is GoalOutcome.SUCCEEDED:
            goal_handle.succeed()
        elif status is GoalOutcome.CANCELED:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def _resolve(self, goal: _Goal, status: GoalOutcome, code: ExecutionCode, message: str,
                 summary: Optional[MotionSummary]) -> None:
        if self.active is goal:
            self.active = None
        if not goal.future.done():
            text = f"follow_joint_trajectory goal {status.value}: {code.name}: {message}"
            if code == ExecutionCode.SUCCESSFUL:  # rclpy: one severity per call site
                self.node.get_logger().info(text)
            else:
                self.node.get_logger().warning(text)
            goal.future.set_result((status, _result(code, message, summary)))

    def _stop(self, goal: _Goal, status: GoalOutcome, code: ExecutionCode, message: str,
              smooth: bool = True, summary: Optional[MotionSummary] = None) -> None:
        """End ``goal`` now: its motion's summary so far (or ``summary``, made already), then
        (``smooth``) a quintic stop."""
        self.active = None  # on_motion_end ignores the motion interrupted here
        if summary is None:
            summary = self.node.interrupt_motion()
        if smooth:
            stop = stop_trajectory(self.node.arm, self.node.sim.commanded_state(), self.stop_time)
            self.node.execute_trajectory(stop, "smooth stop")
            message += (f"; stopping smoothly in {stop.duration:.2f} s at "
                        f"{np.round(stop.knots[-1, :, 0], 4).tolist()} rad")
        self._resolve(goal, status, code, message, summary)

    def tick(self) -> None:
        """After each publish: cancel requests, the path and goal checks on the new samples,
        feedback."""
        goal = self.active
        if goal is None:
            return
        if goal.handle.is_cancel_requested:
            self._stop(goal, GoalOutcome.CANCELED, ExecutionCode.SUCCESSFUL, "canceled")
            return
        if self._scan(goal):
            return
        self._feedback(goal)

    def _scan(self, goal: _Goal, summary: Optional[MotionSummary] = None) -> bool:
        """Check the samples recorded since the last scan; True if the goal was ended
        (``summary``: the motion's, when it has ended already)."""
        rec = goal.recorder
        i0, i1 = goal.scanned, len(rec.t)
        if i1 <= i0:
            return False
        goal.scanned = i1
        t = np.asarray(rec.t[i0:i1])
        th, om = np.asarray(rec.theta[i0:i1]), np.asarray(rec.omega[i0:i1])
        phi, phid = np.asarray(rec.phi[i0:i1]), np.asarray(rec.phi_rate[i0:i1])
        T = goal.trajectory.duration
        during = t <= T + 1e-9
        if goal.path.checked and during.any():
            msg = path_violation(self.node.names, (phi - th)[during], (phid - om)[during],
                                 goal.path)
            if msg is not None:
                s = int(np.nonzero(during)[0][0])
                self._stop(goal, GoalOutcome.ABORTED, ExecutionCode.PATH_TOLERANCE_VIOLATED,
                           f"{msg} (within t = {t[s]:.3f}..{t[during][-1]:.3f} s)",
                           summary=summary)
                return True
        if goal.outcome is None:
            after = t >= T - 1e-9
            if after.any():
                final = goal.trajectory.knots[-1, :, 0]
                window = after & (t <= T + goal.goal_time + 1e-9)
                if not window.any():  # no sample fell in [T, T + goal_time]: the first after T
                    window = after & (t <= t[after][0])
                ok = goal_reached(phi[window], phid[window], final, goal.goal)
                if ok.any():
                    goal.outcome = (ExecutionCode.SUCCESSFUL, "trajectory executed; goal "
                                    f"tolerances met at t = {t[window][int(np.argmax(ok))]:.3f} s")
                elif (after & ~window).any() or goal.goal_time == 0.0:
                    s = int(np.nonzero(window)[0][-1]) if window.any() else int(np.nonzero(after)[0][0])
                    goal.outcome = (ExecutionCode.GOAL_TOLERANCE_VIOLATED,
                                    goal_miss(self.node.names, phi[s], phid[s], final, goal.goal)
                                    + f" at t = {t[s]:.3f} s (trajectory end {T:.3f} s + "
                                    f"goal_time_tolerance {goal.goal_time:.3f} s)")
        return False

    def _feedback(self, goal: _Goal) -> None:
        node = self.node
        th, om, al = node.sim.commanded()
        phi, phid = node.sim.phi.copy(), node.sim.phi_rate.copy()
        t = node.sim.t - node.sim.start_time
        fb = FollowJointTrajectory.Feedback()
        fb.header.stamp = node.stamp()
        fb.joint_names = list(node.names)
        tfs = duration_to_msg(max(0.0, t))
        fb.desired = JointTrajectoryPoint(positions=th.tolist(), velocities=om.tolist(),
                                          accelerations=al.tolist(), time_from_start=tfs)
        fb.actual = JointTrajectoryPoint(positions=phi.tolist(), velocities=phid.tolist(),
                                         time_from_start=tfs)
        fb.error = JointTrajectoryPoint(positions=(phi - th).tolist(),
                                        velocities=(phid - om).tolist(), time_from_start=tfs)
        kt = goal.trajectory.knot_times
        fb.index = int(min(np.searchsorted(kt, t, side="right"), len(kt) - 1))
        if node.last_vibration is not None:
            fb.vibration = node.last_vibration
        goal.handle.publish_feedback(fb)

    # ------------------------------------------------------------------ node hooks
    def on_motion_end(self, recorder: Any, summary: MotionSummary,
                      interrupted_by: Optional[str]) -> None:
        """The node made the summary of ``recorder``'s motion: at its natural end (None) or
        because something else replaced it (``interrupted_by`` says what)."""
        goal = self.active
        if goal is None or recorder is not goal.recorder:
            return
        if interrupted_by is not None:
            self._resolve(goal, GoalOutcome.ABORTED, ExecutionCode.INVALID_GOAL,
                          f"preempted by {interrupted_by}", summary)
            return
        if self._scan(goal, summary):
            return
        code, message = goal.outcome or (ExecutionCode.SUCCESSFUL, "trajectory executed")
        self._resolve(goal, GoalOutcome.SUCCEEDED if code == ExecutionCode.SUCCESSFUL
                      else GoalOutcome.ABORTED, code,
                      message, summary)

    def on_reset(self) -> None:
        if self.active is not None:
            self._resolve(self.active, GoalOutcome.ABORTED, ExecutionCode.INVALID_GOAL,
                          "preempted by a reset of the simulator", None)


def _entry(t) -> ToleranceEntry:
    return ToleranceEntry(t.name, float(t.position), float(t.velocity), float(t.acceleration))


def _result(code: ExecutionCode, message: str, summary: Optional[MotionSummary]):
    r = FollowJointTrajectory.Result()
    r.error_code = int(code)
    r.error_string = message
    if summary is not None:
        r.summary = summary
    return r
