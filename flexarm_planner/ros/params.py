"""The planner node's ROS parameters, as one declarative table, and the helpers around them.

:data:`PARAMETERS` lists every parameter of the planner node (:mod:`flexarm_planner.ros.planner_node`):
name, type, default, description, range (or choices), read-only flag and the node that declares
it.  The simulator's table, of the same :class:`ParameterSpec` rows, is its own
(``flexarm_sim.params``: nothing here imports the simulator).  Both nodes declare theirs with
:func:`declare_parameters`; ``config/planner.yaml`` and ``config/sim.yaml`` ship a value of each
(but those whose :attr:`ParameterSpec.outside_config` says why not), tested by
test/ros/test_ros_params.py, which also checks that README.md / docs/*.md name each one.

Besides: :func:`load_arm_parameter` turns the arm parameters into the core's arm,
:func:`ros_arguments` command-line options into a ``--ros-args`` list.
"""
from __future__ import annotations

import argparse
import dataclasses
import enum
from typing import Any, Callable, Iterable, Optional, Union

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType as RosParameterType)
from rclpy.parameter import Parameter

from flexarm_planner.physics.arm import ArmParameterError, ArmParameters, default_arm, load_arm
from flexarm_planner.planning.calm import DEFAULT_RESIDUAL_TOLERANCE, RESIDUAL_MODELS, CalmSettings
from flexarm_planner.planning.settings import (BLENDED_STEPS, EXEMPLARS, LINEAR_STEP,
                                              REFINE_MODEL, REFINE_MODELS, REFINE_STEPS)
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.request import METHODS
from flexarm_planner.resources import default_arm_file
from flexarm_planner.ros.qos import SERVICE_DEPTH
from flexarm_planner.ros.request_log import REQUEST_LOG_MODES

__all__ = ["PLANNER", "ParameterKind", "ParameterSpec", "PARAMETERS", "ARM_FILE_ELSEWHERE",
           "EMPTY_ARRAY", "DEFAULT_ALLOWED_PLANNING_TIME", "parameters_of", "descriptor",
           "declare_parameters", "load_arm_parameter", "ros_arguments"]

#: the node name of the table (NODE_NAME of the planner node; the simulator's table,
#: flexarm_sim.params, is of the node SIM = "sim")
PLANNER = "planner"
#: default of the parameter default_allowed_planning_time, s: a default PSO of a 1 s motion
#: runs to its end, with room for a busy machine (its time: benchmarks/bench_planner.py;
#: docs/planning.md, "The time target")
DEFAULT_ALLOWED_PLANNING_TIME = 30.0


