# One per completed hop (touchdown to next touchdown) on /hopper/hop_summary.
std_msgs/Header header          # stamp = time of the touchdown that ends the hop
uint32 hop                      # number of the hop (its first touchdown)
float64 apex_height             # [m] z at the apex of the flight that ends the hop
float64 touchdown_velocity      # [m/s] zdot at the touchdown that starts the hop (negative)
float64 liftoff_velocity        # [m/s] zdot just after liftoff (positive)
float64 stance_duration         # [s]
float64 flight_duration         # [s]
float64 motor_energy            # [J] integral of torque x motor speed over stance
float64 mean_stance_power       # [W] motor_energy / stance_duration
float64 peak_power              # [W] largest torque x motor speed in stance
float64 peak_torque             # [Nm] largest |torque| in stance
