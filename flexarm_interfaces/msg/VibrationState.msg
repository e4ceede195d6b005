# Vibration state of the simulated flexible-link arm, published by the simulator.

# Stamp = simulation time of this sample; frame_id = base frame of the end-effector points.
std_msgs/Header header

# Joint names, order of the per-joint arrays below.
string[] joint_names

# Elastic deflection per joint, delta = phi - theta [rad]
# (phi: actual link angle, theta: commanded/motor angle).
float64[] deflection

# Deflection rate d(delta)/dt per joint [rad/s].
float64[] deflection_rate

# Residual vibration energy V = 1/2 sum_i k_i delta_i^2 + 1/2 sum_i M_ii(theta) delta_i'^2 [J]
# (paper eq. 43-45; see shared physics spec).
float64 residual_energy

# End-effector position of the rigid (commanded) arm, from theta [m].
geometry_msgs/Point end_effector_commanded

# End-effector position of the actual (deflected) arm, from phi [m].
geometry_msgs/Point end_effector_actual

# Distance between end_effector_commanded and end_effector_actual [m].
float64 end_effector_deflection
