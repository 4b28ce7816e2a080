# ROS parameters of cycle_node (hhbus_driver.cycle_node)
cycle_node:
  ros__parameters:
    use_sim_time: true        # lockstep: follow the plant's /clock (false in realtime)
    mode: lockstep            # stamps: k*dt in lockstep, wall time in realtime
    rate_hz: 100.0
    cycle: bogota_urban       # built-in name (bogota_urban, square, sort1..3) or a CSV path
    duration_s: 0.0           # 0 = the whole cycle, else its first duration_s seconds
    lookahead: 1              # on state k publish references up to k + lookahead
    executor: events
    stats_file: ""
    expected_subscribers:
      reference: 3            # driver, plant, recorder
      diagnostics: 1
