# Pedal command of the driver for step k (published by driver_node).
std_msgs/Header header
uint64 step                      # step index k this command answers
float64 accelerator_pedal        # 1 (fraction 0..1 of full compression)
float64 brake_pedal              # 1 (fraction 0..1 of full compression)
float64 pedal_compression        # 1, signed fuzzy output: -1 full brake .. +1 full accelerator
