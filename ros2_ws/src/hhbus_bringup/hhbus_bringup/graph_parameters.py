"""The graph a run starts, as data: its nodes, who subscribes what, and each node's ROS parameters.

No rclpy here. A node's defaults live in one place, its own ``declare`` calls; config/<node>.yaml
is checked against them (tests/test_node_parameters.py) and the launcher writes only what a run
decides (rate, mode, cycle, strategy, driver variant, data directory, output) and the
discovery-gate counts, which it derives from :data:`SUBSCRIBES` (checked against the nodes'
``create_subscription`` calls).
"""
from __future__ import annotations

from pathlib import Path

NODES = ("recorder", "cycle", "driver", "hst_ctrl", "plant")  # start order: the recorder first, the plant last
OPTIONAL_NODES = ("plant", "cycle", "driver", "hst_ctrl")
# s every gate of a run on a joined domain (--domain N) stays shut after its node started, so DDS has
# discovered the participants already there: a participant that does not answer our announcements
# is found at its own next periodic announcement, every 3 s in Fast DDS (measured here: 0.1-3.0 s)
DISCOVERY_WINDOW_S = 4.0
MODULES = {
    "recorder": "hhbus_bringup.recorder_node",
    "cycle": "hhbus_driver.cycle_node",
    "driver": "hhbus_driver.driver_node",
    "hst_ctrl": "hhbus_hst_ctrl.hst_ctrl_node",
    "plant": "hhbus_plant.plant_node",
}
#: the plant's implementations (``./hhbus run --plant``): the model, the gateway to a bench over CAN, or
#: an FMI 2.0 co-simulation FMU (``--plant fmu:FILE.fmu``, docs/fmu.md)
PLANT_MODULES = {"model": MODULES["plant"], "can": "hhbus_can_bench.gateway_node", "fmu": "hhbus_plant.fmu_node"}
#: the plant's node key in a composed graph (hhbus_bringup.composed_graph.NODE_CLASSES), per ``--plant``
COMPOSED_PLANTS = {"model": "plant", "can": "can_gateway", "fmu": "fmu_plant"}
ROS_NAMES = {"recorder": "recorder_node", "cycle": "cycle_node", "driver": "driver_node",
             "hst_ctrl": "hst_ctrl_node", "plant": "plant_node"}

#: topics (hhbus_node_shell.topics keys) each node subscribes itself (not counting the /clock
#: subscription rclpy makes for use_sim_time)
SUBSCRIBES = {
    "recorder": ("reference", "state", "driver", "hst", "clock", "diagnostics"),
    "cycle": ("state",),
    "driver": ("reference", "state"),
    "hst_ctrl": ("state",),
    "plant": ("reference", "driver", "hst"),
}
#: topics whose first publication each node holds until the subscribers matched (gate parameter
#: ``expected_subscribers.<topic>``); every node but the recorder also gates /diagnostics
GATED = {"cycle": ("reference",), "driver": ("driver",), "hst_ctrl": ("hst",), "plant": ("clock", "state")}
#: the command topics the plant waits for a publisher of (``expected_publishers.<topic>``)
PLANT_INPUTS = {"reference": "cycle", "driver": "driver", "hst": "hst_ctrl"}
#: what the launcher's probe subscribes: /diagnostics always, the state only without a local plant
PROBE_SUBSCRIBES = ("diagnostics",)


def node_module(cfg, node: str) -> str:
    """The module a node of run ``cfg`` runs (the plant's per ``cfg.plant``)."""
    return PLANT_MODULES[cfg.plant] if node == "plant" else MODULES[node]


def uses_sim_time(node: str, mode: str) -> bool:
    """No node of a run follows /clock (issue 15): in lockstep the plant is the time master and every
    other node takes time from the stamps of the messages it answers (the state's, the cycle's step
    index), so none needs a clock of its own; the plant still publishes /clock and the recorder
    records it (replay republishes it for nodes under test with use_sim_time). A /clock subscription
    per node cost a third of the lockstep skeleton's rate (issue 15's table, bench/graph.py)."""
    return False


