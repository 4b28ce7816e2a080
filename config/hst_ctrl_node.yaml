# ROS parameters of hst_ctrl_node (hhbus_hst_ctrl.hst_ctrl_node) for a hand-started lockstep graph: every value is the
# node's declared default (tests/test_node_parameters.py checks it) but use_sim_time and the gate counts
hst_ctrl_node:
  ros__parameters:
    use_sim_time: false       # lockstep time comes from the stamps it answers (issue 15)
    rate_hz: 100.0
    qos_deadline_periods: 0.0  # realtime: ./hhbus run sets 3 (DDS deadline + liveliness of the node topics, periods)
    strategy: fuzzy           # fixed | ideal | fuzzy | pi
    regeneration: false       # valve modes: regenerative braking + launch assist (docs/regeneration.md)
    coast_policy: ""          # hold | destroke | freewheel; "" = the strategy's own (hhbus_hst_ctrl/strategies.py)
    maps_dir: ""
    executor: events
    lifecycle_managed: false  # ./hhbus run sets it: the launcher drives configure and activate (change_state)
    refuse_strangers: false   # ./hhbus run sets it: an endpoint its graph does not expect stops the node
    discovery_window_s: 0.0  # s; ./hhbus run sets 4 on a joined domain (--domain N): its gates wait for DDS to discover what is already there
    stats_file: ""
    expected_subscribers:
      hst: 2                  # plant, recorder
      diagnostics: 1          # recorder (./hhbus run adds its probe: 2)
