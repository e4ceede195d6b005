"""The planner ROS 2 node: serves flexarm_interfaces/srv/PlanTrajectory.

    flexarm planner                     # or: flexarm_planner_node, ros2 run flexarm flexarm_planner_node

Node ``planner`` in namespace ``/flexarm`` (default); service ``plan_trajectory``
(-> ``/flexarm/plan_trajectory``); with ``execute`` the plan is sent as a goal to the
simulator's ``follow_joint_trajectory`` action (-> ``/flexarm/follow_joint_trajectory``); the
response comes once the goal is accepted (EXECUTION_FAILED if no server answers within
``execute_timeout`` or it rejects the goal), the goal's result is logged.

All planning is done by the pure core (:class:`flexarm_planner.planning.planner.Planner`); this module
only declares parameters (those of :data:`flexarm_planner.ros.params.PARAMETERS` for this node),
converts messages and schedules requests.

Concurrency: the service sits in a ReentrantCallbackGroup served by a MultiThreadedExecutor,
so a long ``pso`` request never blocks quick ``qc``/``bpnn`` requests from other clients. At
most ``max_concurrent_pso`` PSO searches run at once; a PSO request beyond that is refused at
once (success = false, error_code BUSY) so that executor threads stay free for quick requests.

Every answer carries an ``error_code`` (:class:`flexarm_planner.errors.ErrorCode`): SUCCESS,
INVALID_REQUEST, NO_MODEL, BUSY or INTERNAL_ERROR.

Fastest calm move: a request with duration 0 is answered by
:func:`flexarm_planner.planning.calm.fastest_calm_move` with the request's
``residual_tolerance`` (0 = the parameter ``calm.residual_tolerance``) and the ``calm.*``
settings; the response's ``duration``, ``residual_amplitude`` and ``residual_tolerance`` say
what was chosen.  No duration meeting the tolerance (or none before the allowed planning time
ran out) is INVALID_REQUEST with the smallest residual found in the message.

Bounded planning time: a request's ``allowed_planning_time`` (0 = the parameter
``default_allowed_planning_time``) bounds every method; the response reports
``planning_time``, the ``allowed_planning_time`` that applied and ``deadline_reached``.

QoS: the service uses :func:`flexarm_planner.ros.qos.service_qos` with depth ``service_depth``
(default 1000) instead of the default services profile (KEEP_LAST 10), which loses responses
when many clients call at once (see flexarm_planner/ros/qos.py and docs/robustness.md).
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Optional

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.action import ActionClient

from flexarm_interfaces.action import FollowJointTrajectory
from flexarm_interfaces.srv import PlanTrajectory

from flexarm_planner.errors import (BusyError, ExecutionError, ConfigurationError, ErrorCode, FlexarmError,
                                    PlanningRequestError, error_code)
from flexarm_planner.physics import precompiled
from flexarm_planner.physics.arm import ArmParameterError
from flexarm_planner.physics.cost import format_suppression
from flexarm_planner.planning.bpnn import (ModelFileError, shipped_model_for,
                                           shipped_payload_model_for)
from flexarm_planner.planning.calm import CalmSettings, calm_requested, fastest_calm_move
from flexarm_planner.planning.planner import PlanOutcome, Planner
from flexarm_planner.planning.request import METHODS
from flexarm_planner.planning.settings import SETTINGS_PARAMETERS, PlannerSettings
from flexarm_planner.resources import (SHIPPED, default_model_path, default_payload_model_path,
                                       payload_model_choice)
from flexarm_planner.ros.conversions import (calm_result_to_response, error_to_response,
                                             request_to_calm_args, request_to_plan_args,
                                             result_to_response, trajectory_to_msg)
from flexarm_planner.ros.params import PLANNER, declare_parameters, load_arm_parameter, parameters_of
from flexarm_planner.ros.qos import service_qos
from flexarm_planner.ros.request_log import FAILED, REFUSED, RequestLog, is_notable

__all__ = ["PlannerNode", "PlannerStartError", "main"]

NODE_NAME = "planner"
NAMESPACE = "flexarm"


#: Warm-up time (s) above which the node says the kernels were compiled, not loaded.
WARM_UP_NOTICE = 10.0


class PlannerStartError(ConfigurationError, RuntimeError):
    """The node cannot start (bad arm file, model for another arm, bad parameter)."""


class PlannerNode(Node):
    """Serves PlanTrajectory with the core Planner.  Raises PlannerStartError when the arm file
    or the model cannot be used (the message says why)."""

    def __init__(self, node_name: str = NODE_NAME, namespace: str = NAMESPACE, **kwargs):
        super().__init__(node_name, namespace=namespace, **kwargs)
        self._declare_parameters()
        p = self.get_parameter
        arm_file = p("arm_file").value
        try:
            self.arm = load_arm_parameter(arm_file, self._joint_names_parameter())
        except ArmParameterError as exc:
            self.get_logger().error(f"cannot load the arm: {exc}")
            raise PlannerStartError(f"cannot load the arm: {exc}") from None
        self.default_method = p("default_method").value
        try:
            settings = PlannerSettings.from_parameters(
                {name: p(name).value for name in SETTINGS_PARAMETERS})
        except ValueError as exc:
            self.get_logger().error(f"invalid planner settings: {exc}")
            raise PlannerStartError(f"invalid planner settings: {exc}") from None
        model_file = p("model_file").value
        model = None  # a file name, the shipped model (a BpnnModel) or None
        self.model_warning = ""
        if model_file == "":  # the shipped model, if it is for this arm
            model_file = str(default_model_path())
            try:
                model, self.model_warning = shipped_model_for(self.arm, model_file)
            except ModelFileError as exc:
                self.get_logger().error(f"cannot use model {model_file}: {exc}")
                raise PlannerStartError(f"cannot use model {model_file}: {exc}") from None
        elif model_file.lower() == "none":
            self.model_warning = "model_file is 'none': method 'bpnn' is disabled"
        else:
            model = model_file
        payload_model_file, payload_model, payload_warning = self._payload_model_parameter()
        try:
            self.planner = Planner(self.arm, model=model, settings=settings)
        except ModelFileError as exc:
            self.get_logger().error(f"cannot use model {model}: {exc}")
            raise PlannerStartError(f"cannot use model {model}: {exc}") from None
        try:  # (a planner of its own: the message names the file that cannot be used)
            if payload_model is not None:
                self.planner = Planner(self.arm, model=self.planner.model, settings=settings,
                                       payload_model=payload_model)
        except ModelFileError as exc:
            self.get_logger().error(f"cannot use payload model {payload_model_file}: {exc}")
            raise PlannerStartError(f"cannot use payload model {payload_model_file}: "
                                    f"{exc}") from None
        if payload_warning:
            self.get_logger().warning(payload_warning)
        if self.model_warning:
            self.get_logger().warning(self.model_warning)
            if self.default_method == "bpnn":
                self.get_logger().warning("default_method 'bpnn' has no model: requests with an "
                                          "empty method are planned with 'qc' instead")
                self.default_method = "qc"
        self.max_concurrent_pso = int(p("max_concurrent_pso").value)
        self.default_allowed_planning_time = float(p("default_allowed_planning_time").value)
        self.default_residual_tolerance = float(p("calm.residual_tolerance").value)
        try:
            self.calm = CalmSettings(model=p("calm.residual_model").value,
                                     window=p("calm.window").value,
                                     growth=p("calm.growth").value,
                                     resolution=p("calm.resolution").value,
                                     max_duration=p("calm.max_duration").value)
        except ValueError as exc:
            self.get_logger().error(f"bad calm.* parameter: {exc}")
            raise PlannerStartError(f"bad calm.* parameter: {exc}") from None
        self._pso_running = 0
        self._lock = threading.Lock()
        self.request_log = p("request_log").value
        self.requests = RequestLog()
        if p("warm_up").value:
            self._warm_up()

        self._group = ReentrantCallbackGroup()
        self.execute_timeout = float(p("execute_timeout").value)
        self.follow_client = ActionClient(self, FollowJointTrajectory, "follow_joint_trajectory",
                                          callback_group=self._group)
        self.service_depth = int(p("service_depth").value)
        self.service = self.create_service(PlanTrajectory, "plan_trajectory", self._on_plan,
                                           qos_profile=service_qos(self.service_depth),
                                           callback_group=self._group)
        payload_described = "none (payloads planned with the model)"
        if self.planner.payload_model is not None:
            lo, hi = self.planner.payload_model.payload_range
            payload_described = f"{payload_model_file} (payload range {lo:g}-{hi:g} kg)"
        self.get_logger().info(
            f"planner ready: service {self.resolve_service_name('plan_trajectory')}, arm {self.arm.fingerprint()} "
            f"({self.arm.n} joints {list(self.arm.joint_names)}), model "
            f"{model_file if model is not None else 'none'} "
            f"({self.planner.model.heads if self.planner.model else 0} network heads, "
            f"{self.planner.model.n_exemplars if self.planner.model else 0} exemplars, "
            f"{self.planner.exemplars} scored per bpnn plan, refinement "
            f"{self.planner.refine} steps on the paper model + {self.planner.blended_steps} "
            f"blended ({self.planner.refine_model}, linearised step "
            f"{1e3 * self.planner.linear_step:g} ms), coupled "
            f"guard {'on' if self.planner.coupled_guard else 'off'}, coupled check "
            f"{'on' if self.planner.coupled_check else 'off'}), payload model "
            f"{payload_described}, default "
            f"method "
            f"{self.default_method}, "
            f"pso {settings.pso.particles} particles x {settings.pso.iterations} iterations "
            f"(+{settings.pso.polish_iterations} polish), default allowed planning time "
            f"{self.default_allowed_planning_time:g} s, fastest calm move (duration 0): "
            f"residual tolerance {self.default_residual_tolerance:g} m "
            f"({self.calm.model} model{'s' if self.calm.model == 'both' else ''}), "
            f"service history depth {self.service_depth}")
        period = float(p("log_summary_period").value)
        if period > 0:
            self.create_timer(period, lambda: self._log_summary(period))

    def _log_summary(self, period: float) -> None:
        line = self.requests.summary(period)
        if line is not None:
            self.get_logger().info(line)

    def _log_answer(self, response, notable: bool) -> None:
        """A successful answer's line: INFO if notable or request_log is 'all', else DEBUG
        (an rclpy log line is costly: benchmarks/bench_logging.py, docs/robustness.md)."""
        if notable or self.request_log == "all":
            self.get_logger().info(response.message)
        else:
            self.get_logger().debug(response.message)

    def _payload_model_parameter(self) -> tuple[str, object, str]:
        """``payload_model_file`` read: (the file named, the payload model: a file name, the
        shipped model or None, a warning or "").  Empty means the shipped payload model beside
        the shipped model only (``model_file`` empty too): a model of one's own plans the
        payloads itself unless a payload model is named."""
        choice = payload_model_choice(self.get_parameter("model_file").value,
                                      self.get_parameter("payload_model_file").value)
        if choice is None:
            return "none", None, ""
        if choice != SHIPPED:
            return choice, choice, ""
        payload_model_file = str(default_payload_model_path())  # the shipped one, if for this arm
        try:
            shipped, warning = shipped_payload_model_for(self.arm, payload_model_file)
        except ModelFileError as exc:
            self.get_logger().error(f"cannot use payload model {payload_model_file}: {exc}")
            raise PlannerStartError(f"cannot use payload model {payload_model_file}: "
                                    f"{exc}") from None
        return payload_model_file, shipped, warning

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        declare_parameters(self, parameters_of(PLANNER))
        if self.get_parameter("default_method").value not in METHODS:
            msg = (f"default_method {self.get_parameter('default_method').value!r} is unknown; "
                   f"choose one of {', '.join(METHODS)}")
            self.get_logger().error(msg)
            raise PlannerStartError(msg)

    def _joint_names_parameter(self) -> list[str]:
        try:
            return [str(x) for x in (self.get_parameter("joint_names").value or [])]
        except ParameterUninitializedException:
            return []

    def _warm_up(self) -> None:
        """Compile/load the numba kernels before the first request (cache=True makes it quick),
        the PSO's too: the first search would otherwise spend its allowed time there."""
        t0 = time.perf_counter()
        try:
            self.planner.warm_up()
        except Exception as exc:  # noqa: BLE001 - warm-up is best effort
            self.get_logger().warning(f"warm-up plan failed: {exc}")
        took = time.perf_counter() - t0
        self.get_logger().info(f"warm-up {took:.2f} s; {precompiled.summary()}")
        if took > WARM_UP_NOTICE:  # a copy of the sources numba has not compiled yet
            self.get_logger().info(
                f"numba kernels compiled in {took:.0f} s: the first start of this install "
                "(`make venv` compiles them for the source tree; a colcon install compiles its "
                "copy here, once); later starts load them from the cache, far faster")

    # ------------------------------------------------------------------ service
    def _on_plan(self, request, response):
        """Never raises: every answer carries an error_code; a refusal or failure is
        success = false with a message (logged once)."""
        try:
            return self._plan(request, response)
        except FlexarmError as exc:
            self.requests.add(REFUSED)
            return self._refuse(response, exc)
        except Exception as exc:  # noqa: BLE001 - the node keeps serving
            self.requests.add(FAILED)
            error_to_response(ErrorCode.INTERNAL_ERROR,
                              f"internal planner error: {type(exc).__name__}: {exc}", response)
            self.get_logger().error(response.message)
            return response

    def _acquire_pso(self, method: str) -> bool:
        """Count a PSO search (raise BusyError beyond max_concurrent_pso); True if counted."""
        if method != "pso":
            return False
        with self._lock:
            if self._pso_running >= self.max_concurrent_pso:
                raise BusyError(f"busy: {self._pso_running} PSO searches are already running "
                                "(max_concurrent_pso); retry later or use bpnn/qc")
            self._pso_running += 1
        return True

    def _release_pso(self, counted: bool) -> None:
        if counted:
            with self._lock:
                self._pso_running -= 1

    def _plan(self, request, response):
        if calm_requested(request.duration, request.residual_tolerance):
            return self._plan_calm(request, response)
        req = self.planner.request(**request_to_plan_args(request, self.default_method,
                                                          self.default_allowed_planning_time,
                                                          self.planner.settings.band))
        counted = self._acquire_pso(req.method)
        try:
            result = self.planner.plan_request(req)
        finally:
            self._release_pso(counted)
        kept = f"{result.candidate}, fallback" if result.fallback else str(result.candidate)
        if result.outcome is PlanOutcome.NEGLIGIBLE_VIBRATION:  # (the message from the data)
            msg = (f"{result.method} request answered in {result.planning_time * 1e3:.1f} ms: "
                   f"{result.note}")
        else:
            msg = (f"planned with {result.method} ({kept}) in "
                   f"{result.planning_time * 1e3:.1f} ms: predicted "
                   f"J {result.objective:.6g} (qc {result.objective_qc:.6g}, suppression "
                   f"{format_suppression(result.suppression)})")
            if result.deadline_reached:
                msg += (f"; the allowed planning time of {result.allowed_planning_time:g} s cut "
                        "the search (see warnings)")
            if result.note:
                msg += f"; {result.note}"
        result_to_response(result, response, msg)
        if request.execute:
            response.message += "; " + self._execute(result.trajectory, response.message)
        self.requests.add(req.method, result.planning_time)
        self._log_answer(response, is_notable(req.method, result.fallback, result.warnings,
                                              result.deadline_reached, request.execute))
        return response

    def _plan_calm(self, request, response):
        """The fastest calm move (request duration 0); refuses (INVALID_REQUEST) when no
        duration met the tolerance."""
        args = request_to_calm_args(request, self.default_method,
                                    self.default_allowed_planning_time,
                                    self.default_residual_tolerance)
        planner = self.planner.for_payload(args.pop("payload"))
        counted = self._acquire_pso(args["method"])
        try:
            result = fastest_calm_move(planner, settings=self.calm, **args)
        finally:
            self._release_pso(counted)
        if not result.met:
            raise PlanningRequestError(result.message)
        plan = result.plan
        kept = f"{plan.candidate}, fallback" if plan.fallback else str(plan.candidate)
        msg = (f"{result.message}; planned with {plan.method} ({kept}): predicted J "
               f"{plan.objective:.6g} (qc {plan.objective_qc:.6g})")
        calm_result_to_response(result, response, msg)
        if request.execute:
            response.message += "; " + self._execute(plan.trajectory, response.message)
        self.requests.add("calm " + args["method"], result.planning_time)
        self._log_answer(response, notable=True)  # a search over durations: rare and slow
        return response

    def _execute(self, trajectory, planned: str) -> str:
        """Send ``trajectory`` to the simulator's follow_joint_trajectory action and wait for
        its acceptance; the goal's result is logged when it comes.  Raises ExecutionError."""
        name = self.resolve_topic_name("follow_joint_trajectory")
        if not self.follow_client.wait_for_server(timeout_sec=self.execute_timeout):
            raise ExecutionError(f"{planned}; not executed: no simulator serves {name} "
                                 f"(waited {self.execute_timeout:g} s)")
        goal = FollowJointTrajectory.Goal()
        goal.trajectory = trajectory_to_msg(trajectory)  # zero stamp: start now
        done = threading.Event()
        future = self.follow_client.send_goal_async(goal)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(self.execute_timeout):
            raise ExecutionError(f"{planned}; not executed: {name} did not answer the goal "
                                 f"within {self.execute_timeout:g} s")
        handle = future.result()
        if not handle.accepted:
            raise ExecutionError(f"{planned}; not executed: the simulator rejected the goal "
                                 f"on {name} (its log says why: the simulator's arm, joint "
                                 "or motor limits may differ from the planner's)")
        handle.get_result_async().add_done_callback(self._log_execution)
        return f"executing on {name} (goal accepted)"

    def _log_execution(self, future) -> None:
        r = future.result().result
        code = FollowJointTrajectory.Result
        names = {getattr(code, k): k for k in (
            "SUCCESSFUL", "INVALID_GOAL", "INVALID_JOINTS", "OLD_HEADER_TIMESTAMP",
            "PATH_TOLERANCE_VIOLATED", "GOAL_TOLERANCE_VIOLATED")}
        text = (f"execution finished: {names.get(r.error_code, r.error_code)} "
                f"{r.error_string}; measured J {r.summary.objective:.6g}")
        if r.error_code == code.SUCCESSFUL:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _refuse(self, response, exc: FlexarmError):
        error_to_response(error_code(exc), str(exc), response)
        self.get_logger().warning(f"refused request: {response.message}")
        return response


def main(args=None) -> int:
    """Entry point of ``flexarm_planner_node`` and ``flexarm planner``."""
    rc = 0
    node = None
    try:
        rclpy.init(args=args)
        node = PlannerNode()
        executor = MultiThreadedExecutor(num_threads=int(node.get_parameter("executor_threads").value))
        executor.add_node(node)
        executor.spin()
    except PlannerStartError as exc:
        print(f"flexarm planner: {exc}", flush=True)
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
