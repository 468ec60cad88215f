# Which plant is running, latched (transient local) on /hopper/plant_info.
string SIMULATION=simulation
string HARDWARE=hardware
std_msgs/Header header          # stamp = plant start time
string plant                    # SIMULATION or HARDWARE
string node_name                # the publishing node
float64 control_rate            # [Hz] sensor publication rate
string timing_mode              # simulation: lockstep or realtime; hardware: realtime
string[] parameter_names        # model or driver parameters, with their values below (SI units)
float64[] parameter_values
