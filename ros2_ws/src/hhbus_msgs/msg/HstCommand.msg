# Displacement and valve command of the HST controller for step k (published by hst_ctrl_node).
std_msgs/Header header
uint64 step                              # step index k this command answers
float64 motor_displacement_fraction      # 1, commanded Dm / Dm_max, 0..1
float64 pump_displacement_fraction       # 1, commanded Dp / Dp_max, 0..1
float64 reference_emotor_speed           # rad/s, optimal e-motor speed from the map (NaN if none)
uint8 VALVE_MODE_DRIVE=0                 # HST: valve A closed, valve B up
uint8 VALVE_MODE_REGENERATION=1          # valve A open, valve B down: motor pumps into the accumulator
uint8 VALVE_MODE_DISCHARGE=2             # valve A open, valve B up: accumulator drives the motor
uint8 valve_mode                         # one of VALVE_MODE_*
bool emotor_enabled true                  # true (the default: a client that does not set it drives): the e-motor inverter is energised; false: freewheel (zero torque, no switching)
