# The flexible-link arm of Li et al., IEEE Access 2020, eq. 68 (see shared physics spec).
# ROS 2 parameters file: loaded by the planner and simulator nodes (launch/flexarm.launch.py)
# and by flexarm_planner's arm loader. Keep the key names.
/**:
  ros__parameters:
    arm:
      joint_names: [joint1, joint2, joint3]
      lengths: [2.0, 1.0, 1.0]          # m
      masses: [100.0, 50.0, 250.0]      # kg
      centroids: [1.0, 0.5, 1.0]        # m, distance from joint i to link i's centroid
      area_moments: [3.0e-6, 2.0e-6, 1.0e-6]  # m^4 second moment of area
      youngs_modulus: 7.0e10            # Pa
      stiffness_formula: cantilever_3EI_over_l   # k_i = 3 E I_i / l_i
      joint_lower_limits: [-2.356194490192345, -2.356194490192345, -2.356194490192345]
      joint_upper_limits: [2.356194490192345, 2.356194490192345, 2.356194490192345]
      # Motor limits (the paper gives none): 1.25 x the peaks of the 643 database plans (PSO and
      # QC, 1 s from rest at 0), rounded up; `python tools/derive_limits.py` computes them
      # (docs/physics.md, "Motor limits"). .inf = no limit. Every plan is checked against them.
      velocity_limits: [14.0, 12.0, 13.0]                 # rad/s
      acceleration_limits: [130.0, 110.0, 140.0]          # rad/s^2
      torque_limits: [140000.0, 63000.0, 47000.0]         # N m, rigid inverse dynamics M q'' + c
