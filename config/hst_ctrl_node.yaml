# ROS parameters of hst_ctrl_node (hhbus_hst_ctrl.hst_ctrl_node)
hst_ctrl_node:
  ros__parameters:
    use_sim_time: true
    rate_hz: 100.0
    strategy: fuzzy           # fixed | ideal | fuzzy | pi
    regeneration: false       # valve modes: regenerative braking + launch assist (docs/regeneration.md)
    maps_dir: ""
    executor: events
    stats_file: ""
    expected_subscribers:
      hst: 2                  # plant, recorder
      diagnostics: 1
