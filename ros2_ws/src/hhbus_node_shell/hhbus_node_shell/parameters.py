"""The descriptors of every node parameter (issue 28): description with the unit, range, read-only.

One table, ``SPECS``, by parameter name (``expected_subscribers.*`` / ``expected_publishers.*`` by
prefix). ``declare`` (hhbus_node_shell.graph_node) builds each parameter's
``rcl_interfaces.msg.ParameterDescriptor`` from it; tests/test_node_parameters.py checks that
every parameter a node declares has a spec.

A change at runtime (``ros2 param set``, the ``set_parameters`` service) is never silently ignored:

- a **read-only** parameter (``read_only=True``: read once when the node is built, e.g. the rate, the
  mode, the data directory, the gate counts) is refused by rclpy with the reason "read-only";
- a **runtime** parameter (``runtime="attribute"``) is applied explicitly: GraphNode's
  ``on_set_parameters`` callback checks the range, assigns the node attribute the node reads every
  step or every check, and logs the change. Those are the watchdog and safe-state settings of the
  plant (a longer lockstep timeout on a loaded machine, a stricter stale threshold, the brake
  pedal of the safe state, how long the safe state is held before the node ends) and the
  recorder's drain times: each is read where it is used, so a new value takes effect at the next
  step, and none changes what the plant computes (the lockstep run stays equal to the in-process
  loop);
- anything else is refused by that callback with a reason naming the parameter.
"""
from __future__ import annotations

from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

#: largest step rate of any node (Hz): the launcher's --rate check and the rate_hz descriptor
MAX_RATE_HZ = 2000.0


@dataclass(frozen=True)
class Spec:
    description: str             # what it is, with its unit
    low: float | None = None     # inclusive range (FloatingPointRange / IntegerRange); None = no range
    high: float | None = None
    runtime: str = ""            # the node attribute a runtime change is applied to; "" = read-only
    choices: str = ""            # the allowed values of a string parameter (additional_constraints)

    @property
    def read_only(self) -> bool:
        return not self.runtime


SPECS: dict[str, Spec] = {
    # every node (GraphNode)
    "rate_hz": Spec("the fixed step rate every node of a run shares, Hz", 10.0, MAX_RATE_HZ),
    "refuse_strangers": Spec("an endpoint the graph does not expect stops the node before its first step (bool)"),
    "discovery_window_s": Spec("s the discovery gate stays shut after start (a joined domain: 4 s)", 0.0, 600.0),
    "stats_file": Spec("path of the JSON file of messages-sent counts written at exit (\"\" = none)"),
    "executor": Spec("the rclpy executor", choices="events | single"),
    "lifecycle_managed": Spec("configure and activate come from a manager over change_state (./hhbus run sets it); "
                              "false: the node moves itself (bool)"),
    "use_sim_time": Spec("follow /clock (bool; no hhbus node does: lockstep time comes from message stamps)"),
    "mode": Spec("how time advances", choices="lockstep | realtime"),
    "qos_deadline_periods": Spec("realtime: the DDS deadline and liveliness lease of the topics between the nodes, "
                                 "periods (0 = none: lockstep); a missed deadline or lost liveliness of a command "
                                 "puts the plant in its safe state", 0.0, 1.0e6),
    "maps_dir": Spec("the data directory (parameter YAMLs, .fis, optimal map); \"\" = the default"),
    # plant_node
    "plant_model": Spec("the HST plant; \"\" = the data directory's dynamics.yaml plant.model",
                        choices="dynamic | quasi_static | \"\""),
    "transmission": Spec("the powertrain", choices="hst | power_split | electric"),
    "step_timeout_s": Spec("lockstep: wall s the commands of one step may take, then exit 3 (0 = no limit); "
                           "applied at runtime", 0.0, 3600.0, runtime="step_timeout_s"),
    "stale_periods": Spec("realtime: a command this many periods old puts the plant in its safe state; "
                          "applied at runtime", 1.0, 1.0e6, runtime="stale_periods"),
    "safe_brake_pedal": Spec("realtime safe state: the brake pedal, fraction 0..1; applied at runtime",
                             0.0, 1.0, runtime="safe_brake"),
    "fault_exit_after_s": Spec("realtime: s the safe state is held before the node exits; applied at runtime",
                               0.0, 3600.0, runtime="fault_exit_after_s"),
    "exit_on_finish": Spec("exit 0 after the state that follows the finished reference (bool)"),
    "max_steps": Spec("steps before the plant finishes (0 = until the finished reference)", 0, 2**62),
    "rt_priority": Spec("realtime: SCHED_FIFO priority of the period thread (0 = off)", 0, 99),
    "rt_cpu": Spec("realtime: the CPU the period thread is pinned to (-1 = off)", -1, 4095),
    "rt_lock_memory": Spec("realtime: mlockall where the OS allows it (bool)"),
    "rt_spin_us": Spec("realtime: us spun on the clock at the end of each period", 0.0, 1.0e5),
    "rt_warmup_s": Spec("realtime: s of first steps at the pace of the answers, before the period and the "
                        "watchdog", 0.0, 600.0),
    # cycle_node
    "cycle": Spec("a built-in cycle name or a CSV file (time_s, speed_kmh|speed_mps|speed_mph)"),
    "duration_s": Spec("s of the cycle run (0 = the whole cycle)", 0.0, 1.0e7),
    "lookahead": Spec("steps of reference published ahead of the plant state", 0, 10000),
    # driver_node
    "driver_variant": Spec("the fuzzy driver", choices="ours | thesis | a registered driver"),
    # hst_ctrl_node
    "strategy": Spec("the displacement strategy (a built-in, a plugin or path/to/file.py:Class)"),
    "regeneration": Spec("regenerative braking into the accumulator and launch assist (bool)"),
    "coast_policy": Spec("what the controller does while coasting; \"\" = the strategy's own",
                         choices="hold | destroke | freewheel | \"\""),
    # recorder_node
    "output": Spec("the rosbag2 directory the recorder writes"),
    "topics": Spec("the topics recorded (string array)"),
    "drain_idle_s": Spec("s without a message that end the recorder's drain at shutdown; applied at runtime",
                         0.0, 600.0, runtime="drain_idle_s"),
    "drain_max_s": Spec("s the recorder's drain at shutdown may take at most; applied at runtime",
                        0.0, 3600.0, runtime="drain_max_s"),
    "chunk_bytes": Spec("bytes of an MCAP chunk before it is closed", 1, 2**31 - 1),
    "chunk_period_s": Spec("s of messages in an MCAP chunk before it is closed", 0.0, 1.0e6),
    "compression": Spec("MCAP chunk compression", choices="zstd | lz4 | none"),
    "live_port": Spec("the live view's TCP port (-1 = off, 0 = any free port)", -1, 65535),
    "live_host": Spec("the address the live view listens on (127.0.0.1: this machine only)"),
    # gateway_node (the plant over CAN)
    "can_interface": Spec("the python-can interface", choices="virtual | socketcan | tcp"),
    "can_channel": Spec("the CAN channel (can0, HOST:PORT, a virtual bus name)"),
    "can_dbc": Spec("the DBC file of the bench protocol (\"\" = the shipped one)"),
    "can_answer_window": Spec("fraction of a period the bench's state frame may take", 0.05, 1.0),
    "can_resend_s": Spec("s without an answer before a command frame is sent again", 0.0, 60.0),
    "can_log": Spec("a trace of every CAN frame, FILE.blf|.asc|.log (\"\" = none)"),
    "can_simulated_bench": Spec("start the simulated bench on the virtual bus (bool)"),
    # fmu_node (an FMU as the plant)
    "fmu_path": Spec("the FMI 2.0 co-simulation FMU put in the plant's place"),
    "fmu_map": Spec("the YAML naming the FMU's variables of the plant contract (\"\" = the bench's own names)"),
}