def subscriber_count(topic: str, nodes: set[str], mode: str, probe: bool) -> int:
    """Subscriptions of `topic` in a graph of `nodes` (+ the launcher's probe). A plant always
    answers (ours, or a bench's with --without plant), so its subscriptions always count. /clock
    counts the subscription rclpy makes for use_sim_time too: the gate's stranger check needs the
    exact number (see :func:`publisher_count`)."""
    graph = set(nodes) | {"plant"}  # realtime: the plant keeps its /clock publisher (unused), the recorder its subscription
    count = sum(1 for node in graph if topic in SUBSCRIBES[node])
    if topic == "clock":
        count += sum(1 for node in nodes if uses_sim_time(node, mode))
    if probe:
        count += topic in PROBE_SUBSCRIBES or (topic == "state" and "plant" not in nodes)
    return count


#: who publishes each topic (every node publishes /diagnostics)
PUBLISHES = {"reference": ("cycle",), "state": ("plant",), "driver": ("driver",), "hst": ("hst_ctrl",),
             "clock": ("plant",), "diagnostics": NODES}


def publisher_count(topic: str, nodes: set[str], mode: str) -> int:
    """Publishers of `topic` in a graph of `nodes` (the recorder's gate checks them)."""
    return sum(1 for node in PUBLISHES[topic] if node in nodes)


def gate_parameters(node: str, nodes: set[str], mode: str, probe: bool = True) -> dict:
    """The discovery-gate parameters of `node` (expected_subscribers, the plant's
    expected_publishers) in a graph of `nodes`, with or without the launcher's probe."""
    if node == "recorder":  # its /diagnostics (itself and the probe listen); its inputs' publishers
        return {"expected_subscribers": {"diagnostics": subscriber_count("diagnostics", nodes, mode, probe)},
                "expected_publishers": {t: publisher_count(t, nodes, mode) for t in SUBSCRIBES["recorder"]}}
    topics = GATED[node] + ("diagnostics",)
    out = {"expected_subscribers": {t: subscriber_count(t, nodes, mode, probe) for t in topics}}
    if node == "plant":
        out["expected_publishers"] = {t: int(source in nodes) for t, source in PLANT_INPUTS.items()}
    return out


def node_parameters(cfg, node: str, workdir: Path, nodes: set[str]) -> dict:
    """The ROS parameter file of `node` for run `cfg` (a launcher.RunConfig): what the run decides;
    everything else keeps the node's declared default."""
    p: dict = {"use_sim_time": uses_sim_time(node, cfg.mode), "executor": cfg.executor,
               "stats_file": str(workdir / "logs" / f"{node}.stats.json"),
               # the whole graph is ours: more endpoints than it has is a stranger (issue 19); with
               # --without the other side's node count is unknown, so strangers are watched only
               "refuse_strangers": not cfg.without,
               # a joined domain may hold participants from before the run: the gates wait until
               # DDS has discovered them (a leased domain was empty when it was leased)
               "discovery_window_s": DISCOVERY_WINDOW_S if cfg.domain is not None and not cfg.without else 0.0}
    p.update(gate_parameters(node, nodes, cfg.mode))
    # the launcher drives configure and activate over change_state (hhbus_bringup.lifecycle)
    p["lifecycle_managed"] = getattr(cfg, "lifecycle", "launcher") == "launcher"
    if node != "recorder":
        p["rate_hz"] = float(cfg.rate_hz)
    if node in ("plant", "driver", "hst_ctrl"):
        p["maps_dir"] = str(cfg.maps_dir)
    if node != "recorder" and cfg.mode == "realtime" and not cfg.without:
        # the DDS watchdog (docs/realtime.md): every node of the graph requests and offers the same
        # deadline; with --without the other side's nodes keep theirs (0: none), and a reader that
        # requested a deadline would not match a writer that offers none
        p["qos_deadline_periods"] = float(cfg.qos_deadline_periods)
    if node == "plant":
        p.update({"mode": cfg.mode, "step_timeout_s": float(cfg.step_timeout_s), "plant_model": str(cfg.plant_model),
                  "stale_periods": float(cfg.stale_periods), "exit_on_finish": True})
    elif node == "cycle":
        p.update({"mode": cfg.mode, "cycle": str(cfg.cycle), "duration_s": float(cfg.duration_s)})
    elif node == "driver":
        p["driver_variant"] = str(cfg.driver_variant)
    elif node == "hst_ctrl":
        p.update({"strategy": cfg.strategy, "regeneration": bool(cfg.regeneration), "coast_policy": str(cfg.coast_policy)})
    elif node == "recorder":
        p["output"] = str(workdir / "bag")
    p.update(cfg.node_params.get(node, {}))
    return {ROS_NAMES[node]: {"ros__parameters": p}}
