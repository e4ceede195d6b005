"""The simulator ROS 2 node: runs the coupled flexible-arm model in real time.

    flexarm sim                          # or: flexarm_sim_node

Node ``sim`` in namespace ``/flexarm`` (default).
Subscribes ``joint_trajectory`` (trajectory_msgs/JointTrajectory): like a
joint_trajectory_controller, a new trajectory replaces the running one at once (its
time_from_start counts from its arrival; a first point after 0 is reached from the current
commanded state, :func:`flexarm_sim.messages.with_start_state`, as the action does); joints
may come in any order but must be the arm's joints.
Action ``follow_joint_trajectory`` (flexarm_interfaces/FollowJointTrajectory, control_msgs'
semantics; :mod:`flexarm_sim.action`): goals checked at acceptance against the joint and motor
limits, feedback, tolerances, preemption, smooth stop on cancel; the topic stays for streams.

A bad trajectory is ignored with one error log and the running motion goes on: non-finite
values, time_from_start not strictly increasing or negative, missing, unknown or repeated
joint names, fewer than 2 points, more than ``max_trajectory_points`` points (counted in the
serialized message, before it is deserialized), and what
:func:`flexarm_sim.validation.validate_trajectory` refuses (the action's check too): a
duration over MAX_TRAJECTORY_DURATION, positions outside the joint limits or
speeds/accelerations over the bounds of :mod:`flexarm_planner.physics.bounds`, at the knots
and at the samples inside each segment (the reaching segment from the current state
included).
Publishes at ``publish_rate``: ``joint_states`` (actual link angles phi and rates),
``commanded_joint_states`` (theta, omega), both with ``effort`` the joint torques
K delta + C delta' the motors supply (:func:`flexarm_planner.physics.dynamics.joint_torques`),
``vibration`` (flexarm_interfaces/VibrationState),
``markers`` (visualization_msgs/MarkerArray: commanded and actual arm as LINE_STRIPs); the
``arm_file`` is the true arm (it may be damped and carry a payload the planner does not know),
``deflection_noise`` adds a strain gauge's noise to the published deflection and
``effort_noise`` a motor current's to the efforts; after
each motion plus ``settle_time``: ``motion_summary`` (flexarm_interfaces/MotionSummary) and a
log line.  Service ``reset`` (std_srvs/Trigger): the arm at rest at initial_positions.

Physics and metrics are the core's: :class:`flexarm_sim.simulator.CoupledSimulator` steps the
model; the summary is :meth:`flexarm_planner.physics.vibration.VibrationResponse.metrics` of the states
sampled every ``sample_period`` (1 ms) from the start of the motion to its end + settle_time.
"""
from __future__ import annotations

import gc
import struct
import sys
import time
from typing import Optional

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from flexarm_interfaces.msg import MotionSummary, VibrationState
from flexarm_planner.physics.arm import ArmParameterError
from flexarm_planner.physics.dynamics import (damping_coefficients, forward_kinematics,
                                              joint_torques)
from flexarm_planner.ros.params import declare_parameters, load_arm_parameter
from flexarm_planner.ros.conversions import trajectory_from_msg
from flexarm_planner.physics.trajectory import Trajectory
from flexarm_planner.physics.vibration import residual_energy
from flexarm_sim.action import FollowJointTrajectoryServer
from flexarm_sim.errors import SimulatorStartError, TrajectoryError
from flexarm_sim.execution import JUMP_TOLERANCE
from flexarm_sim.messages import PREPENDED_NOTE, with_start_state
from flexarm_sim.params import NODE_PARAMETERS, SIM
from flexarm_sim.simulator import CoupledSimulator, MotionRecorder, hold_trajectory
from flexarm_sim.validation import validate_trajectory

__all__ = ["SimulatorNode", "SimulatorStartError", "main",
           "serialized_point_count", "check_trajectory"]

NODE_NAME = SIM
NAMESPACE = "flexarm"


def serialized_point_count(data: bytes) -> Optional[int]:
    """The number of points of a CDR-serialized trajectory_msgs/JointTrajectory, read from
    its header without deserializing it (None if the bytes do not parse that far)."""
    try:
        little = data[1] == 1  # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
        fmt = "<I" if little else ">I"
        off = 4 + 8  # encapsulation header, header.stamp (sec, nanosec)

        def align(o):  # 4-byte alignment, relative to the payload after the encapsulation
            return 4 + ((o - 4 + 3) & ~3)

        (ln,) = struct.unpack_from(fmt, data, off)  # header.frame_id
        off = align(off + 4 + ln)
        (count,) = struct.unpack_from(fmt, data, off)  # joint_names
        off += 4
        for _ in range(count):
            (ln,) = struct.unpack_from(fmt, data, off)
            off = align(off + 4 + ln)
        (points,) = struct.unpack_from(fmt, data, off)
        return int(points)
    except (struct.error, IndexError):
        return None


