# Torque command for the reaction wheel motor.
#
# Contract: held until the next command; a wheel driver sets zero torque when commands stop
# (deadman) and clips to the motor limit of the platform configuration.

# Stamp: time the command was issued (sender clock); frame_id is unused (empty).
std_msgs/Header header

# Motor torque applied on the wheel, N m. Positive accelerates the wheel in its positive
# sense (the platform body receives the opposite torque).
float64 torque_nm
