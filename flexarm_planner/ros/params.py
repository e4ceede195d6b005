"""Parameter helpers shared by the planner and simulator nodes and their command lines.

No rclpy import: these turn parameter values into core objects (the arm) and command-line
options into ``--ros-args`` lists.
"""
from __future__ import annotations

import argparse
import dataclasses

from flexarm_planner.physics.arm import ArmParameterError, ArmParameters, default_arm, load_arm

__all__ = ["load_arm_parameter", "ros_arguments"]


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
