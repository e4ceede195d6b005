"""What the simulator does to an incoming trajectory message before it converts it, on its
``joint_trajectory`` topic and by its ``follow_joint_trajectory`` action alike: a first point
after 0 s is reached from the current commanded state (:func:`with_start_state`), as a
joint_trajectory_controller does.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_planner.ros.conversions import duration_from_msg, duration_to_msg

__all__ = ["with_start_state", "PREPENDED_NOTE"]

#: said after a refusal of a trajectory that :func:`with_start_state` changed: the messages
#: count its points from the prepended state
PREPENDED_NOTE = "point 0 is the current commanded state, put before the first point given"


def with_start_state(msg: JointTrajectory, joint_names: Sequence[str],
                     state: np.ndarray) -> JointTrajectory:
    """``msg`` with ``state`` put before its points, when its first point comes after 0 s;
    else ``msg`` itself.

    Args:
        msg: a trajectory_msgs/JointTrajectory; its joints in any order.
        joint_names: the arm's joints, in the order of ``state``'s rows.
        state: (n, 3) the current commanded (position, velocity, acceleration) of those joints.
    Returns:
        a new message: the same header and joint_names, a first point at time_from_start 0
        with ``state``'s positions, velocities and accelerations in the message's joint order,
        then the message's points unchanged.  ``msg`` itself when it has no points, its first
        point is at 0 s or before, or its joint_names are not the arm's joints (each once):
        converting it (``trajectory_from_msg``) then says what is wrong.
    """
    points = list(msg.points)
    if not points or duration_from_msg(points[0].time_from_start) <= 0.0:
        return msg
    given = list(msg.joint_names)
    names = list(joint_names)
    if sorted(given) != sorted(names):
        return msg
    idx = [names.index(j) for j in given]
    s = np.asarray(state, dtype=float)[idx]
    first = JointTrajectoryPoint(positions=s[:, 0].tolist(), velocities=s[:, 1].tolist(),
                                 accelerations=s[:, 2].tolist(),
                                 time_from_start=duration_to_msg(0.0))
    return JointTrajectory(header=msg.header, joint_names=given, points=[first] + points)
