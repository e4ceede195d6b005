"""Test arms shared by the physics tests: n = 2, the paper's n = 3, and n = 4, with a goal each."""
import math

from flexarm_planner.physics.arm import ArmParameters, default_arm

L = 0.75 * math.pi
ARMS = {
    2: ArmParameters(lengths=(1.5, 1.0), masses=(80.0, 40.0), centroids=(0.75, 1.0),
                     area_moments=(3e-6, 1e-6), joint_lower_limits=(-L,) * 2,
                     joint_upper_limits=(L,) * 2, joint_names=("a", "b")),
    3: default_arm(),
    4: ArmParameters(lengths=(1.5, 1.0, 0.8, 0.5), masses=(100.0, 60.0, 40.0, 80.0),
                     centroids=(0.75, 0.5, 0.4, 0.5), area_moments=(4e-6, 3e-6, 2e-6, 1e-6),
                     joint_lower_limits=(-L,) * 4, joint_upper_limits=(L,) * 4,
                     joint_names=("a", "b", "c", "d")),
}
GOALS = {2: [1.2, -0.8], 3: [1.5, -1.0, 2.0], 4: [1.0, -0.7, 0.9, -1.2]}
