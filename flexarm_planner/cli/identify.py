"""``flexarm identify``: measure the arm's springs from its response to an excitation motion.

    flexarm identify --arm nominal.yaml --out identified.yaml [--plot identify.png]

Runs the excitation motion (:mod:`flexarm_planner.identification.excitation`) on the arm
through its follow_joint_trajectory action (the simulator's, or a real arm's controller with
the same interface), records the commanded joint states (with the joint torques of their
``effort``, where the arm reports them) and each link's deflection from the ``vibration`` topic
(a strain gauge at each link root), fits each spring's stiffness and damping ratio and, from the
joint torques, the tip payload (:mod:`flexarm_planner.identification.fit`) and writes the
identified arm file with the fitted values and their standard errors.  ``--recording FILE`` fits a recording saved
earlier (``--save-recording``) without ROS.
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

EPILOG = """exit status:
  0  identified, the arm file written
  7  the nominal arm file or the recording file cannot be used
  8  no arm (follow_joint_trajectory action, vibration topic) reachable
  9  the excitation could not be executed
  10 the recording cannot determine the parameters (the message says what is missing)
  2  usage
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("--arm", required=True, metavar="FILE",
                        help="the nominal arm file: geometry, masses and limits are taken from "
                             "it, the springs are fitted")
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="the identified arm file to write (springs as stiffness, with "
                             "stiffness_std and damping_ratios)")
    parser.add_argument("--plot", metavar="PNG", help="measured against modelled deflection")
    parser.add_argument("--recording", metavar="NPZ",
                        help="fit this saved recording instead of running the excitation")
    parser.add_argument("--save-recording", metavar="NPZ", help="keep the recording")
    parser.add_argument("--no-damping", action="store_true",
                        help="fit the stiffness only (no damping ratios)")
    parser.add_argument("--payload", choices=("auto", "fit", "keep"), default="auto",
                        help="the tip payload: fit it from the joint torques (fit: a recording "
                             "without them is refused), keep the arm file's (keep), or fit "
                             "it when the recording has joint torques (auto, the default)")
    parser.add_argument("--amplitude", type=float, default=None,
                        help="joint travel of each excitation move [rad] (default: "
                             "ExcitationSettings' amplitude, lowered until the deflections are "
                             "small)")
    parser.add_argument("--namespace", default="/flexarm", help="the arm's namespace")
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="seconds to wait for the arm to be reachable")


def _fail(msg: str, status: int) -> int:
    print(f"flexarm identify: {msg}", file=sys.stderr)
    return status


def _record(args, nominal, settings):
    # ROS only here: a saved recording is fitted without it
    from flexarm_planner.identification.excitation import excitation_trajectory
    from flexarm_planner.ros.client import SystemClient
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    client = SystemClient(args.namespace, name="flexarm_identify")
    try:
        try:
            client.wait_for_system(args.timeout, planner=False, sim=True)
        except TimeoutError as exc:
            raise _Unreachable(str(exc)) from None
        client.reset()
        start = _current_position(client, nominal)
        traj = excitation_trajectory(nominal, start, settings)
        print(f"excitation: {traj.duration:.1f} s of arm time, {traj.knot_times.size // 2} "
              f"moves each followed by a hold, from {[round(x, 3) for x in start]} rad",
              flush=True)
        try:
            rec, _ = client.record_response(traj, settle_timeout=30.0)
        except (RuntimeError, TimeoutError) as exc:
            raise _ExecutionFailed(str(exc)) from None
        return rec, traj
    finally:
        client.close()


class _Unreachable(Exception):
    pass


class _ExecutionFailed(Exception):
    pass


def _current_position(client, arm):
    import numpy as np
    client.record_vibration = True
    deadline = time.monotonic() + 5.0
    while not client.commanded and time.monotonic() < deadline:
        time.sleep(0.02)
    client.record_vibration = False
    if not client.commanded:
        raise _Unreachable("no commanded_joint_states from the arm")
    msg = client.commanded[-1]
    names = list(msg.name)
    return np.array([msg.position[names.index(j)] for j in arm.joint_names])


def _excitation_offset(traj, rec) -> float:
    """The excitation's time at the recording's first sample, s (the arm's clock starts
    elsewhere), from the commanded joint angles, to 1 ms."""
    import numpy as np
    grid = np.arange(-2.0, 2.0, 1e-3)
    cost = [np.sum((traj.at_time(rec.t + o)[0] - rec.theta) ** 2) for o in grid]
    return float(grid[int(np.argmin(cost))])


def _aligned_model(arm, traj, rec, offset):
    """The model ``arm``'s deflection along the excitation at the recording's samples."""
    import numpy as np
    from flexarm_planner.physics.coupled import simulate
    resp = simulate(arm, traj, dt=1e-4, t_after=max(0.0, rec.t[-1] + offset - traj.duration))
    model = np.stack([np.interp(rec.t + offset, resp.t, resp.delta[:, i])
                      for i in range(arm.n)], axis=1)
    return model


