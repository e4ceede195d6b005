# Simulator node parameters (declared from its own table, flexarm_sim/params.py, with
# descriptions and ranges; README "ROS nodes and commands"; test/ros/test_ros_params.py checks
# this file against it). arm_file, joint_names and initial_positions are not here: see the table.
# Node `sim` in namespace /flexarm; all are read-only, set at start.
/**:
  ros__parameters:
    step: 0.0001              # s, RK4 step of the coupled model (10 kHz; 1e-3 damps the 529 rad/s mode)
    publish_rate: 100.0       # Hz, joint_states / commanded_joint_states / vibration / markers
    settle_time: 1.0          # s simulated after each motion before motion_summary
    sample_period: 0.001      # s, sampling of the measured J and deflections
    max_trajectory_points: 1000  # longer trajectories are ignored with an error (docs/robustness.md)
    frame_id: world
    deflection_noise: 0.0       # rad, std of the noise on vibration.deflection (a strain gauge)
    effort_noise: 0.0           # N m, std of the noise on JointState.effort (a motor current)
    noise_seed: 0
    # follow_joint_trajectory action (docs/interfaces.md): defaults of goals that give 0
    action:
      path_position_tolerance: 0.0   # rad, |phi - theta| during the motion (0 = none)
      path_velocity_tolerance: 0.0   # rad/s (0 = none)
      goal_position_tolerance: 0.0   # rad, |phi - final| at the end (0 = none)
      goal_velocity_tolerance: 0.0   # rad/s (0 = none)
      goal_time_tolerance: 0.0       # s after the end (0 = at the end; capped at settle_time)
      stop_time: 0.3                 # s, smooth stop on cancel / path abort
