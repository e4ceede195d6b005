"""``flexarm plan``: plan one motion, in process (``--local``) or via the planner service.

    flexarm plan --goal 1.0 0.5 -1.0 --duration 1 --method pso --json
    flexarm plan --local --goal 1.0 0.5 -1.0 --method qc
    flexarm plan --local --goal 1.0 0.5 -1.0 --method pso --duration 0 --residual-tolerance 0.1

``--duration 0`` asks for the fastest calm move: the shortest duration within the motor
limits whose predicted residual end-effector amplitude stays at or below
``--residual-tolerance`` m (0 or absent: the node's ``calm.residual_tolerance``; ``--local``:
0.2 m); the summary's first line and the JSON keys ``duration``, ``residual_amplitude`` and
``residual_tolerance`` give the chosen duration and residual (docs/planning.md).

``--json`` prints one JSON object, PlanResult.to_dict() (trajectory joint_names/points plus
objective, objective_qc, method, planning_time, warnings, candidate, fallback,
allowed_planning_time, deadline_reached, negligible_vibration, outcome (PlanOutcome's name) and
the candidate's fields candidate_source, candidate_head, candidate_exemplar, candidate_scale,
refinement_steps), the same keys both ways: via the service, the response's fields read back
into a PlanResult (``ros.conversions.response_to_result``).
``--allowed-planning-time S`` bounds the planning (a search answers its best so far at the
deadline); 0 or absent: the node's ``default_allowed_planning_time`` (service), no limit
(``--local``).  ``--payload KG`` plans for the arm carrying that mass at its tip besides the
arm file's payload (0 or absent: none); a bpnn request carrying one is planned by the payload
model (``--payload-model``, ``--local``: by default the shipped one beside the shipped model;
the node's ``payload_model_file``).  Exit status: one per outcome class (:data:`EXIT_STATUS`, printed by ``--help``);
the message is on stderr.

Via the service, a request without a response within ``--response-timeout`` (default 10 s for
qc/bpnn, 600 s for pso and for the fastest calm move) is sent again up to ``--retries`` times (default 2; planning is
idempotent), with one line on stderr per retry; no answer after the last attempt is
UNAVAILABLE (exit 8).  An ``--execute`` request is not retried unless ``--retries`` is given:
its plan may already be running on the simulator.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Optional

from flexarm_planner.errors import (ConfigurationError, ErrorCode, FlexarmError,
                                    PlanningRequestError, UnavailableError, error_code)

SERVICE = "/flexarm/plan_trajectory"

#: exit status of ``flexarm plan`` per outcome class (2 is argparse's usage error)
EXIT_STATUS = {
    ErrorCode.SUCCESS: 0,
    ErrorCode.INVALID_REQUEST: 3,
    ErrorCode.NO_MODEL: 4,
    ErrorCode.BUSY: 5,
    ErrorCode.INTERNAL_ERROR: 6,
    ErrorCode.CONFIGURATION_ERROR: 7,
    ErrorCode.UNAVAILABLE: 8,
    ErrorCode.EXECUTION_FAILED: 9,
}
USAGE_ERROR = 2

EXIT_HELP = """exit status:
  0  planned
  2  usage error
  3  invalid request (INVALID_REQUEST: method, joint count or names, states, duration)
  4  method bpnn but the planner has no model (NO_MODEL)
  5  planner busy with max_concurrent_pso searches (BUSY); retry later or use qc/bpnn
  6  internal planner error (INTERNAL_ERROR)
  7  --local: the arm or model file cannot be used (CONFIGURATION_ERROR)
  8  no planner serves the service, or no answer in time (UNAVAILABLE)
  9  --execute: planned, but no simulator action accepted the plan (EXECUTION_FAILED)"""


#: planner.REFINE_MODELS, spelled out: this module imports the planner only when it plans
#: (a fast --help); test/cli/test_cli_plan.py checks the two agree
REFINE_MODEL_CHOICES = ("paper", "linearized")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EXIT_HELP
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--goal", type=float, nargs="+", required=True, metavar="G",
                        help="goal joint angles [rad], one per joint (arm at rest there)")
    parser.add_argument("--start", type=float, nargs="+", metavar="S",
                        help="start joint angles [rad] (default: all zero), at rest")
    parser.add_argument("--duration", type=float, default=1.0, metavar="T",
                        help="motion duration [s] (default 1.0); 0 = the fastest calm move "
                             "(see --residual-tolerance)")
    parser.add_argument("--residual-tolerance", type=float, default=0.0, metavar="M",
                        help="with --duration 0: the largest residual end-effector amplitude "
                             "[m] after the stop (0 = the planner node's "
                             "calm.residual_tolerance; --local: 0.2)")
    parser.add_argument("--method", choices=("qc", "pso", "bpnn"),
                        help="planning method (default: the planner's default_method; "
                             "--local: bpnn if a model is available, else qc). The shipped "
                             "model's domain: every rest-to-rest motion with start and goal "
                             "inside the joint limits and a duration in [0.5, 2.5] s (its "
                             "quintic within the motor limits), answered by the network; "
                             "other requests (moving boundary states, "
                             "other durations) get a short PSO search with a warning")
    parser.add_argument("--seed", type=int, default=0, help="seed of pso (0 = default)")
    parser.add_argument("--stiffness-uncertainty", type=float, default=0.0, metavar="U",
                        help="relative stiffness uncertainty the plan must tolerate (0.2: every "
                             "spring anywhere in 0.8-1.2 x nominal; never worse than the quintic "
                             "at the arms sampled across it; 0 = the node's default, none "
                             "locally: docs/uncertainty.md)")
    parser.add_argument("--payload-band", type=float, nargs=2, default=(0.0, 0.0),
                        metavar=("LO", "HI"),
                        help="payload interval [kg] the plan must tolerate, besides the arm "
                             "file's payload; --payload must lie in it (0 0 = none)")
    parser.add_argument("--payload", type=float, default=0.0, metavar="KG",
                        help="mass carried at the tip for this motion [kg], besides the arm "
                             "file's payload (0 = none): plan, quintic and motor limits are "
                             "for the arm carrying it; bpnn plans it with the payload model "
                             "(--payload-model; without one, the model) and, outside that "
                             "model's payload range, falls back to a short PSO seeded by the "
                             "network, with a warning")
    parser.add_argument("--allowed-planning-time", type=float, default=0.0, metavar="S",
                        help="longest planning time [s]: a search stops at it and answers its "
                             "best so far (0 = the planner node's default_allowed_planning_time; "
                             "--local: no limit)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--local", action="store_true",
                        help="plan in this process with the core planner (no ROS)")
    parser.add_argument("--execute", action="store_true",
                        help="have the planner publish the plan to the simulator (service only)")
    parser.add_argument("--arm", metavar="FILE", help="--local: arm parameters YAML")
    parser.add_argument("--model", metavar="FILE",
                        help="--local: BPNN model file (default: the shipped model when it was "
                             "trained for --arm's arm; none: no model, bpnn refused)")
    parser.add_argument("--payload-model", metavar="FILE",
                        help="--local: BPNN model file of a bpnn request carrying a payload "
                             "(--payload above 0; payload 0 keeps --model), one that declares a "
                             "payload range above 0 kg (default: the shipped payload model "
                             "models/general_families_payload.npz when the shipped model is "
                             "used and it was trained for --arm's arm; none: no payload model, "
                             "--model plans the payload too); the node's payload_model_file")
    parser.add_argument("--config", metavar="YAML",
                        help="--local: the planner node's parameter file (config/planner.yaml "
                             "layout): plan with the settings (bpnn_*, pso.*), model_file and "
                             "payload_model_file a node started with it uses; the flags below "
                             "override it")
    parser.add_argument("--refine-model", choices=REFINE_MODEL_CHOICES, default=None,
                        help="--local: what a bpnn plan's refinement minimises: linearized (the "
                             "default: after the paper model's steps two on the blended cost "
                             "with the coupled model linearised about the motion, then the "
                             "coupled check; calmer on the coupled arm) or paper (its steps "
                             "alone, checked by the coupled guard; faster: docs/planning.md); the "
                             "node's parameter bpnn_refine_model")
    parser.add_argument("--no-coupled-guard", action="store_true",
                        help="--local, with --refine-model paper: without the coupled guard (a "
                             "bpnn plan predicted to ring more than its quintic on the coupled "
                             "arm is refined on the coupled model instead; the node's parameter "
                             "bpnn_coupled_guard)")
    parser.add_argument("--no-coupled-check", action="store_true",
                        help="--local, with --refine-model linearized: without the coupled "
                             "check (a refined bpnn plan that rings more than its quintic on "
                             "the coupled model, RK4 at 2 ms, is replaced by an earlier step or "
                             "the quintic; the node's parameter bpnn_coupled_check)")
    parser.add_argument("--no-rescue", action="store_true",
                        help="--local: without the rescue search (a bpnn plan the network path "
                             "left poor is searched again by a short PSO seeded with it; the "
                             "node's parameter bpnn_rescue)")
    parser.add_argument("--service", default=SERVICE, help=f"service name (default {SERVICE})")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="seconds to wait for the planner service (default 10)")
    parser.add_argument("--response-timeout", type=float, metavar="S",
                        help="seconds one attempt waits for the response (default 10; pso and "
                             "--duration 0: 600)")
    parser.add_argument("--retries", type=int, metavar="N",
                        help="times a request without a response is sent again (default 2; "
                             "0 with --execute)")


def _fail(msg: str, status: int) -> int:
    print(f"flexarm plan: {msg}", file=sys.stderr)
    return status


def _payload_model(args: argparse.Namespace, arm, configured: Optional[str], shipped: bool):
    """The payload model ``--local`` plans with (a file name, the shipped one or None):
    ``--payload-model``, else the ``payload_model_file`` of ``--config`` (``configured``),
    chosen as the node chooses (:func:`~flexarm_planner.resources.payload_model_choice`): an
    empty one is the shipped one beside the shipped model (``shipped``: it plans), none beside
    a model of one's own.  The shipped one is loaded only for a bpnn request carrying a payload
    (the only request it plans), and only where it was trained for ``arm``."""
    # imported here as in _plan_local: numpy loads only when planning in process
    from flexarm_planner.planning.bpnn import shipped_payload_model_for
    from flexarm_planner.resources import SHIPPED, default_payload_model_path, payload_model_choice

    name = args.payload_model if args.payload_model is not None else configured
    choice = payload_model_choice("" if shipped else "own", name)
    if choice != SHIPPED:  # none, or a file named
        return choice
    if args.payload <= 0.0 or args.method not in (None, "bpnn"):
        return None
    payload_model, why = shipped_payload_model_for(arm, default_payload_model_path())
    if payload_model is None:
        print(f"flexarm plan: {why}", file=sys.stderr)
    return payload_model


def _plan_local(args: argparse.Namespace) -> dict:
    # imported here, not at the top: numpy and the compiled kernels load only when planning
    # in process (``flexarm plan --help`` and the service path stay light)
    from flexarm_planner.physics import precompiled
    from flexarm_planner.physics.arm import default_arm, load_arm
    from flexarm_planner.planning.calm import (DEFAULT_RESIDUAL_TOLERANCE, calm_requested,
                                               fastest_calm_move)
    from flexarm_planner.planning.band import NO_BAND_FOR_CALM, RobustnessBand
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.planning.bpnn import shipped_model_for
    from flexarm_planner.resources import default_model_path
    from flexarm_planner.planning.settings import PlannerSettings, read_parameter_file

    arm = load_arm(args.arm) if args.arm else default_arm()
    # the node's parameters from --config, then the flags: one translation into settings
    values = read_parameter_file(args.config) if args.config else {}
    if args.refine_model is not None:
        values["bpnn_refine_model"] = args.refine_model
    if args.no_coupled_guard:
        values["bpnn_coupled_guard"] = False
    if args.no_coupled_check:
        values["bpnn_coupled_check"] = False
    if args.no_rescue:
        values["bpnn_rescue"] = False
    try:
        settings = PlannerSettings.from_parameters(values)
    except ValueError as exc:
        where = f" ({args.config} and the flags)" if args.config else ""
        raise ConfigurationError(f"invalid planner settings{where}: {exc}") from None
    model = args.model
    if model is None and values.get("model_file"):  # the file's ("" = the shipped one)
        model = values["model_file"]
    shipped = False  # whether the shipped model plans
    if model is not None and model.lower() == "none":
        model = None
    elif model is None and args.method in (None, "bpnn"):
        # the shipped model, only where it could be used: it is for one arm, and qc and pso
        # plan any arm without it
        model, why = shipped_model_for(arm, default_model_path())
        shipped = model is not None
        if model is None and args.method == "bpnn":
            print(f"flexarm plan: {why}", file=sys.stderr)
    planner = Planner(arm, model=model, settings=settings,
                      payload_model=_payload_model(args, arm, values.get("payload_model_file"),
                                                   shipped))
    method = args.method or ("bpnn" if planner.model is not None else "qc")
    if args.method is None and planner.model is None:
        print("flexarm plan: no model available, planning with qc", file=sys.stderr)
    start = args.start if args.start is not None else [0.0] * arm.n
    allowed = args.allowed_planning_time or None
    # What would load during the plan is loaded first, so that planning_time (and the
    # allowance) is planning: numba's kernels unless the ahead-of-time copies are in use
    # (physics/precompiled.py), and a search's own start-up (scipy's polish).
    kernels_loaded = precompiled.STATUS is precompiled.ExtensionStatus.LOADED
    band = RobustnessBand.of_request(args.stiffness_uncertainty, *args.payload_band,
                                     planner.settings.band)
    if calm_requested(args.duration, args.residual_tolerance):
        if band is not None:
            raise PlanningRequestError(NO_BAND_FOR_CALM)
        planner.warm_up([method])
        planner = planner.for_payload(args.payload)
        calm = fastest_calm_move(planner, start, args.goal, method,
                                 args.residual_tolerance or DEFAULT_RESIDUAL_TOLERANCE,
                                 seed=args.seed, allowed_planning_time=allowed)
        if not calm.met:
            raise PlanningRequestError(calm.message)
        d = calm.plan.to_dict()
        d.update(planning_time=calm.planning_time, deadline_reached=calm.deadline_reached,
                 duration=calm.duration, residual_amplitude=calm.residual,
                 residual_tolerance=calm.tolerance, message=calm.message)
        return d
    req = planner.request(start, args.goal, args.duration, method, seed=args.seed,
                          allowed_planning_time=allowed, payload=args.payload,
                          band=band)
    if planner.searches(req) or not kernels_loaded:
        planner.warm_up([method])
    result = planner.plan_request(req)
    d = result.to_dict()
    if result.note:
        d["message"] = result.note
    return d


class ServiceError(UnavailableError):
    """No planner serves the service, or none answered in time."""


def call_service(request, service: str = SERVICE, timeout: float = 10.0,
                 response_timeout: Optional[float] = None, retries: Optional[int] = None):
    """Call PlanTrajectory from a short-lived node; return the response.

    Waits ``timeout`` s for the service; each attempt waits ``response_timeout`` s (default
    attempt_timeout_for(method, 600, duration)); an unanswered request is sent again up to ``retries``
    times (default ros.client.DEFAULT_RETRIES), each retry reported on stderr.
    Raises ServiceError."""
    # rclpy is imported only on the service path: --local never loads ROS (tested)
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from flexarm_interfaces.srv import PlanTrajectory
    from flexarm_planner.ros.client import DEFAULT_RETRIES, attempt_timeout_for, call_with_retries
    from flexarm_planner.ros.qos import service_qos

    if retries is None:
        retries = DEFAULT_RETRIES
    if response_timeout is None:
        response_timeout = attempt_timeout_for(request.method, 600.0, request.duration)
    ctx = Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = rclpy.create_node(f"flexarm_plan_{os.getpid()}", context=ctx)
        cli = node.create_client(PlanTrajectory, service, qos_profile=service_qos())
        if not cli.wait_for_service(timeout_sec=timeout):
            raise ServiceError(f"no planner serves {service} (waited {timeout:g} s); start one "
                               "with `flexarm planner` or `flexarm up`, or plan with --local")
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def wait(fut, seconds):
            ex.spin_until_future_complete(fut, timeout_sec=seconds)
            return fut.done()

        try:
            return call_with_retries(cli, request, wait, response_timeout, retries,
                                     lambda line: print(f"flexarm plan: {line}", file=sys.stderr,
                                                        flush=True))
        except TimeoutError as exc:
            raise ServiceError(str(exc)) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _plan_service(args: argparse.Namespace) -> dict:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # ROS message packages: imported only on the service path (see call_service)
    from flexarm_interfaces.srv import PlanTrajectory
    from flexarm_planner.ros.conversions import response_to_result

    req = PlanTrajectory.Request()
    n = len(args.goal)
    req.start.positions = [float(x) for x in (args.start if args.start is not None else [0.0] * n)]
    req.goal.positions = [float(x) for x in args.goal]
    req.duration = float(args.duration)
    req.method = args.method or ""
    if not 0 <= args.seed < 2**32:
        raise PlanRefused(ErrorCode.INVALID_REQUEST, f"--seed must be in [0, 2^32), got {args.seed}")
    req.seed = int(args.seed)
    req.execute = bool(args.execute)
    req.allowed_planning_time = float(args.allowed_planning_time)
    req.residual_tolerance = float(args.residual_tolerance)
    req.payload = float(args.payload)
    req.stiffness_uncertainty = float(args.stiffness_uncertainty)
    req.payload_lower, req.payload_upper = (float(x) for x in args.payload_band)
    retries = args.retries if args.retries is not None else (0 if args.execute else None)
    if retries is not None and retries < 0:
        raise PlanRefused(ErrorCode.INVALID_REQUEST, f"--retries must be >= 0, got {retries}")
    resp = call_service(req, args.service, args.timeout, args.response_timeout, retries)
    if not resp.success:
        try:
            code = ErrorCode(resp.error_code)
        except ValueError:  # a code this client does not know (a newer planner)
            code = ErrorCode.INTERNAL_ERROR
        raise PlanRefused(code, resp.message)
    try:
        d = response_to_result(resp).to_dict()
    except ValueError as exc:  # a response this client cannot read (another or newer planner)
        raise PlanRefused(ErrorCode.INTERNAL_ERROR,
                          f"cannot read the planner's response: {exc}") from None
    if req.duration == 0.0:  # the fastest calm move: what it chose
        d.update(duration=float(resp.duration), residual_amplitude=float(resp.residual_amplitude),
                 residual_tolerance=float(resp.residual_tolerance))
    d["message"] = resp.message
    return d


class PlanRefused(FlexarmError):
    """The planner service answered success = false; ``code`` is its error_code."""

    def __init__(self, code: ErrorCode, message: str):
        super().__init__(message)
        self.code = code


def _print_summary(d: dict) -> None:
    # numpy-backed: imported when printing a plan, so `flexarm plan --help` stays light
    from flexarm_planner.physics.cost import format_suppression, suppression

    J, Jq = d["objective"], d["objective_qc"]
    supp = suppression(J, Jq)
    if "residual_amplitude" in d:
        print(f"fastest calm move: duration {d['duration']:.3f} s, predicted residual "
              f"end-effector amplitude {d['residual_amplitude']:.4g} m (tolerance "
              f"{d['residual_tolerance']:.4g} m)")
    pts = d["points"]
    how = ("; " + d["outcome"].lower().replace("_", " ")
           if d.get("outcome", "PLANNED") != "PLANNED" else "")
    kept = f" [{d['candidate']}{how}{', fallback' if d.get('fallback') else ''}]" if d.get(
        "candidate") else ""
    print(f"method {d['method']}{kept}: predicted J {J:.6g} (qc {Jq:.6g}, suppression "
          f"{format_suppression(supp)}), planned in {d['planning_time'] * 1e3:.1f} ms")
    print(f"{len(pts)} knots over {pts[-1]['time_from_start']:g} s, joints "
          f"{', '.join(d['joint_names'])}:")
    for p in pts:
        pos = " ".join(f"{x:+.4f}" for x in p["positions"])
        vel = " ".join(f"{x:+.4f}" for x in p["velocities"])
        print(f"  t={p['time_from_start']:.4f}  pos [{pos}]  vel [{vel}]")
    for w in d["warnings"]:
        print(f"warning: {w}")
    if d.get("message"):
        print(d["message"])


def run(args: argparse.Namespace) -> int:
    if args.local and args.execute:
        return _fail("--execute needs the planner service (drop --local)", USAGE_ERROR)
    t0 = time.perf_counter()
    try:
        d = _plan_local(args) if args.local else _plan_service(args)
    except FlexarmError as exc:  # request, model, arm file, service: each its own status
        return _fail(str(exc), EXIT_STATUS[error_code(exc)])
    if args.json:
        d.pop("message", None)
        print(json.dumps(d))
    else:
        _print_summary(d)
        print(f"(total {1e3 * (time.perf_counter() - t0):.0f} ms)", file=sys.stderr)
    return 0
