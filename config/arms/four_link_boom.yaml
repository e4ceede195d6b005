# A four-link boom (an example of an arm that is not the paper's): aluminium links whose springs
# come from E and I as on the paper's arm (k_i = 3 E I_i / l_i). ROS 2 parameters file, the
# layout of config/arm.yaml (docs/your_arm.md). Modes of the stretched arm: about 1.2, 5.9,
# 18 and 63 Hz.
/**:
  ros__parameters:
    arm:
      joint_names: [j1, j2, j3, j4]
      lengths: [1.2, 1.0, 0.8, 0.6]           # m
      masses: [20.0, 12.0, 8.0, 5.0]          # kg
      centroids: [0.6, 0.5, 0.4, 0.3]         # m
      area_moments: [8.0e-8, 4.0e-8, 2.0e-8, 1.0e-8]   # m^4
      youngs_modulus: 7.0e10                  # Pa
      stiffness_formula: cantilever_3EI_over_l
      joint_lower_limits: [-2.4, -2.4, -2.4, -2.4]     # rad
      joint_upper_limits: [2.4, 2.4, 2.4, 2.4]         # rad
      # Motor limits: about 1.4 x the peak speed and 1.9 x the peak acceleration, and 2 x the
      # peak torque, of 0.5 s quintics between random poses in the joint limits.
      velocity_limits: [25.0, 25.0, 25.0, 25.0]         # rad/s
      acceleration_limits: [200.0, 200.0, 200.0, 200.0] # rad/s^2
      torque_limits: [40000.0, 23000.0, 14000.0, 4500.0] # N m
