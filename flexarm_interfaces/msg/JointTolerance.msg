# Tolerance of one joint, as control_msgs/JointTolerance (same field names and semantics).
#
# Two special values:
#  *  0: unspecified, the action server's default applies (parameters of the simulator node);
#  * -1: erased, the joint may deviate without restriction in that component.

# Joint name (one of the arm's joints).
string name

# Tolerance of |actual - desired| position [rad].
float64 position

# Tolerance of |actual - desired| velocity [rad/s].
float64 velocity

# Tolerance of |actual - desired| acceleration [rad/s^2] (the simulator measures no actual
# acceleration: a value other than 0 or -1 is refused as INVALID_GOAL).
float64 acceleration
