# Motor torque command on /hopper/torque_command.
std_msgs/Header header          # stamp = stamp of the LegSensors sample this command answers
float64 torque                  # [Nm] commanded motor torque (the plant limits it to eq. 3 again)
