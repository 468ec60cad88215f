# Discrete events of the hopping cycle on /hopper/events, each once per hop.
uint8 TOUCHDOWN=0               # z reaches l0 falling: stance begins
uint8 BOTTOM=1                  # body velocity crosses zero in stance: maximum compression
uint8 LIFTOFF=2                 # z reaches l0 rising: flight begins
uint8 APEX=3                    # body velocity crosses zero in flight: top of the hop
std_msgs/Header header          # stamp = sample time of the event
uint8 event                     # one of the constants above
uint32 hop                      # touchdowns so far (the hop this event belongs to)
float64 body_height             # [m] z at the event
float64 body_velocity           # [m/s] zdot at the event
float64 actuator_velocity       # [m/s] pdot at the event
