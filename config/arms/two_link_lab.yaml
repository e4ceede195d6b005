# A light two-link lab arm (an example of an arm that is not the paper's): springs given
# directly as stiffness, as `flexarm identify` writes them. ROS 2 parameters file, the layout of
# config/arm.yaml (docs/your_arm.md). First modes of the stretched arm: about 3.6 and 20 Hz.
/**:
  ros__parameters:
    arm:
      joint_names: [shoulder, elbow]
      lengths: [0.6, 0.5]               # m
      masses: [1.5, 0.8]                # kg, point mass of each link at its centroid
      centroids: [0.3, 0.25]            # m, from joint i to link i's centroid
      stiffness: [450.0, 130.0]         # N m/rad, one torsion spring per link
      payload: 0.0                      # kg at the tip of the last link
      joint_lower_limits: [-2.6, -2.6]  # rad
      joint_upper_limits: [2.6, 2.6]    # rad
      # Motor limits: about 1.7 x the peak speed and acceleration, and 2 x the peak torque, of
      # 0.5 s quintics between random poses in the joint limits (every plan is checked).
      velocity_limits: [25.0, 25.0]          # rad/s
      acceleration_limits: [200.0, 200.0]    # rad/s^2
      torque_limits: [170.0, 80.0]           # N m, rigid inverse dynamics M q'' + c
