"""A client of the running flexarm system (planner + simulator), used by the demo, the tests and
the benchmark: plan, execute, reset the simulator, wait for motion summaries, record vibration.

The client node spins in a background thread with its own rclpy Context.
"""
from __future__ import annotations

import threading
import time
from typing import Optional

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from flexarm_interfaces.msg import MotionSummary, VibrationState
from flexarm_interfaces.srv import PlanTrajectory
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

__all__ = ["SystemClient", "plan_request"]


def plan_request(goal, start=None, duration=1.0, method="", seed=0, execute=False,
                 joint_names=None, allowed_planning_time=0.0) -> PlanTrajectory.Request:
    """A PlanTrajectory request from rest at ``start`` (default zeros) to rest at ``goal``;
    ``allowed_planning_time`` s, 0 = the node's default."""
    req = PlanTrajectory.Request()
    req.goal.positions = [float(x) for x in goal]
    req.start.positions = [float(x) for x in (start if start is not None else [0.0] * len(goal))]
    req.duration = float(duration)
    req.method = method
    req.seed = int(seed)
    req.execute = bool(execute)
    req.allowed_planning_time = float(allowed_planning_time)
    if joint_names:
        req.joint_names = list(joint_names)
    return req


class SystemClient:
    def __init__(self, namespace: str = "/flexarm", name: str = "flexarm_client"):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        ns = namespace.rstrip("/")
        self.plan_client = self.node.create_client(PlanTrajectory, f"{ns}/plan_trajectory")
        self.reset_client = self.node.create_client(Trigger, f"{ns}/reset")
        self._cond = threading.Condition()
        self.summaries: list[MotionSummary] = []
        self.vibration: list[VibrationState] = []
        self.joint_state_times: list[float] = []
        self.record_vibration = False
        self.node.create_subscription(MotionSummary, f"{ns}/motion_summary", self._on_summary, 10)
        self.node.create_subscription(VibrationState, f"{ns}/vibration", self._on_vibration, 100)
        self.node.create_subscription(JointState, f"{ns}/joint_states", self._on_joint_state, 100)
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

    def _on_joint_state(self, msg):
        with self._cond:
            self.joint_state_times.append(time.monotonic())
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
            with self._cond:
                n = len(self.joint_state_times)
                if not self._cond.wait_for(lambda: len(self.joint_state_times) > n + 2,
                                           max(0.1, deadline - time.monotonic())):
                    raise TimeoutError("the simulator publishes no joint_states")

    def _call(self, client, request, timeout: float):
        ev = threading.Event()
        fut = client.call_async(request)
        fut.add_done_callback(lambda _f: ev.set())
        if not ev.wait(timeout):
            client.remove_pending_request(fut)
            raise TimeoutError(f"no response from {client.srv_name} within {timeout:g} s")
        return fut.result()

    def plan(self, request, timeout: float = 300.0):
        return self._call(self.plan_client, request, timeout)

    def reset(self, timeout: float = 10.0):
        return self._call(self.reset_client, Trigger.Request(), timeout)

    def wait_summary(self, after: int, timeout: float) -> MotionSummary:
        """The first motion summary with index >= ``after`` (len(self.summaries) before)."""
        with self._cond:
            if not self._cond.wait_for(lambda: len(self.summaries) > after, timeout):
                raise TimeoutError(f"no motion_summary within {timeout:g} s")
            return self.summaries[after]

    def execute_and_measure(self, request, settle_timeout: float = 30.0):
        """Reset the simulator, plan with execute=True, wait for the motion's summary.
        Returns (response, summary, vibration messages recorded during the motion)."""
        self.reset()
        time.sleep(0.05)
        with self._cond:
            n = len(self.summaries)
            self.vibration = []
        request.execute = True
        self.record_vibration = True
        resp = self.plan(request)
        with self._cond:  # the motion starts when the plan is published, just before this reply
            self.vibration = self.vibration[-1:]
        if not resp.success:
            self.record_vibration = False
            raise RuntimeError(f"planning failed: {resp.message}")
        summary = self.wait_summary(n, request.duration + settle_timeout)
        self.record_vibration = False
        with self._cond:
            vib = list(self.vibration)
        return resp, summary, vib

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self._thread.join(2.0)