def check_trajectory(traj: Trajectory, lower: np.ndarray, upper: np.ndarray) -> Optional[str]:
    """Why the simulator refuses ``traj``, or None: the message of
    :func:`flexarm_sim.validation.validate_trajectory` (the one check, of the topic and the
    action), as a string (kept for benchmarks/bench_sim_input.py)."""
    try:
        validate_trajectory(traj, lower, upper)
    except TrajectoryError as exc:
        return str(exc)
    return None


class SimulatorNode(Node):
    def __init__(self, node_name: str = NODE_NAME, namespace: str = NAMESPACE, **kwargs):
        super().__init__(node_name, namespace=namespace, **kwargs)
        # the action server declares the action.* ones (flexarm_sim.params.ACTION_PARAMETERS)
        declare_parameters(self, NODE_PARAMETERS)
        p = self.get_parameter
        try:
            names = self._optional("joint_names") or []
            self.arm = load_arm_parameter(p("arm_file").value, [str(x) for x in names])
        except ArmParameterError as exc:
            self.get_logger().error(f"cannot load the arm: {exc}")
            raise SimulatorStartError(f"cannot load the arm: {exc}") from None
        init = self._optional("initial_positions")
        init = np.zeros(self.arm.n) if not init else np.asarray(init, dtype=float)
        if init.shape != (self.arm.n,) or not np.all(np.isfinite(init)):
            msg = f"initial_positions: expected {self.arm.n} finite angles, got {list(init)}"
            self.get_logger().error(msg)
            raise SimulatorStartError(msg)
        self.dt = float(p("step").value)
        self.rate = float(p("publish_rate").value)
        self.settle_time = float(p("settle_time").value)
        self.sample_every = max(1, int(round(float(p("sample_period").value) / self.dt)))
        self.frame_id = p("frame_id").value
        self.max_points = int(p("max_trajectory_points").value)
        self.deflection_noise = float(p("deflection_noise").value)
        self.effort_noise = float(p("effort_noise").value)
        self._damping = damping_coefficients(self.arm)  # the efforts' C, once: not per publish
        self._noise = np.random.default_rng(int(p("noise_seed").value))
        self.names = list(self.arm.joint_names)
        self.sim = CoupledSimulator(self.arm, dt=self.dt, initial_positions=init)
        self.sim.step(1)  # load the compiled kernels now, not during the first motion
        self.sim = CoupledSimulator(self.arm, dt=self.dt, initial_positions=init)
        self.recorder: Optional[MotionRecorder] = None
        self.motions = 0

        self.pub_joint = self.create_publisher(JointState, "joint_states", 10)
        self.pub_cmd = self.create_publisher(JointState, "commanded_joint_states", 10)
        self.pub_vib = self.create_publisher(VibrationState, "vibration", 10)
        self.pub_markers = self.create_publisher(MarkerArray, "markers", 10)
        self.pub_summary = self.create_publisher(MotionSummary, "motion_summary", 10)
        # raw: the point count is read from the serialized message, so an oversized one is
        # refused without paying for its deserialization
        self.sub = self.create_subscription(JointTrajectory, "joint_trajectory",
                                            self._on_trajectory_raw, 10, raw=True)
        self.init_positions = init
        self.reset_service = self.create_service(Trigger, "reset", self._on_reset)
        self.last_vibration: Optional[VibrationState] = None
        self.action = FollowJointTrajectoryServer(self)
        self._t0_wall = time.monotonic()
        self._t0_stamp = self.get_clock().now().nanoseconds
        self._steps_done = 0
        self._last_behind_log = 0.0
        self.timer = self.create_timer(1.0 / self.rate, self._on_timer)
        self.get_logger().info(
            f"simulator ready: arm {self.arm.fingerprint()} ({self.arm.n} joints {self.names}), "
            f"step {self.dt:g} s ({1.0 / self.dt:.0f} Hz internal), publishing at {self.rate:g} Hz "
            f"on {self.resolve_topic_name('joint_states')}, trajectories on "
            f"{self.resolve_topic_name('joint_trajectory')} and action {self.action.name}")

    def _optional(self, name: str):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    # ------------------------------------------------------------------ trajectories
    def _on_trajectory_raw(self, data: bytes) -> None:
        """Never raises: a bad trajectory is ignored with one error log."""
        try:
            points = serialized_point_count(data)
            if points is not None and points > self.max_points:
                self.get_logger().error(
                    f"ignored trajectory: {points} points, more than max_trajectory_points "
                    f"({self.max_points}); send fewer knots (they are joined by quintics)")
                return
            enabled = gc.isenabled()
            gc.disable()  # the cyclic GC makes deserializing many points quadratic
            try:
                msg = deserialize_message(data, JointTrajectory)
            finally:
                if enabled:
                    gc.enable()
            if len(msg.points) > self.max_points:
                self.get_logger().error(
                    f"ignored trajectory: {len(msg.points)} points, more than "
                    f"max_trajectory_points ({self.max_points})")
                return
            self._on_trajectory(msg)
        except Exception as exc:  # noqa: BLE001 - the node keeps running its motion
            self.get_logger().error(f"ignored trajectory: {type(exc).__name__}: {exc}")

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        # a first point after 0 s (a single point among them) is reached from the current command
        sent = msg
        msg = with_start_state(msg, self.names, self.sim.commanded_state())
        try:
            traj = trajectory_from_msg(msg, self.names)
            validate_trajectory(traj, self.arm.lower, self.arm.upper)
        except ValueError as exc:  # TrajectoryError is one
            note = f" ({PREPENDED_NOTE})" if msg is not sent else ""
            self.get_logger().error(f"ignored trajectory: {exc}{note}")
            return
        theta_now = self.sim.commanded()[0]
        jump = np.max(np.abs(traj.knots[0, :, 0] - theta_now))
        if jump > JUMP_TOLERANCE:
            self.get_logger().warning(f"trajectory starts {jump:.3g} rad away from the current "
                                      "commanded position: the command jumps")
        self.execute_trajectory(traj, "a trajectory on the joint_trajectory topic")

    def execute_trajectory(self, traj: Trajectory, source: str) -> MotionRecorder:
        """Execute ``traj`` (the arm's joints, from the current command) now, replacing the
        running motion (whose summary says it was interrupted by ``source``); returns the
        recorder that measures it."""
        if self.recorder is not None:
            self._finish_motion(interrupted=source)
        self.sim.set_trajectory(traj)
        self.motions += 1
        self.recorder = MotionRecorder(self.sim, self.sample_every, traj.duration, self.settle_time)
        self.get_logger().info(f"executing trajectory {self.motions} ({source}): "
                               f"{len(traj.knot_times)} knots, {traj.duration:.3f} s")
        return self.recorder

    def interrupt_motion(self) -> Optional[MotionSummary]:
        """End the measured motion now (its summary is published and returned; None if
        nothing is being measured); the command keeps running until replaced."""
        if self.recorder is None:
            return None
        return self._finish_motion(interrupted="the follow_joint_trajectory action")

    def _on_reset(self, _request, response):
        """std_srvs/Trigger ``reset``: the arm at rest at initial_positions (no vibration),
        nothing commanded; a motion being measured is dropped without a summary.  (The coupled
        model is undamped: without a reset, a motion's residual vibration lasts forever.)
        A running follow_joint_trajectory goal is aborted."""
        self.action.on_reset()
        self.recorder = None
        p = self.init_positions
        self.sim.set_trajectory(hold_trajectory(p, self.names))
        self.sim.phi[:] = p
        self.sim.phi_rate[:] = 0.0
        response.success = True
        response.message = f"arm at rest at {p.tolist()}"
        self.get_logger().info(f"reset: {response.message}")
        return response

    # ------------------------------------------------------------------ stepping
    def _advance(self, steps: int) -> None:
        """Step the simulator, sampling the running motion every sample_every steps."""
        while steps > 0:
            rec = self.recorder
            if rec is None:
                self.sim.step(steps)
                return
            n = min(steps, rec.steps_to_sample)
            self.sim.step(n)
            steps -= n
            rec.steps_to_sample -= n
            if rec.steps_to_sample == 0:
                rec.record()
            if rec.done:
                self._finish_motion()

    def _on_timer(self) -> None:
        target = int((time.monotonic() - self._t0_wall) / self.dt)
        behind = target - self._steps_done
        max_chunk = int(0.5 / self.dt)
        if behind > max_chunk:  # more than 0.5 s behind: log, drop the backlog
            now = time.monotonic()
            if now - self._last_behind_log > 5.0:
                self.get_logger().warning(f"simulation fell {behind * self.dt:.2f} s behind the "
                                          "wall clock: skipping ahead (CPU overloaded?)")
                self._last_behind_log = now
            self._steps_done = target - max_chunk
            behind = max_chunk
        if behind > 0:
            self._advance(behind)
            self._steps_done += behind
        self._publish()
        self.action.tick()

    # ------------------------------------------------------------------ output
    def stamp(self) -> Time:
        """The stamp of the current simulation time."""
        return self._stamp()

    def _stamp(self) -> Time:
        ns = self._t0_stamp + int(round(self.sim.t * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _publish(self) -> None:
        s = self.sim
        stamp = self._stamp()
        th, om, _ = s.commanded()
        phi, phid = s.phi.copy(), s.phi_rate.copy()
        delta, delta_rate = phi - th, phid - om
        effort = joint_torques(self.arm, delta, delta_rate, self._damping)
        if self.effort_noise > 0.0:  # what the motors' currents would read
            effort = effort + self._noise.normal(0.0, self.effort_noise, effort.shape)
        effort = effort.tolist()
        js = JointState(name=self.names, position=phi.tolist(), velocity=phid.tolist(),
                        effort=effort)
        js.header.stamp = stamp
        self.pub_joint.publish(js)
        cj = JointState(name=self.names, position=th.tolist(), velocity=om.tolist(),
                        effort=effort)
        cj.header.stamp = stamp
        self.pub_cmd.publish(cj)
        pts_cmd = forward_kinematics(self.arm, th)[0]
        pts_act = forward_kinematics(self.arm, phi)[0]
        v = VibrationState()
        v.header.stamp = stamp
        v.header.frame_id = self.frame_id
        v.joint_names = self.names
        measured = delta
        if self.deflection_noise > 0.0:  # what a strain gauge at each link root would read
            measured = delta + self._noise.normal(0.0, self.deflection_noise, delta.shape)
        v.deflection = measured.tolist()
        v.deflection_rate = delta_rate.tolist()
        v.residual_energy = float(residual_energy(self.arm, th, delta, delta_rate))
        v.end_effector_commanded = Point(x=float(pts_cmd[-1, 0]), y=float(pts_cmd[-1, 1]))
        v.end_effector_actual = Point(x=float(pts_act[-1, 0]), y=float(pts_act[-1, 1]))
        v.end_effector_deflection = float(np.linalg.norm(pts_act[-1] - pts_cmd[-1]))
        self.pub_vib.publish(v)
        self.last_vibration = v
        self.pub_markers.publish(self._markers(stamp, pts_cmd, pts_act))

    def _markers(self, stamp, pts_cmd, pts_act) -> MarkerArray:
        out = MarkerArray()
        for i, (ns, pts, color) in enumerate((("commanded", pts_cmd, (0.2, 0.4, 1.0, 0.6)),
                                               ("actual", pts_act, (1.0, 0.3, 0.1, 1.0)))):
            m = Marker()
            m.header.stamp = stamp
            m.header.frame_id = self.frame_id
            m.ns = ns
            m.id = i
            m.type = Marker.LINE_STRIP
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = 0.04
            m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3])
            m.points = [Point(x=float(x), y=float(y)) for x, y in pts]
            out.markers.append(m)
        return out

    def _finish_motion(self, interrupted: Optional[str] = None) -> Optional[MotionSummary]:
        """Publish (and return) the summary of the measured motion; ``interrupted`` says what
        replaced it (None: it ran to its end).  The action learns of it either way."""
        rec, self.recorder = self.recorder, None
        if rec is None:
            return None
        if rec.rows < 2:
            self.action.on_motion_end(rec, None, interrupted)
            return None
        resp = rec.response()
        m = resp.metrics()
        s = MotionSummary()
        s.header.stamp = self._stamp()
        s.header.frame_id = self.frame_id
        s.duration = float(rec.duration)
        s.objective = float(m["J"])
        s.peak_end_effector_deflection = float(np.max(resp.end_effector_deflection))
        s.residual_amplitude = float(m["residual_amplitude"])
        s.residual_energy_final = float(resp.V[-1])
        self.pub_summary.publish(s)
        how = f"interrupted by {interrupted}" if interrupted else "finished"
        self.get_logger().info(
            f"motion {self.motions} {how}: measured J {s.objective:.6g}, peak end-effector "
            f"deflection {s.peak_end_effector_deflection:.4g} m, residual amplitude "
            f"{s.residual_amplitude:.4g} m after {resp.t[-1] - rec.duration:.2f} s settle, "
            f"final V {s.residual_energy_final:.4g} J")
        self.action.on_motion_end(rec, s, interrupted)
        return s


def main(args=None) -> int:
    rc = 0
    node = None
    try:
        rclpy.init(args=args)
        node = SimulatorNode()
        rclpy.spin(node)
    except SimulatorStartError as exc:
        print(f"flexarm sim: {exc}", flush=True)
        rc = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
