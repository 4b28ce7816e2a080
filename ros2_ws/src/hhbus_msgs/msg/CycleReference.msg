# Driving-cycle reference for one control step (published by cycle_node).
std_msgs/Header header
uint64 step                      # step index k, starts at 0
float64 reference_speed          # m/s, v_ref at this step
float64 reference_acceleration   # m/s^2, dv_ref/dt at this step
float64 road_grade               # rad, positive uphill
bool finished                    # true on the last step of the cycle
