"""``flexarm demo``: the system end to end.

Starts the simulator and the planner (child processes, DDS on loopback, own domain id), plans
one goal with ``qc`` and with ``bpnn`` (``pso`` while no shipped model exists, and it says so),
executes each on the simulator from rest, prints the measured J, peak end-effector deflection,
residual amplitude and the suppression against qc, and saves a plot.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

# The heavy modules (numpy and the compiled kernels, rclpy, torch, matplotlib) are imported
# inside the functions that use them, so that `flexarm --help` and the other subcommands
# never load them (cli/__init__.py; tested by test_cli).  None of these imports avoids a cycle.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--goal", type=float, nargs="+", default=[1.0, 0.5, -1.0], metavar="G",
                        help="goal joint angles [rad] (default 1.0 0.5 -1.0), from rest at zero")
    parser.add_argument("--duration", type=float, default=1.0, help="motion duration [s]")
    parser.add_argument("--method", choices=("bpnn", "pso"),
                        help="optimised method (default bpnn with the shipped model, else pso)")
    parser.add_argument("--output", default="demo_output", metavar="DIR",
                        help="folder of the plot and the node logs (default demo_output)")
    parser.add_argument("--timeout", type=float, default=90.0,
                        help="seconds to wait for the nodes to come up")


def _plot(path: Path, runs: list[tuple[str, object, list]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    for (label, summary, vib), color in zip(runs, ("tab:red", "tab:blue")):
        if not vib:
            continue
        t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in vib])
        t -= t[0]
        d = np.array([m.end_effector_deflection for m in vib])
        ax1.plot(t, d, color=color, label=f"{label}: J {summary.objective:.4g}")
        c = np.array([[m.end_effector_commanded.x, m.end_effector_commanded.y] for m in vib])
        a = np.array([[m.end_effector_actual.x, m.end_effector_actual.y] for m in vib])
        ax2.plot(c[:, 0], c[:, 1], "--", color=color, lw=1, label=f"{label} commanded")
        ax2.plot(a[:, 0], a[:, 1], color=color, lw=1.2, label=f"{label} actual")
    ax1.axvline(runs[0][1].duration, color="grey", ls=":", label="end of motion")
    ax1.set_xlabel("time from motion start [s]")
    ax1.set_ylabel("end-effector deflection [m]")
    ax1.set_title("End-effector deflection (coupled simulator)")
    ax1.legend()
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("End-effector paths")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the demo never leaves loopback
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    os.environ.pop("ROS_STATIC_PEERS", None)
    from flexarm_planner.cli.up import node_env, stop_nodes
    from flexarm_planner.resources import default_model_path

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    method = args.method
    model_note = ""
    if method is None:
        if default_model_path().is_file():
            method = "bpnn"
        else:
            method = "pso"
            model_note = (f"no shipped model yet ({default_model_path()} missing): comparing "
                          "pso (the planner's offline optimiser, default settings) instead of bpnn")
    print(f"flexarm demo: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, "
          "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; node logs in "
          f"{out}/sim.log, {out}/planner.log", flush=True)
    if model_note:
        print(f"flexarm demo: {model_note}", flush=True)
    logs = [open(out / "sim.log", "w"), open(out / "planner.log", "w")]
    env = node_env()
    base = [sys.executable, "-m", "flexarm_planner.cli"]

    procs = [subprocess.Popen(base + ["sim"], env=env, stdout=logs[0], stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, start_new_session=True),
             subprocess.Popen(base + ["planner"], env=env, stdout=logs[1],
                              stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              start_new_session=True)]
    client = None
    try:
        from flexarm_planner.ros.client import SystemClient, plan_request

        client = SystemClient(name=f"flexarm_demo_{os.getpid()}")
        t0 = time.monotonic()
        try:
            client.wait_for_system(args.timeout)
        except TimeoutError as exc:
            for p, name in zip(procs, ("sim", "planner")):
                if p.poll() is not None:
                    print(f"flexarm demo: the {name} node exited with {p.returncode}; see "
                          f"{out}/{name}.log", file=sys.stderr)
            print(f"flexarm demo: {exc}", file=sys.stderr)
            return 1
        print(f"flexarm demo: nodes up in {time.monotonic() - t0:.1f} s", flush=True)
        runs = []
        goal = [float(x) for x in args.goal]
        for m in ("qc", method):
            print(f"flexarm demo: planning {m} from rest at 0 to {goal} in {args.duration:g} s "
                  "and executing it on the simulator ...", flush=True)
            resp, summary, vib = client.execute_and_measure(
                plan_request(goal, duration=args.duration, method=m))
            print(f"  planner: {resp.message}", flush=True)
            for w in resp.warnings:
                print(f"  warning: {w}", flush=True)
            runs.append((resp.method, summary, vib))
        (_, sq, _), (label, so, _) = runs
        print()
        print(f"{'method':<10}{'measured J':>14}{'peak defl. [m]':>16}{'residual amp. [m]':>19}"
              f"{'suppression':>13}")
        for name, s, _ in runs:
            supp = 100.0 * (1.0 - s.objective / sq.objective) if sq.objective > 0 else 0.0
            print(f"{name:<10}{s.objective:>14.6g}{s.peak_end_effector_deflection:>16.4f}"
                  f"{s.residual_amplitude:>19.4f}{supp:>12.1f}%")
        print(f"\n{label} vs qc on the coupled simulator: J suppressed by "
              f"{100.0 * (1.0 - so.objective / sq.objective):.1f} %, residual amplitude by "
              f"{100.0 * (1.0 - so.residual_amplitude / sq.residual_amplitude):.1f} %")
        if model_note:
            print(f"(note: {model_note})")
        png = out / "demo.png"
        _plot(png, runs)
        print(f"plot saved to {png}")
        return 0
    finally:
        if client is not None:
            client.close()
        stop_nodes(procs)
        for f in logs:
            f.close()
