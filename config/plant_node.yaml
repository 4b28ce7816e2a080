# ROS parameters of plant_node (hhbus_plant.plant_node); `./hhbus run` writes its own copy per run
# into <run>/params/plant.yaml. Run alone:
#   tools/env.sh python -m hhbus_plant.plant_node --ros-args --params-file config/plant_node.yaml
plant_node:
  ros__parameters:
    use_sim_time: false       # the time master: it publishes /clock
    mode: lockstep            # lockstep (time master, publishes /clock) | realtime (wall-clock timer)
    rate_hz: 100.0            # 10..2000
    qos_deadline_periods: 0.0  # realtime: ./hhbus run sets 3 (DDS deadline + liveliness of the node topics, periods)
    maps_dir: ""              # the data directory (hhbus_common.data_directory; "" = the repository's maps/)
    plant_model: ""           # dynamic | quasi_static; "" = the data directory's dynamics.yaml plant.model
    transmission: hst         # hst | power_split | electric (issue 17; plant_model applies to the HST)
    step_timeout_s: 5.0       # lockstep: wall seconds the commands of one step may take, then exit 3
    stale_periods: 2.0        # realtime: a command older than this many periods -> safe state
    safe_brake_pedal: 1.0     # realtime safe state: brake pedal (accelerator 0, displacement held)
    fault_exit_after_s: 1.0   # realtime: hold the safe state this long, then exit 4
    rt_priority: 80           # realtime: SCHED_FIFO priority of the period thread (the executor's: one less); 0 = off (docs/realtime.md)
    rt_cpu: -1                # realtime: the CPU of the whole loop (every thread of the process); -1 = the last CPU, -2 = none
    rt_lock_memory: true      # realtime: mlockall (no page faults in the hot path) where the OS allows it
    rt_spin_us: 50.0          # realtime: spin on the clock for the last part of each period (us)
    rt_warmup_s: 0.5          # realtime: the first steps at the pace of the answers (the nodes' first calls), then the period and the watchdog
    exit_on_finish: true      # exit 0 after the state that follows the `finished` reference
    max_steps: 0              # 0 = until the finished reference
    executor: events          # events (rclpy.experimental EventsExecutor) | single
    lifecycle_managed: false  # ./hhbus run sets it: the launcher drives configure and activate (change_state)
    refuse_strangers: false   # ./hhbus run sets it: an endpoint its graph does not expect stops the node
    discovery_window_s: 0.0  # s; ./hhbus run sets 4 on a joined domain (--domain N): its gates wait for DDS to discover what is already there
    stats_file: ""            # write messages-sent counts here at exit (JSON)
    expected_subscribers:     # hold the first publication until this many subscriptions matched
      clock: 1                # the recorder (no node follows /clock: lockstep time comes from message stamps)
      state: 4                # driver, hst_ctrl, cycle, recorder
      diagnostics: 1          # recorder (./hhbus run adds its probe: 2)
    expected_publishers:      # and until each command topic has a publisher
      reference: 1
      driver: 1
      hst: 1
