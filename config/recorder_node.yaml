# ROS parameters of recorder_node (hhbus_bringup.recorder_node) for a hand-started lockstep graph: every value is the
# node's declared default (tests/test_node_parameters.py checks it) but use_sim_time and the gate counts
recorder_node:
  ros__parameters:
    use_sim_time: false       # lockstep time comes from the stamps it answers (issue 15)
    output: runs/manual/bag   # the rosbag2 directory to create (must not exist)
    topics: [/hhbus/cycle/reference, /hhbus/plant/state, /hhbus/driver/command, /hhbus/hst/command, /clock, /diagnostics]
    chunk_bytes: 65536        # close (and flush) the MCAP chunk at this size ...
    chunk_period_s: 0.5       # ... or when its first message is this old: the SIGKILL loss bound
    compression: zstd         # MCAP chunk compression: zstd | lz4 | none (./hhbus run --bag-compression; docs/faults.md)
    drain_idle_s: 0.3         # on SIGINT/SIGTERM keep receiving until idle this long
    drain_max_s: 10.0
    executor: events
    lifecycle_managed: false  # ./hhbus run sets it: the launcher drives configure and activate (change_state)
    live_port: -1             # ./hhbus run --live: serve the recorded topics to Foxglove on this port (-1 off, 0 any free)
    refuse_strangers: false   # ./hhbus run sets it: an endpoint its graph does not expect stops the node
    discovery_window_s: 0.0  # s; ./hhbus run sets 4 on a joined domain (--domain N): its gates wait for DDS to discover what is already there
    stats_file: ""
    expected_subscribers:
      diagnostics: 1          # itself (./hhbus run adds its probe: 2)
    expected_publishers:      # publishers per recorded topic in the full graph (the gate checks them)
      clock: 1                # plant
      diagnostics: 5          # every node
      driver: 1
      hst: 1
      reference: 1
      state: 1
