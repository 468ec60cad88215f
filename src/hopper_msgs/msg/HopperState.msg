# Estimated (or, on /hopper/sim/truth, true) state of the hopper on /hopper/state.
uint8 FLIGHT=0
uint8 STANCE=1
std_msgs/Header header          # stamp = stamp of the sensor sample it was estimated from
uint8 phase                     # FLIGHT or STANCE
float64 body_height             # [m] z
float64 body_velocity           # [m/s] zdot
float64 actuator_length         # [m] p
float64 actuator_velocity       # [m/s] pdot
uint32 hop                      # touchdowns so far
