# Summary of one executed motion, published by the simulator when the residual phase ends.

# Stamp = simulation time at which the summary was made.
std_msgs/Header header

# Duration T of the commanded motion [s].
float64 duration

# Measured objective J of the executed motion (same definition as PlanTrajectory.objective).
float64 objective

# Peak end-effector deflection during the whole run (motion and residual phase) [m].
float64 peak_end_effector_deflection

# Residual amplitude: peak end-effector deflection after the motion ended [m].
float64 residual_amplitude

# Residual energy V at the end of the simulated residual phase [J].
float64 residual_energy_final
