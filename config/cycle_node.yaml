# ROS parameters of cycle_node (hhbus_driver.cycle_node) for a hand-started lockstep graph: every value is the
# node's declared default (tests/test_node_parameters.py checks it) but use_sim_time and the gate counts
cycle_node:
  ros__parameters:
    use_sim_time: false       # no node follows /clock: lockstep time comes from the stamps it answers (issue 15)
    mode: lockstep            # stamps: k*dt in lockstep, wall time in realtime
    rate_hz: 100.0
    qos_deadline_periods: 0.0  # realtime: ./hhbus run sets 3 (DDS deadline + liveliness of the node topics, periods)
    cycle: bogota_urban       # built-in name (bogota_urban, square, sort1..3) or a CSV path
    duration_s: 0.0           # 0 = the whole cycle, else its first duration_s seconds
    lookahead: 1              # on state k publish references up to k + lookahead
    executor: events
    lifecycle_managed: false  # ./hhbus run sets it: the launcher drives configure and activate (change_state)
    refuse_strangers: false   # ./hhbus run sets it: an endpoint its graph does not expect stops the node
    discovery_window_s: 0.0  # s; ./hhbus run sets 4 on a joined domain (--domain N): its gates wait for DDS to discover what is already there
    stats_file: ""
    expected_subscribers:
      reference: 3            # driver, plant, recorder
      diagnostics: 1          # recorder (./hhbus run adds its probe: 2)
