# A torque the hardware driver wrote to the motor controller, published on /hopper/applied_torque
# for every write: when each torque began to act, which a replay of the run needs (the sensor
# samples say only which torque was last sent when they were read).
std_msgs/Header header          # stamp = when the driver finished writing it (system clock)
float64 torque                  # [Nm] the torque written, after the driver's guard; 0 on disarm
