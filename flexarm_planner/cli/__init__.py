"""The ``flexarm`` command line: one entry point, subcommands registered by module.

Adding a subcommand implementation
----------------------------------
Each subcommand lives in its own module, named in ``SUBCOMMANDS`` below
(``flexarm_planner/cli/plan.py`` for ``flexarm plan`` and so on; ``entry-point:NAME`` for a module
another package registers in the ``flexarm.subcommands`` entry-point group, as the simulator
package does for ``flexarm sim``: this package never imports it). The module defines::

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...   # optional
    def run(args: argparse.Namespace) -> int: ...                      # required

and keeps heavy imports (rclpy, torch, numba, ...) inside ``run`` or in functions it calls.
cli.py imports that module only when its subcommand is chosen, so ``flexarm --help`` stays fast
and imports neither rclpy nor torch. A subcommand that no installed package provides (``flexarm
sim`` without the simulator package) says so and exits 2.

Exit codes: the handler's return value (None -> 0); 2 for usage errors and a subcommand no
installed package provides; 130 on Ctrl-C (no traceback).
"""
from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass
from typing import Callable, Optional, Sequence


@dataclass
class Subcommand:
    help: str
    #: module providing add_arguments(parser) and run(args) -> int, or ``entry-point:NAME``:
    #: the module another package registers as NAME in :data:`ENTRY_POINT_GROUP`
    module: str
    description: str = ""


SUBCOMMANDS: dict[str, Subcommand] = {
    "plan": Subcommand(
        "plan one motion and print the trajectory and its predicted J",
        "flexarm_planner.cli.plan",
        "Plan a point-to-point motion (qc, pso or bpnn), via the planner service or in-process."),
    "planner": Subcommand(
        "run the planner node (PlanTrajectory service)",
        "flexarm_planner.cli.planner",
        "Start the ROS 2 planner node that serves flexarm_interfaces/srv/PlanTrajectory."),
    "sim": Subcommand(
        "run the coupled flexible-arm simulator node",
        "entry-point:sim",
        "Start the ROS 2 simulator node that executes trajectories on the coupled model and "
        "publishes VibrationState and MotionSummary."),
    "up": Subcommand(
        "start planner and simulator together (launch without ros2 launch)",
        "flexarm_planner.cli.up",
        "Start the planner and simulator nodes as child processes on loopback DDS."),
    "demo": Subcommand(
        "start the system, plan and execute sample motions, print a comparison",
        "flexarm_planner.cli.demo",
        "End-to-end demo: nodes up, plan with qc/pso/bpnn, execute on the simulator, compare J."),
    "train": Subcommand(
        "build the PSO database and train the BPNN model",
        "flexarm_planner.cli.train",
        "Offline training: PSO-optimised via-points for many motions, then BPNN fitting."),
    "identify": Subcommand(
        "measure the arm's springs from its response to an excitation motion",
        "flexarm_planner.cli.identify",
        "Run an excitation motion on the arm, record its deflections and fit the stiffness and "
        "damping of each spring; writes the identified arm file."),
    "evaluate": Subcommand(
        "evaluate planners against the quintic baseline and write a report",
        "flexarm_planner.cli.evaluate",
        "Reproduce the paper's comparison (suppression rate vs QC) on the model and the simulator."),
}

_Handler = Callable[[argparse.Namespace], Optional[int]]


#: entry-point group through which other packages provide subcommand modules (``flexarm sim``
#: is the simulator package's: the planner package never imports the simulator)
ENTRY_POINT_GROUP = "flexarm.subcommands"


def _plugin_module(name: str) -> Optional[str]:
    """The module registered for subcommand ``name`` in the entry-point group, or None."""
    from importlib.metadata import entry_points  # only when a plugin subcommand is chosen

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return ep.value
    return None


def _load(sub: Subcommand):
    """Import the subcommand's module, or return None when it is an entry point that no
    installed package provides."""
    module = sub.module
    if module.startswith("entry-point:"):
        module = _plugin_module(module.split(":", 1)[1])
        if module is None:
            return None
    return importlib.import_module(module)


def _not_installed(name: str, sub: Subcommand) -> _Handler:
    def handler(_args: argparse.Namespace) -> int:
        entry = sub.module.split(":", 1)[1]
        print(f"flexarm {name}: no installed package provides this command (entry point "
              f"{entry!r} of the group {ENTRY_POINT_GROUP!r})", file=sys.stderr)
        return 2
    return handler


def build_parser(selected: Optional[str] = None) -> argparse.ArgumentParser:
    """Build the parser. Only the ``selected`` subcommand's module is imported."""
    parser = argparse.ArgumentParser(
        prog="flexarm",
        description="flexarm: vibration-suppressing trajectory planning for flexible-link arms "
                    "(ROS 2 Jazzy).",
    )
    parser.add_argument("--version", action="version", version="%(prog)s 0.1.0")
    subs = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, sub in SUBCOMMANDS.items():
        p = subs.add_parser(name, help=sub.help, description=sub.description or sub.help)
        if name != selected:
            continue
        mod = _load(sub)
        handler: _Handler = _not_installed(name, sub) if mod is None else mod.run
        if mod is not None and hasattr(mod, "add_arguments"):
            mod.add_arguments(p)
        p.set_defaults(_handler=handler)
    return parser


def _selected(argv: Sequence[str]) -> Optional[str]:
    for a in argv:
        if a in SUBCOMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(_selected(argv))
        args = parser.parse_args(argv)
        args.argv = argv  # the command line as given, for the records (provenance)
        handler = getattr(args, "_handler", None)
        if handler is None:
            parser.print_help(sys.stderr)
            return 2
        rc = handler(args)
        return 0 if rc is None else int(rc)
    except KeyboardInterrupt:
        print("", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 141


