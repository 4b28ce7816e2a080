# ROS parameters of driver_node (hhbus_driver.driver_node)
driver_node:
  ros__parameters:
    use_sim_time: true
    rate_hz: 100.0
    maps_dir: ""
    executor: events
    stats_file: ""
    expected_subscribers:
      driver: 2               # plant, recorder
      diagnostics: 1
