"""The simulator node's ROS parameters, as one declarative table of its own.

:data:`PARAMETERS` lists every parameter of the simulator node (:mod:`flexarm_sim.node`), in
two parts: :data:`NODE_PARAMETERS`, which the node declares, and :data:`ACTION_PARAMETERS`, the
``action.*`` defaults of its follow_joint_trajectory action, which
:class:`flexarm_sim.action.FollowJointTrajectoryServer` declares.  The rows are those of the
planner's table (:class:`flexarm_planner.ros.params.ParameterSpec`: name, node, type, default,
description, range, read-only flag, why a parameter is not in the config file), declared with
their descriptors by :func:`flexarm_planner.ros.params.declare_parameters`.
``config/sim.yaml`` ships a value of each but the three whose ``outside_config`` says why
not; test/ros/test_ros_params.py checks the file, docs/interfaces.md's simulator table and
what the node declares against this table.

Imports rclpy's message packages (through flexarm_planner.ros.params), no node.
"""
from __future__ import annotations

from flexarm_planner.resources import default_arm_file
from flexarm_planner.ros.params import (ARM_FILE_ELSEWHERE, EMPTY_ARRAY, ParameterKind,
                                        ParameterSpec)

__all__ = ["SIM", "ACTION_PREFIX", "NODE_PARAMETERS", "ACTION_PARAMETERS", "PARAMETERS"]

#: the simulator node's name (flexarm_sim.node.NODE_NAME), the ``node`` of every row
SIM = "sim"
#: the parameters of its follow_joint_trajectory action start with this
ACTION_PREFIX = "action."

#: the node's own parameters (flexarm_sim.node declares them)
NODE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("arm_file", SIM, ParameterKind.STRING, default_arm_file,
                  "arm parameters YAML of the simulated arm; empty = built-in paper arm",
                  outside_config=ARM_FILE_ELSEWHERE),
    ParameterSpec("joint_names", SIM, ParameterKind.STRING_ARRAY, None,
                  "joint names in order; empty = those of arm_file", outside_config=EMPTY_ARRAY),
    ParameterSpec("step", SIM, ParameterKind.DOUBLE, 1e-4,
                  "fixed RK4 step of the coupled model [s] (1e-4 = 10 kHz; coarser steps damp the "
                  "stiff coupled mode)", (1e-6, 1e-3)),
    ParameterSpec("publish_rate", SIM, ParameterKind.DOUBLE, 100.0,
                  "rate of joint_states, commanded_joint_states, vibration and markers [Hz]",
                  (1.0, 1000.0)),
    ParameterSpec("settle_time", SIM, ParameterKind.DOUBLE, 1.0,
                  "time after the end of a motion that is simulated and measured before "
                  "motion_summary is published [s]", (0.0, 60.0)),
    ParameterSpec("sample_period", SIM, ParameterKind.DOUBLE, 1e-3,
                  "sampling period of the measured J and deflections [s] (rounded to a multiple "
                  "of step)", (1e-6, 0.1)),
    ParameterSpec("initial_positions", SIM, ParameterKind.DOUBLE_ARRAY, None,
                  "joint angles at start, arm at rest [rad]; empty = all zero",
                  outside_config=EMPTY_ARRAY),
    ParameterSpec("max_trajectory_points", SIM, ParameterKind.INTEGER, 1000,
                  "trajectories with more points are ignored with an error, counted in the "
                  "serialized message before it is deserialized (rclpy deserializes at a cost "
                  "per point, blocking the node, so a huge trajectory stalls it; the default "
                  "bounds the stall: docs/robustness.md)", (2, 1_000_000)),
    ParameterSpec("frame_id", SIM, ParameterKind.STRING, "world",
                  "frame of the vibration end-effector points and of the markers"),
    ParameterSpec("deflection_noise", SIM, ParameterKind.DOUBLE, 0.0,
                  "standard deviation of white noise added to the published deflection, as a "
                  "strain gauge's [rad]; 0 = exact (the simulator standing in for a real arm)",
                  (0.0, 1.0)),
    ParameterSpec("effort_noise", SIM, ParameterKind.DOUBLE, 0.0,
                  "standard deviation of white noise added to the published joint torques "
                  "(JointState.effort), as a motor current's [N m]; 0 = exact",
                  (0.0, 1.0e6)),
    ParameterSpec("noise_seed", SIM, ParameterKind.INTEGER, 0,
                  "seed of the measurement noise's generator", (0, 2**31 - 1)),
)

#: the defaults of its follow_joint_trajectory action (flexarm_sim.action declares them)
ACTION_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("action.path_position_tolerance", SIM, ParameterKind.DOUBLE, 0.0,
                  "default path tolerance |phi - theta| per joint [rad] of "
                  "follow_joint_trajectory goals (0 = none)", (0.0, 10.0)),
    ParameterSpec("action.path_velocity_tolerance", SIM, ParameterKind.DOUBLE, 0.0,
                  "default path tolerance |phi' - theta'| per joint [rad/s] (0 = none)",
                  (0.0, 100.0)),
    ParameterSpec("action.goal_position_tolerance", SIM, ParameterKind.DOUBLE, 0.0,
                  "default goal tolerance |phi - theta_final| per joint [rad] (0 = none)",
                  (0.0, 10.0)),
    ParameterSpec("action.goal_velocity_tolerance", SIM, ParameterKind.DOUBLE, 0.0,
                  "default goal tolerance |phi'| per joint [rad/s] (0 = none)", (0.0, 100.0)),
    ParameterSpec("action.goal_time_tolerance", SIM, ParameterKind.DOUBLE, 0.0,
                  "default goal_time_tolerance [s]: the goal tolerances must hold by the end of "
                  "the trajectory plus this (capped at settle_time; 0 = at the end)", (0.0, 60.0)),
    ParameterSpec("action.stop_time", SIM, ParameterKind.DOUBLE, 0.3,
                  "duration of the smooth stop on cancel or abort [s] (doubled until it keeps the "
                  "motor limits)", (0.01, 10.0)),
)

#: every parameter of the simulator node, the node's before the action's
PARAMETERS: tuple[ParameterSpec, ...] = NODE_PARAMETERS + ACTION_PARAMETERS
