# What the real leg measures, one sample. Published by the plant (simulator or hardware driver)
# on /hopper/sensors at the control rate.
std_msgs/Header header          # stamp = sample time
float64 body_height             # [m] z, planarizer encoder (toe on the ground is z = leg length)
float64 actuator_length         # [m] p, ball-nut travel from the motor encoder (p > 0 compresses)
float64 motor_velocity          # [rad/s] omega = pdot / r, from the motor encoder
float64 leg_length              # [m] leg potentiometer; NaN where not measured (flight, or no pot)
float64 motor_torque            # [Nm] torque actually applied after the plant's limits
float64 commanded_torque        # [Nm] torque that was commanded for this sample period