def _plot(path, rec, model, arm, nominal_model):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(arm.n, 1, figsize=(10, 2.2 * arm.n), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(rec.t, 1e3 * rec.deflection[:, i], lw=0.6, color="0.4", label="measured")
        ax.plot(rec.t, 1e3 * nominal_model[:, i], lw=0.6, color="tab:red", alpha=0.6,
                label="nominal model")
        ax.plot(rec.t, 1e3 * model[:, i], lw=0.8, color="tab:blue", ls="--",
                label="identified model")
        ax.set_ylabel(f"{arm.joint_names[i]}\ndeflection [mrad]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("flexarm identify: measured against modelled link deflection")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write(path, result, nominal_path, rec, output_residual):
    import yaml
    d = result.arm.to_dict()
    d["stiffness"] = d.pop("stiffness_override")
    d["stiffness_std"] = [float(f"{v:.6g}") for v in result.stiffness_std]
    if result.payload_std is not None:
        d["payload"] = float(f"{result.arm.payload:.6g}")
        d["payload_std"] = float(f"{result.payload_std:.3g}")
    d["identification"] = {
        "nominal_arm": str(nominal_path),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "samples": int(rec.t.size), "duration": round(rec.duration, 3),
        "sample_rate": round(rec.sample_rate, 1), "windows": result.windows,
        "equation_residual": float(f"{result.residual:.4g}"),
        "output_residual": float(f"{output_residual:.4g}"),
    }
    if result.damping_ratio_std is not None:
        d["identification"]["damping_ratio_std"] = [float(f"{v:.3g}")
                                                    for v in result.damping_ratio_std]
    Path(path).write_text("# written by flexarm identify (docs/your_arm.md)\n" + yaml.safe_dump(
        {"/**": {"ros__parameters": {"arm": d}}}, sort_keys=False))


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from flexarm_planner.errors import ConfigurationError
    from flexarm_planner.identification.excitation import (ExcitationSettings,
                                                           excitation_trajectory)
    from flexarm_planner.identification.fit import FitSettings, IdentificationError, identify
    from flexarm_planner.identification.recording import load_recording
    from flexarm_planner.physics.arm import load_arm
    from flexarm_planner.physics.coupled import simulate

    try:
        nominal = load_arm(args.arm)
    except ConfigurationError as exc:
        return _fail(str(exc), 7)
    settings = (ExcitationSettings() if args.amplitude is None
                else ExcitationSettings(amplitude=args.amplitude))
    try:
        if args.recording:
            rec = load_recording(args.recording)
            traj = excitation_trajectory(nominal, rec.theta[0], settings)
        else:
            rec, traj = _record(args, nominal, settings)
    except ConfigurationError as exc:
        return _fail(str(exc), 7)
    except ValueError as exc:  # no excitation keeps the arm's limits
        return _fail(str(exc), 7)
    except _Unreachable as exc:
        return _fail(f"no arm reachable: {exc}", 8)
    except _ExecutionFailed as exc:
        return _fail(f"the excitation failed: {exc}", 9)
    print(f"recording: {rec.t.size} samples over {rec.duration:.1f} s at "
          f"{rec.sample_rate:.0f} Hz", flush=True)
    if args.save_recording:
        rec.save(args.save_recording)
    try:
        fit_payload = {"auto": None, "fit": True, "keep": False}[args.payload]
        result = identify(nominal, rec, FitSettings(fit_damping=not args.no_damping,
                                                    fit_payload=fit_payload))
    except IdentificationError as exc:
        return _fail(f"{exc.outcome.value}: {exc}", 10)
    offset = _excitation_offset(traj, rec)
    model = _aligned_model(result.arm, traj, rec, offset)
    scale = float(np.sqrt(np.mean(rec.deflection ** 2)))
    output_residual = float(np.sqrt(np.mean((model - rec.deflection) ** 2))) / scale
    print(f"{'spring':>8} {'nominal k':>12} {'identified k':>13} {'std':>9} {'zeta':>7}")
    for i, name in enumerate(nominal.joint_names):
        zeta = result.arm.damping_ratios[i] if result.arm.damping_ratios else 0.0
        print(f"{name:>8} {nominal.stiffness[i]:12.6g} {result.arm.stiffness[i]:13.6g} "
              f"{result.stiffness_std[i]:9.3g} {zeta:7.4f}")
    if result.payload_std is not None:
        print(f"payload: {result.arm.payload:.6g} kg (std {result.payload_std:.3g}; nominal "
              f"{nominal.payload:.6g} kg), fitted from the joint torques")
    else:
        why = ("the recording has no joint torques" if rec.effort is None
               else "--payload keep")
        print(f"payload: {result.arm.payload:.6g} kg, the arm file's (not fitted: {why})")
    print(f"fit residual: equation {result.residual:.3g}, measured against modelled deflection "
          f"{100 * output_residual:.2f} % RMS ({result.windows} windows, "
          f"{result.free_vibration:.1f} s of free vibration)")
    _write(args.out, result, args.arm, rec, output_residual)
    print(f"identified arm written to {args.out}")
    if args.plot:
        nominal_model = _aligned_model(nominal, traj, rec, offset)
        _plot(args.plot, rec, model, nominal, nominal_model)
        print(f"plot: {args.plot}")
    return 0