class ParameterKind(enum.Enum):
    """The ROS type of a parameter: value = (rcl_interfaces ParameterType, Python type of a value
    or of an array's items)."""
    STRING = (RosParameterType.PARAMETER_STRING, str)
    INTEGER = (RosParameterType.PARAMETER_INTEGER, int)
    DOUBLE = (RosParameterType.PARAMETER_DOUBLE, float)
    BOOL = (RosParameterType.PARAMETER_BOOL, bool)
    STRING_ARRAY = (RosParameterType.PARAMETER_STRING_ARRAY, str)
    DOUBLE_ARRAY = (RosParameterType.PARAMETER_DOUBLE_ARRAY, float)

    @property
    def ros_type(self) -> int:
        return self.value[0]

    @property
    def is_array(self) -> bool:
        return self in (ParameterKind.STRING_ARRAY, ParameterKind.DOUBLE_ARRAY)

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` (as a parameter file gives it) has this type: an int is no double
        (rclpy refuses ``100`` for a double parameter), a bool no integer and an integer no
        bool."""
        item = self.value[1]
        values = value if self.is_array else [value]
        if self.is_array and not isinstance(value, list):
            return False
        return all(isinstance(v, item) and (item is bool or not isinstance(v, bool))
                   for v in values)


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter of one node.

    Attributes:
        name: the parameter's name (``pso.particles``: a ``pso:`` section in a parameter file).
        node: the node that declares it: :data:`PLANNER`, or ``flexarm_sim.params.SIM``.
        kind: its type.
        default: its default value; a callable is called when the node declares it (a default
            that depends on where the package is installed); None: none, the parameter stays
            unset (an empty array, which ROS parameter files cannot write) until given.
        description: the descriptor's description (units in brackets).
        range: (from, to), inclusive, of a number; None = any.
        choices: the allowed strings of a string parameter; () = any.
        read_only: set at start only.
        outside_config: why the parameter is not in config/<node>.yaml; "" = it is.
    """
    name: str
    node: str
    kind: ParameterKind
    default: Union[None, str, int, float, Callable[[], Any]]
    description: str
    range: Optional[tuple[float, float]] = None
    choices: tuple[str, ...] = ()
    read_only: bool = True
    outside_config: str = ""

    def default_value(self) -> Any:
        """The default to declare (the callable's result for a computed one)."""
        return self.default() if callable(self.default) else self.default

    def check(self, value: Any) -> Optional[str]:
        """Why ``value`` is not a valid value of this parameter (type, range, choices), or None."""
        if not self.kind.accepts(value):
            return f"{self.name}: {value!r} is not a {self.kind.name.lower()}"
        if self.range is not None and not self.range[0] <= value <= self.range[1]:
            return f"{self.name}: {value!r} is outside [{self.range[0]:g}, {self.range[1]:g}]"
        if self.choices and value not in self.choices:
            return f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
        return None


_PSO = PsoSettings()  # the core's defaults
_CALM = CalmSettings()
_ARM_FILE_ELSEWHERE = ("its default is where the package is installed (config/arm.yaml of the "
                       "source tree or the share); the launch file and `flexarm up` pass it")
#: rcl reads ``[]`` in a parameter file as a value without a type, which leaves the parameter
#: unset just as leaving it out does: an unset array has nothing to ship
_EMPTY_ARRAY = "unset (empty) unless given; [] in a parameter file is the same as leaving it out"
#: the same two reasons, for the simulator's table (flexarm_sim.params)
ARM_FILE_ELSEWHERE = _ARM_FILE_ELSEWHERE
EMPTY_ARRAY = _EMPTY_ARRAY

PARAMETERS: tuple[ParameterSpec, ...] = (
    # ---------------------------------------------------------------- planner node
    ParameterSpec("arm_file", PLANNER, ParameterKind.STRING, default_arm_file,
                  "arm parameters YAML (config/arm.yaml layout); empty = built-in paper arm",
                  outside_config=_ARM_FILE_ELSEWHERE),
    ParameterSpec("joint_names", PLANNER, ParameterKind.STRING_ARRAY, None,
                  "joint names of the arm's joints in order; empty = those of arm_file",
                  outside_config=_EMPTY_ARRAY),
    ParameterSpec("model_file", PLANNER, ParameterKind.STRING, "",
                  "trained BPNN model (.npz); empty = the shipped models/default.npz "
                  "(bpnn disabled with a warning while it does not exist); 'none' = no model"),
    ParameterSpec("payload_model_file", PLANNER, ParameterKind.STRING, "",
                  "BPNN model (.npz) of the bpnn requests carrying a payload (payload > 0; those "
                  "of payload 0 keep model_file), one that declares a payload range above 0 kg; "
                  "empty = the shipped models/general_families_payload.npz beside the shipped "
                  "model (model_file empty; none, with a warning, while it does not exist or is "
                  "for another arm), none beside a model_file of one's own; 'none' = no "
                  "payload model (model_file plans every request)"),
    ParameterSpec("default_method", PLANNER, ParameterKind.STRING, "bpnn",
                  "method used when a request's method is empty: " + " | ".join(METHODS),
                  choices=METHODS),
    ParameterSpec("bpnn_exemplars", PLANNER, ParameterKind.INTEGER, EXEMPLARS,
                  "database exemplars (nearest training requests stored in the model) whose "
                  "corrections a bpnn plan also scores; 0 = the network alone", (0, 64)),
    ParameterSpec("bpnn_refine", PLANNER, ParameterKind.INTEGER, REFINE_STEPS,
                  "Gauss-Newton steps on the paper model's J refining a bpnn plan online, each "
                  "kept only if it lowers J (0 = none)", (0, 10)),
    ParameterSpec("bpnn_refine_model", PLANNER, ParameterKind.STRING, REFINE_MODEL,
                  "linearized (the default): after the paper steps, bpnn_blended_steps steps on "
                  "0.6 paper + 0.4 the coupled model linearised about the motion (far less "
                  "vibration on the coupled arm, for more plan time: docs/planning.md); paper: "
                  "the paper steps alone, checked by bpnn_coupled_guard", choices=REFINE_MODELS),
    ParameterSpec("bpnn_blended_steps", PLANNER, ParameterKind.INTEGER, BLENDED_STEPS,
                  "with bpnn_refine_model linearized: Gauss-Newton steps on the blended cost "
                  "after the paper steps, each kept only if it lowers that cost and is no worse "
                  "than QC under the paper model; the plan is the one of least cost that the "
                  "linearised model puts no worse than QC (0 = none)", (0, 10)),
    ParameterSpec("bpnn_linear_step", PLANNER, ParameterKind.DOUBLE, LINEAR_STEP,
                  "s, longest exact step of the linearised coupled model in the blended steps "
                  "(shorter: closer to the coupled model's J, slower)", (1e-3, 0.1)),
    ParameterSpec("bpnn_coupled_guard", PLANNER, ParameterKind.BOOL, True,
                  "with bpnn_refine_model paper: a bpnn plan that the coupled model linearised "
                  "about the motion predicts to ring more than its quintic is refined on the "
                  "blended cost instead (else its unrefined candidate or the quintic answers, "
                  "with a note); its cost per plan: docs/robustness.md"),
    ParameterSpec("bpnn_coupled_check", PLANNER, ParameterKind.BOOL, True,
                  "with bpnn_refine_model linearized: every refined bpnn plan and its quintic "
                  "are run on the coupled model itself (RK4 at 2 ms, again at 1 ms above 0.5 x "
                  "the quintic's J); one that rings more than the quintic is replaced by the last "
                  "refinement step before it that does not, else by the quintic, with a note (a "
                  "scaled-down correction of the selection's second round: by the quintic); "
                  "its cost per plan: docs/planning.md"),
    ParameterSpec("bpnn_rescue", PLANNER, ParameterKind.BOOL, True,
                  "with bpnn_refine_model linearized: a bpnn plan the network path left poor "
                  "(the quintic answered, the "
                  "refinement stalled at 0.35 x the quintic's J or above, or the coupled check "
                  "measured far more than the paper model) is searched again by a short PSO "
                  "seeded with it (12 x 5 and 20 polish iterations, typically 0.2-1 s), which "
                  "answers where it is better (outcome SEARCHED, with a note); docs/planning.md "
                  "'The rescue search'"),
    ParameterSpec("pso.particles", PLANNER, ParameterKind.INTEGER, _PSO.particles,
                  "PSO swarm size (paper: 99)", (1, 10000)),
    ParameterSpec("pso.iterations", PLANNER, ParameterKind.INTEGER, _PSO.iterations,
                  "PSO iterations (paper: 80)", (1, 100000)),
    ParameterSpec("pso.inertia", PLANNER, ParameterKind.DOUBLE, _PSO.inertia,
                  "PSO inertia weight w (eq. 55)", (0.0, 2.0)),
    ParameterSpec("pso.cognitive", PLANNER, ParameterKind.DOUBLE, _PSO.cognitive,
                  "PSO cognitive factor c1 (eq. 55)", (0.0, 5.0)),
    ParameterSpec("pso.social", PLANNER, ParameterKind.DOUBLE, _PSO.social,
                  "PSO social factor c2 (eq. 55)", (0.0, 5.0)),
    ParameterSpec("pso.polish_iterations", PLANNER, ParameterKind.INTEGER, _PSO.polish_iterations,
                  "L-BFGS-B polish iterations after the swarm (0 = plain PSO)", (0, 10000)),
    ParameterSpec("robustness.stiffness_uncertainty", PLANNER, ParameterKind.DOUBLE, 0.0,
                  "relative stiffness uncertainty a plan tolerates when its request's "
                  "stiffness_uncertainty is 0 (0.2: every spring anywhere in 0.8-1.2 x nominal; "
                  "the plan is never worse than QC at the arms sampled across it; 0 = none: "
                  "docs/uncertainty.md)", (0.0, 0.5)),
    ParameterSpec("robustness.payload_lower", PLANNER, ParameterKind.DOUBLE, 0.0,
                  "lower end of the payload interval [kg] a plan tolerates when its request's "
                  "payload_lower and payload_upper are both 0", (0.0, 1000.0)),
    ParameterSpec("robustness.payload_upper", PLANNER, ParameterKind.DOUBLE, 0.0,
                  "upper end of that payload interval [kg] (0 = none)", (0.0, 1000.0)),
    ParameterSpec("default_allowed_planning_time", PLANNER, ParameterKind.DOUBLE,
                  DEFAULT_ALLOWED_PLANNING_TIME,
                  "allowed planning time [s] of a request whose allowed_planning_time is 0: a "
                  "search stops at it and answers its best so far", (0.001, 3600.0)),
    ParameterSpec("calm.residual_tolerance", PLANNER, ParameterKind.DOUBLE,
                  DEFAULT_RESIDUAL_TOLERANCE,
                  "fastest calm move (request duration 0): residual end-effector amplitude [m] "
                  "after the stop allowed for a request whose residual_tolerance is 0",
                  (1e-6, 100.0)),
    ParameterSpec("calm.residual_model", PLANNER, ParameterKind.STRING, _CALM.model,
                  "model that predicts the fastest calm move's residual: paper (the paper's "
                  "decoupled model) | both (the larger of paper and coupled)",
                  choices=tuple(RESIDUAL_MODELS)),
    ParameterSpec("calm.window", PLANNER, ParameterKind.DOUBLE, _CALM.window,
                  "seconds after the stop over which the residual amplitude is taken",
                  (0.1, 60.0)),
    ParameterSpec("calm.growth", PLANNER, ParameterKind.DOUBLE, _CALM.growth,
                  "ratio of consecutive durations of the fastest calm move's scan", (1.001, 4.0)),
    ParameterSpec("calm.resolution", PLANNER, ParameterKind.DOUBLE, _CALM.resolution,
                  "the fastest calm move's bisection stops at a bracket this long [s]",
                  (1e-4, 1.0)),
    ParameterSpec("calm.max_duration", PLANNER, ParameterKind.DOUBLE, _CALM.max_duration,
                  "longest duration the fastest calm move tries [s]", (0.05, 60.0)),
    ParameterSpec("max_concurrent_pso", PLANNER, ParameterKind.INTEGER, 2,
                  "PSO searches run at once; more are refused as busy (quick requests stay "
                  "served)", (1, 64)),
    ParameterSpec("execute_timeout", PLANNER, ParameterKind.DOUBLE, 5.0,
                  "how long an execute request waits for the simulator's follow_joint_trajectory "
                  "action to be there and to accept the goal [s]", (0.1, 60.0)),
    ParameterSpec("service_depth", PLANNER, ParameterKind.INTEGER, SERVICE_DEPTH,
                  "history depth (KEEP_LAST) of the service's request reader and response "
                  "writer; the ROS default 10 loses responses when many clients call at once",
                  (1, 100000)),
    ParameterSpec("warm_up", PLANNER, ParameterKind.BOOL, True,
                  "plan once per method at start-up, so that no request pays for loading (or, in "
                  "a fresh copy of the sources, compiling) the kernels; false: serve at once, "
                  "the first request of each method pays it"),
    ParameterSpec("executor_threads", PLANNER, ParameterKind.INTEGER, 6,
                  "threads of the MultiThreadedExecutor (used by main())", (2, 64)),
    ParameterSpec("request_log", PLANNER, ParameterKind.STRING, REQUEST_LOG_MODES[0],
                  "notable: routine qc/bpnn answers at DEBUG, the rest (pso, fallbacks, warnings, "
                  "deadline cuts, executed plans) at INFO; all: every answer at INFO (each rclpy "
                  "log line costs the node's CPU: docs/robustness.md)", choices=REQUEST_LOG_MODES),
    ParameterSpec("log_summary_period", PLANNER, ParameterKind.DOUBLE, 10.0,
                  "every this many seconds one INFO line sums up the answers since the last one "
                  "(none when there were none) [s]; 0 = no summary", (0.0, 3600.0)),
)


def parameters_of(node: str, prefix: str = "", *, exclude_prefix: str = "") -> tuple[ParameterSpec, ...]:
    """The table's parameters of ``node`` (:data:`PLANNER`) in table order, those whose names
    start with ``prefix`` and (if given) not with ``exclude_prefix``.

    Raises ValueError for another node (the simulator's table is flexarm_sim.params)."""
    if node != PLANNER:
        raise ValueError(f"unknown node {node!r}; the table has {PLANNER!r} (the simulator's "
                         "parameters are flexarm_sim.params.PARAMETERS)")
    return tuple(s for s in PARAMETERS if s.node == node and s.name.startswith(prefix)
                 and not (exclude_prefix and s.name.startswith(exclude_prefix)))


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The rcl_interfaces ParameterDescriptor of ``spec``: type, description, read_only, the
    integer (step 1) or floating-point range, the choices as additional_constraints."""
    d = ParameterDescriptor(type=spec.kind.ros_type, description=spec.description,
                            read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = "one of " + ", ".join(spec.choices)
    if spec.range is not None:
        lo, hi = spec.range
        if spec.kind is ParameterKind.INTEGER:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif spec.kind is ParameterKind.DOUBLE:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
        else:
            raise ValueError(f"parameter {spec.name}: a range needs an integer or double type")
    return d


_UNSET = {ParameterKind.STRING_ARRAY: Parameter.Type.STRING_ARRAY,
          ParameterKind.DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY}


def declare_parameters(node: Any, specs: Iterable[ParameterSpec]) -> None:
    """Declare ``specs`` on the rclpy ``node`` with their defaults and descriptors (a parameter
    without a default is declared unset, of its type).  Raises what rclpy raises for an
    overriding value outside the range or of the wrong type."""
    for spec in specs:
        value = spec.default_value()
        if value is None:
            value = _UNSET[spec.kind]
        node.declare_parameter(spec.name, value, descriptor(spec))


def load_arm_parameter(path: str, joint_names: list[str] | None = None) -> ArmParameters:
    """The arm from ``path`` ("" = built-in default arm), optionally with renamed joints.

    Raises ArmParameterError for a bad file or a joint-name count that does not match."""
    arm = load_arm(path) if path else default_arm()
    if joint_names:
        if len(joint_names) != arm.n:
            raise ArmParameterError(f"joint_names parameter: expected {arm.n} names for this arm, "
                                    f"got {len(joint_names)} {list(joint_names)}")
        arm = dataclasses.replace(arm, joint_names=tuple(joint_names))
    return arm


def ros_arguments(args: argparse.Namespace, mapping: dict[str, str]) -> list[str]:
    """['--ros-args', <the user's --ros-args ...>, '-p', 'param:=value', ...]: the explicit CLI
    options come last, so they win over a --params-file given after --ros-args."""
    extra = list(getattr(args, "ros_args", None) or [])
    if extra and extra[0] == "--ros-args":
        extra = extra[1:]
    out = ["--ros-args"] + extra
    for opt, param in mapping.items():
        value = getattr(args, opt, None)
        if value is not None:
            out += ["-p", f"{param}:={value}"]
    return out