#: prefixes of the discovery-gate counts (one parameter per topic)
PREFIX_SPECS: dict[str, Spec] = {
    "expected_subscribers.": Spec("subscriptions the publisher of this topic waits for before its first "
                                  "message (count)", 0, 1000),
    "expected_publishers.": Spec("publishers of this topic the node waits for before its first step (count)", 0, 1000),
}


def spec_of(name: str) -> Spec | None:
    """The spec of parameter ``name`` (None: not in the table)."""
    spec = SPECS.get(name)
    if spec is not None:
        return spec
    for prefix, spec in PREFIX_SPECS.items():
        if name.startswith(prefix):
            return spec
    return None


def range_text(spec: Spec) -> str:
    return f"{spec.low:g}..{spec.high:g}"


def descriptor(name: str, default):
    """The rcl_interfaces ParameterDescriptor of ``name`` (its default gives the type)."""
    spec = spec_of(name)
    if spec is None:  # a parameter added without a spec: read-only (tests/test_node_descriptors.py asks for one)
        return ParameterDescriptor(name=name, description="(no spec in hhbus_node_shell.parameters)", read_only=True)
    d = ParameterDescriptor(name=name, description=spec.description, read_only=spec.read_only)
    constraints = [spec.choices] if spec.choices else []
    if not spec.read_only:
        constraints.append("applied at runtime")
    if spec.low is not None and not isinstance(default, bool):
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                         step=0.0)]
    d.additional_constraints = "; ".join(constraints)
    return d


def check_runtime(name: str, value) -> str:
    """"" when a runtime change of ``name`` to ``value`` may be applied, else the reason it is refused."""
    spec = spec_of(name)
    if spec is None or spec.read_only:
        return (f"parameter {name!r} is read once when the node is built; it takes effect in a new run "
                "(./hhbus run ...), not at runtime")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"parameter {name!r}: {value!r} is not a number"
    if spec.low is not None and not spec.low <= float(value) <= spec.high:
        return f"parameter {name!r}: {value:g} is outside {range_text(spec)}"
    return ""
