"""The graph launcher behind ``./hhbus run`` (there is no ``ros2 launch`` in the wheels).

``launch(config)``:
1. validates everything first (rate 10..2000 Hz, mode, strategy, driver, the data directory, the
   cycle loads) - nothing is started or written on a bad argument;
2. writes one ROS parameter YAML per node into ``<out>.tmp-<pid>/params/`` and starts every node
   as its own process (``python -m <module> --ros-args --params-file ...``; the environment of
   tools/env.sh is inherited, so ros_wheels_bootstrapper does not re-exec and pids stay put),
   logs in ``logs/<node>.log``; the recorder first, the plant last;
3. each node holds its first publication until its publishers have matched the subscriptions
   the launcher told it to expect (hhbus_node_shell.DiscoveryGate); a probe node in the
   launcher follows the plant state (raw, only step and time are read) for the progress bar
   (simulated time, real-time factor) on stderr and /diagnostics for error reports;
4. ends when the plant has finished (its process exits 0, or without a local plant when state N
   arrives), stops the nodes (SIGINT, then SIGTERM, then SIGKILL, with timeouts), waits until the
   recorder reports every message the publishers counted, stops the recorder (which closes the
   bag), recovers the bag if the recorder died, computes summary.json from the bag and draws the
   plots, then renames the temporary directory to ``out``.

The parts: hhbus_bringup.graph_parameters (the graph as data: nodes, wiring, each node's
parameter file), hhbus_bringup.processes (environment, start, stop), hhbus_bringup.probe (progress
bar, the probe node), hhbus_bringup.run_summary (summary.json from the bag); here the sequence.

A node that dies, a lockstep timeout or a realtime stale-command fault ends the run non-zero with
a message naming the node; the bag of what happened before is kept. SIGINT/SIGTERM to the
launcher does the same stop sequence (exit 130/143).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import yaml

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError, HhbusError
from hhbus_common.files import write_json_atomic
from hhbus_common.realtime import loop_cpu, pin_process_threads, raise_process_threads

from hhbus_bringup.graph_parameters import (COMPOSED_PLANTS, NODES, OPTIONAL_NODES, PLANT_MODULES, ROS_NAMES,
                                            node_module,
                                            node_parameters)
from hhbus_bringup.domains import join_domain, lease_domain, validate_domain_id
from hhbus_bringup.lifecycle import bring_up
from hhbus_bringup.network import dds_environment, interface_address
from hhbus_bringup.processes import REALTIME_NICE, Process, child_environment, raise_priority
from hhbus_driver.registry import drivers
from hhbus_hst_ctrl.registry import strategies
from hhbus_hst_ctrl.power_split_strategy import PowerSplitStrategy
from hhbus_hst_ctrl.strategies import COAST_POLICIES
from hhbus_driver.cycles import load_cycle
from hhbus_plant.params import PLANT_MODELS

MODES = ("lockstep", "realtime")
LIFECYCLES = ("launcher", "self")  # who drives the nodes' configure and activate (docs/ros_conventions.md)
MAX_RATE_HZ = 2000.0  # the nodes' limit too (hhbus_node_shell.graph_node.MAX_RATE_HZ; issue 29: a HIL rig's 1-2 kHz)
PROCESS_FORMS = ("composed", "separate")
PUBLISHERS = ("plant", "cycle", "driver", "hst_ctrl")  # stopped before the recorder
LEADS = ("plant", "graph")  # the process whose exit 0 ends the run: the plant's, or the composed graph's
EXIT_NODE_FAILED = 1
EXIT_INTERRUPTED = {signal.SIGINT: 130, signal.SIGTERM: 143}


@dataclass
class RunConfig:
    cycle: str = "bogota_urban"
    strategy: str = "fuzzy"
    driver_variant: str = "ours"     # ours | thesis (the thesis' driver: fig 7.11 alone, eq. 7.1, no look-ahead)
    regeneration: bool = False       # valve modes: regenerative braking + launch assist (docs/regeneration.md)
    coast_policy: str = ""           # hold | destroke | freewheel; "" = the strategy's own (hhbus_hst_ctrl.strategies)
    mode: str = "lockstep"
    rate_hz: float = 100.0
    out: str | None = None
    without: tuple[str, ...] = ()
    duration_s: float = 0.0          # 0 = the whole cycle
    step_timeout_s: float = 5.0      # lockstep: wall seconds a command may take
    stale_periods: float = 2.0       # realtime watchdog
    qos_deadline_periods: float = 3.0  # realtime: the DDS deadline / liveliness of the node topics (0 = off)
    executor: str = "events"
    maps_dir: str = ""
    plant_model: str = ""            # dynamic | quasi_static; "" = maps/dynamics.yaml's plant.model
    discovery_timeout_s: float = 60.0
    progress: bool = True
    node_params: dict = field(default_factory=dict)  # {node: {param: value}} extra overrides
    plots: bool = True
    optimize: bool = False           # start the nodes with python -O (measured: no gain)
    domain: int | None = None        # join this known ROS domain; None = lease one of the run's own
    processes: str = ""              # composed | separate; "" = composed, separate with --without
    plant: str = "model"             # model (hhbus_plant.plant_node) | can (the bench over CAN, docs/can_bench.md)
    network: str = ""                # "" = every socket on 127.0.0.1; ADDR|SUBNET|IFACE: DDS on that interface too (hhbus_bringup.network)
    lifecycle: str = "launcher"      # launcher: configure/activate over change_state (hhbus_bringup.lifecycle) | self


class StrangerError(HhbusError):
    """A node of the run found endpoints its graph does not have (another graph, a stray node)."""


@dataclass
class RunResult:
    code: int
    out: Path | None
    message: str
    summary: dict | None = None


def validate(cfg: RunConfig):
    """Check every argument before anything starts; returns the (truncated) cycle."""
    try:
        rate = float(cfg.rate_hz)
    except (TypeError, ValueError):
        raise ArgumentError(f"argument --rate: {cfg.rate_hz!r} is not a number") from None
    if not math.isfinite(rate) or not 10.0 <= rate <= MAX_RATE_HZ:
        raise ArgumentError(f"argument --rate: {rate:g} Hz is outside 10..{MAX_RATE_HZ:g} Hz")
    # the registries (hhbus_hst_ctrl.registry, hhbus_driver.registry): a built-in, an installed plugin or
    # path/to/file.py:Class, loaded here so a bad one fails before anything starts; a file spec's path
    # is made absolute for the nodes (they start in another directory)
    for label, registry, attr in (("--strategy", strategies, "strategy"), ("--driver", drivers, "driver_variant")):
        try:
            registry.get(getattr(cfg, attr))
        except ArgumentError as exc:
            raise ArgumentError(f"argument {label}: {exc}") from None
        setattr(cfg, attr, registry.canonical(getattr(cfg, attr)))
    if cfg.coast_policy and cfg.coast_policy not in COAST_POLICIES:
        raise ArgumentError(f"argument --coast-policy: unknown policy {cfg.coast_policy!r} "
                            f"(choose one of {', '.join(COAST_POLICIES)})")
    if cfg.strategy == "power_split":
        try:
            PowerSplitStrategy.check_coast_policy(cfg.coast_policy)
        except ArgumentError as exc:
            raise ArgumentError(f"argument --coast-policy: {exc}") from None
    if cfg.mode not in MODES:
        raise ArgumentError(f"argument --mode: {cfg.mode!r} is not one of {', '.join(MODES)}")
    if not (math.isfinite(float(cfg.qos_deadline_periods)) and 0.0 <= float(cfg.qos_deadline_periods) <= 1.0e6):
        raise ArgumentError(f"argument --qos-deadline-periods: {cfg.qos_deadline_periods:g} is outside 0..1e6")
    if cfg.lifecycle not in LIFECYCLES:
        raise ArgumentError(f"argument --lifecycle: {cfg.lifecycle!r} is not one of {', '.join(LIFECYCLES)}")
    for name in cfg.without:
        if name not in OPTIONAL_NODES:
            raise ArgumentError(f"argument --without: {name!r} is not one of {', '.join(OPTIONAL_NODES)}")
    if cfg.plant_model not in ("",) + PLANT_MODELS:
        raise ArgumentError(f"argument --plant-model: {cfg.plant_model!r} is not one of {', '.join(PLANT_MODELS)}")
    if cfg.executor not in ("events", "single"):
        raise ArgumentError(f"executor {cfg.executor!r} is not 'events' or 'single'")
    if cfg.domain is not None:
        validate_domain_id(cfg.domain)
    if cfg.processes not in ("",) + PROCESS_FORMS:
        raise ArgumentError(f"argument --processes: {cfg.processes!r} is not one of {', '.join(PROCESS_FORMS)}")
    if cfg.processes == "composed" and "plant" in cfg.without:
        raise ArgumentError("argument --processes: composed runs a graph with its own plant "
                            "(--without plant keeps one process per node)")
    if cfg.plant not in PLANT_MODULES:
        raise ArgumentError(f"argument --plant: {cfg.plant!r} is not one of {', '.join(PLANT_MODULES)}")
    if cfg.plant != "model" and "plant" in cfg.without:
        raise ArgumentError(f"argument --plant: {cfg.plant} starts a plant; --without plant starts none")
    if cfg.plant == "can":
        # the bench link's limit (docs/can_bench.md): six frames per step fill CAN FD at 463 steps/s;
        # a faster rate is refused here, before anything starts, rather than by the gateway at start
        from hhbus_can_bench.protocol import DEFAULT_DBC, BenchProtocol  # deferred: cantools (CLI startup)
        try:
            BenchProtocol(str((cfg.node_params.get("plant") or {}).get("can_dbc") or DEFAULT_DBC)).check_rate(rate)
        except HhbusError as exc:
            raise ArgumentError(f"argument --rate: over CAN (--plant can): {exc}") from None
    if cfg.out is not None and Path(cfg.out).exists():
        raise ArgumentError(f"argument --out: {cfg.out} exists already (choose a new directory)")
    if cfg.network:
        interface_address(cfg.network)  # raises ArgumentError naming what matched no interface
    DataDirectory.resolve(cfg.maps_dir)  # raises ParameterError naming a missing directory or file
    cycle = load_cycle(cfg.cycle, dt=1.0 / rate)  # raises CycleError naming file and line
    return cycle.head(float(cfg.duration_s))  # what the cycle node runs (cycle_node.truncate_cycle)


def process_form(cfg: RunConfig) -> str:
    """composed (every node in one process, one executor) or separate (a process per node)."""
    if cfg.processes:
        return cfg.processes
    return "composed" if not cfg.without else "separate"  # --without: separate (issue 29: realtime composed too)


def default_out_dir() -> Path:
    root = Path(os.environ.get("HHBUS_ROOT", Path.cwd()))
    return root / "runs" / datetime.now().strftime("%Y%m%d-%H%M%S")


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _yaml(data) -> str:
    return yaml.safe_dump(data, sort_keys=True)


COMPOSED = "graph"  # the process name of a composed graph (hhbus_bringup.composed_graph)


def _start_nodes(cfg: RunConfig, nodes: set[str], work: Path, lease) -> dict:
    """Write each node's parameter file and start it (the recorder first, the plant last), each
    in its own process or all composed in one; every process in the run's domain, holding its
    lease (the domain stays taken while any of them lives)."""
    env = child_environment({"ROS_DOMAIN_ID": str(lease.domain_id)})
    python = [sys.executable, *(["-O"] if cfg.optimize else [])]  # -O: no rosidl setter asserts
    ordered = [n for n in NODES if n in nodes]
    files = {}
    for name in ordered:
        files[name] = work / "params" / f"{name}.yaml"
        files[name].write_text(_yaml(node_parameters(cfg, name, work, nodes)))
    procs = {}
    if process_form(cfg) == "composed":
        # realtime: the recorder (not in the loop) in a process of its own, so its writing never
        # holds the loop's GIL (issue 29, docs/realtime.md)
        alone = ["recorder"] if cfg.mode == "realtime" and "recorder" in ordered else []
        for name in alone:
            argv = [*python, "-m", node_module(cfg, name), "--ros-args", "--params-file", str(files[name])]
            procs[name] = Process(name, argv, work / "logs" / f"{name}.log", env, pass_fds=(lease.fd,))
        lead_first = ["plant"] + [n for n in ordered if n != "plant" and n not in alone]
        composed = [COMPOSED_PLANTS[cfg.plant] if n == "plant" else n for n in lead_first]
        argv = [*python, "-m", "hhbus_bringup.composed_graph", ",".join(composed), "--ros-args"]
        for name in lead_first:
            argv += ["--params-file", str(files[name])]
        preexec = raise_priority(REALTIME_NICE) if cfg.mode == "realtime" else None
        procs[COMPOSED] = Process(COMPOSED, argv, work / "logs" / f"{COMPOSED}.log", env, preexec,
                                  pass_fds=(lease.fd,))
        pids = {ROS_NAMES[n]: procs[n if n in alone else COMPOSED].pid for n in ordered}
    else:
        for name in ordered:
            argv = [*python, "-m", node_module(cfg, name), "--ros-args", "--params-file", str(files[name])]
            preexec = raise_priority(REALTIME_NICE) if cfg.mode == "realtime" and name != "recorder" else None
            procs[name] = Process(name, argv, work / "logs" / f"{name}.log", env, preexec, pass_fds=(lease.fd,))
        pids = {ROS_NAMES[n]: p.pid for n, p in procs.items()}
    write_json_atomic(work / "pids.json", {**pids, "ros_domain_id": lease.domain_id})
    return procs


def _process_label(p) -> str:
    return "the composed graph" if p.name == COMPOSED else f"node {ROS_NAMES[p.name]}"


def _refusal(p) -> str | None:
    """The stranger message of a process that ended with EXIT_STRANGER before the first step."""
    from hhbus_node_shell.graph_node import EXIT_STRANGER  # deferred: rclpy (CLI startup)
    if p.poll() != EXIT_STRANGER:
        return None
    lines = [ln for ln in p.tail(40).splitlines() if "unexpected endpoints" in ln]
    return lines[-1].split("]: ", 1)[-1] if lines else None


#: realtime, separate processes: SCHED_FIFO of every thread of the cycle, driver and controller
#: processes once the graph runs (the plant's period thread: 80, its other threads 79-78)
HANDSHAKE_PRIORITY = 70


def _raise_handshake_nodes(procs: dict) -> None:
    """Realtime with a process per node: the nodes that answer the plant get SCHED_FIFO once the run
    has started (after discovery, whose waits would compete with it), where the OS allows it
    (hhbus_common.realtime.raise_process_threads; docs/realtime.md)."""
    for name in ("cycle", "driver", "hst_ctrl"):
        if name in procs and procs[name].poll() is None:
            raise_process_threads(HANDSHAKE_PRIORITY, procs[name].pid)
            # on the plant's CPU (its rt_cpu default): the whole loop freezes together, see pin_process_threads
            pin_process_threads(loop_cpu(-1), procs[name].pid)


def _supervise(cfg: RunConfig, procs: dict, probe, n_steps: int, duration: float, stop_signal: list,
               wall_start: float) -> tuple[int, str, bool, float]:
    """Follow the run until the plant is done, a node fails, discovery times out or a signal
    comes; returns (code, message, plant_done, wall seconds since the first state)."""
    from hhbus_bringup.probe import Progress  # deferred: rclpy in the probe (CLI startup)

    progress = Progress(duration, cfg.progress)
    code, message, plant_done = 0, "", False
    last_progress_wall = time.monotonic()
    raise_nodes = cfg.mode == "realtime" and process_form(cfg) == "separate"
    while True:
        probe.spin(0.05)
        now = time.monotonic()
        if raise_nodes and probe.first_state_wall is not None:
            raise_nodes = False
            _raise_handshake_nodes(procs)
        if probe.first_state_wall is not None and probe.step < n_steps:
            progress.update(probe.sim_time, now - probe.first_state_wall)
            last_progress_wall = now
        if stop_signal:
            code = EXIT_INTERRUPTED.get(stop_signal[0], 130)
            message = f"interrupted by {signal.Signals(stop_signal[0]).name}: nodes stopped, bag finalised"
            break
        failed = [p for p in procs.values() if p.poll() is not None and not (p.name in LEADS and p.poll() == 0)]
        if failed:
            p = failed[0]
            # a gate refuses only before it opens, so before the graph's first whole step (the
            # plant may have sent state 0 already): always a refusal, nothing kept
            refusal = _refusal(p)
            if refusal:
                raise StrangerError(f"{_process_label(p)} refused to start: {refusal} (the run's ROS domain "
                                    f"{os.environ.get('ROS_DOMAIN_ID', '?')}; nothing was recorded)")
            code = EXIT_NODE_FAILED
            detail = [m for _n, m in probe.errors]
            message = f"{_process_label(p)} ({p.describe_exit()}) ended the run" + (f": {detail[-1]}" if detail else "")
            tail = p.tail(3)
            # composed, the node's error line is followed by the other nodes' shutdown lines: keep it
            errors = [line for line in p.tail(60).splitlines() if "Error" in line or "error:" in line]
            if errors and errors[-1] not in tail:
                tail = errors[-1] + "\n" + tail
            if tail and p.poll() not in (-signal.SIGKILL,):
                message += f"\n--- last lines of {p.log_path.name}:\n{tail}"
            break
        lead = next((procs[n] for n in LEADS if n in procs), None)
        if (lead is not None and lead.poll() == 0) or (lead is None and probe.step >= n_steps):
            plant_done = True
            break
        if probe.first_state_wall is None and now - wall_start > cfg.discovery_timeout_s:
            code = EXIT_NODE_FAILED
            message = (f"no plant state within {cfg.discovery_timeout_s:g} s: discovery did not complete "
                       f"(is a plant running on ROS domain {os.environ.get('ROS_DOMAIN_ID', '0')}? "
                       "a plant elsewhere is reached with --domain N)")
            break
    # drain the probe briefly so the final state reaches the progress bar
    for _ in range(4):
        probe.spin(0.02)
    if probe.first_state_wall is not None:
        progress.update(probe.sim_time, last_progress_wall - probe.first_state_wall, force=True)
    progress.done()
    return code, message, plant_done, time.monotonic() - (probe.first_state_wall or wall_start)


def _recover(bag: Path) -> dict:
    """recover_bag of a bag its recorder did not finish; when that fails too (the disk is still full)
    the unfinished bag stays as it is, for `hhbus bag recover` once there is room (docs/faults.md)."""
    from hhbus_bringup.bag import BagError, recover_bag  # deferred: rosbags, mcap (CLI startup)
    try:
        return recover_bag(bag)
    except BagError as exc:
        return {"error": str(exc)}


def _stop_and_collect(procs: dict, probe, work: Path) -> tuple[int, dict | None]:
    """Stop the publishers, then the recorder once it holds what they sent (its counts on
    /diagnostics); rebuild the bag if the recorder died. Returns (recorder status, recovery).
    A composed graph has drained its recorder itself when its lead ended (unless the recorder
    runs in a process of its own: realtime)."""
    for name in PUBLISHERS:
        if name in procs:
            procs[name].stop()
    graph_rc = 0
    if COMPOSED in procs and "recorder" in procs:
        graph_rc = procs[COMPOSED].stop(timeouts=(15.0, 5.0, 2.0))
    elif COMPOSED in procs:
        rc = procs[COMPOSED].stop(timeouts=(15.0, 5.0, 2.0))
        bag = work / "bag"
        recovered = None
        if not (bag / "metadata.yaml").is_file() and bag.is_dir():
            recovered = _recover(bag)
        return rc, recovered
    sent: dict[str, int] = {}
    for name in PUBLISHERS:
        stats = _read_json(work / "logs" / f"{name}.stats.json") if name in procs else None
        for topic, count in (stats or {}).get("sent", {}).items():
            sent[topic] = sent.get(topic, 0) + count
    if "recorder" in procs and procs["recorder"].poll() is None:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and procs["recorder"].poll() is None:
            probe.spin(0.05)
            if all(probe.recorder_counts.get(t, 0) >= n for t, n in sent.items()):
                break
    rec_rc = procs["recorder"].stop(timeouts=(15.0, 5.0, 2.0)) if "recorder" in procs else 0
    bag = work / "bag"
    recovered = None
    if not (bag / "metadata.yaml").is_file() and bag.is_dir():
        recovered = _recover(bag)
    return rec_rc or graph_rc, recovered


def launch(cfg: RunConfig) -> RunResult:
    # deferred (CLI startup): rclpy in the probe; matplotlib and the analysis in the summary
    from hhbus_bringup.probe import Probe
    from hhbus_bringup.run_summary import write_summary

    cycle = validate(cfg)
    nodes = {n for n in NODES if n not in cfg.without}
    out = Path(cfg.out) if cfg.out is not None else default_out_dir()
    if out.exists():
        raise ArgumentError(f"argument --out: {out} exists already (choose a new directory)")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    (work / "params").mkdir(parents=True)
    (work / "logs").mkdir()

    stop_signal: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _f: stop_signal.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    procs: dict = {}
    probe = None
    lease = None
    saved_env: dict = {}
    wall_start = time.monotonic()
    try:
        # a domain of the run's own (isolated), or the known one it joins (a bench, --without plant)
        lease = join_domain(cfg.domain) if cfg.domain is not None else lease_domain()
        os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)  # for messages; the probe is told directly
        # who can reach the graph (issue 30): the DDS profile of the launcher's probe and every node
        dds_env = dds_environment(work, cfg.network)
        saved_env = {k: os.environ.get(k) for k in dds_env}
        os.environ.update(dds_env)
        # with a local plant the progress comes from its 1 Hz /diagnostics (step, simulated time):
        # following every state would add a callback per step to the lockstep critical path
        probe = Probe(follow_state="plant" not in nodes, domain_id=lease.domain_id)
        procs = _start_nodes(cfg, nodes, work, lease)
        if cfg.lifecycle == "launcher":
            # configure, then activate, every node over its change_state service (a node process that
            # ends meanwhile, or a signal, is left to _supervise, which names it)
            timings = bring_up(probe.node, probe.spin, [ROS_NAMES[n] for n in NODES if n in nodes],
                               cfg.discovery_timeout_s, work / "logs",
                               lambda: bool(stop_signal) or any(p.poll() is not None for p in procs.values()))
            if timings is not None:
                write_json_atomic(work / "logs" / "lifecycle.json", {"driven_by": "launcher", "seconds": timings})
        code, message, plant_done, wall = _supervise(cfg, procs, probe, len(cycle), cycle.duration,
                                                     stop_signal, wall_start)
        rec_rc, recovered = _stop_and_collect(procs, probe, work)
        if recovered and recovered.get("error"):  # the bag could not be rebuilt here (disk full)
            code = code or EXIT_NODE_FAILED
            message = ((f"{message}; " if message else "") + recovered["error"]).replace(str(work), str(out))
        if rec_rc != 0 and code == 0:
            code = EXIT_NODE_FAILED
            rec = procs.get("recorder", procs.get(COMPOSED))
            message = f"{_process_label(rec)} ({rec.describe_exit()}) ended the run"
        if plant_done and "plant" in procs:
            prc = procs["plant"].popen.returncode
            if prc != 0 and code == 0:
                code, message = EXIT_NODE_FAILED, f"node plant_node (exit status {prc}) ended the run"
        summary = None
        if (work / "bag" / "metadata.yaml").is_file():
            try:
                summary = write_summary(work / "bag", work, cfg, wall, code, message, recovered, plots=cfg.plots,
                                        extra={"ros_domain_id": lease.domain_id, "ros_domain_joined": lease.joined,
                                               "processes": process_form(cfg),
                                               # cold start (issue 15): launch() to the first state, and
                                               # launch() on the wall clock (a caller adds its own start)
                                               "first_step_wall_s": (None if probe.first_state_wall is None
                                                                     else probe.first_state_wall - wall_start),
                                               "launch_unix_s": time.time() - (time.monotonic() - wall_start),
                                               "strangers": _strangers(work),
                                               "dds_network": cfg.network or "loopback"})
            except HhbusError:
                if code == 0:
                    raise
                # a run that failed before its first state (a node refused its parameters): the
                # failure is the news, not the empty bag
        os.replace(work, out)
        return RunResult(code, out, message or f"run complete: {out}", summary)
    except BaseException:
        for p in procs.values():
            if p.poll() is None:
                p.stop(timeouts=(2.0, 2.0, 1.0))
        if not os.environ.get("HHBUS_KEEP_TMP"):
            shutil.rmtree(work, ignore_errors=True)
        raise
    finally:
        if probe is not None:
            probe.close()
        if lease is not None:
            lease.release()
        for k, v in saved_env.items():  # the DDS profile of this run (--network) was for it alone
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
        for s, h in previous.items():
            signal.signal(s, h)


def _strangers(work: Path) -> dict:
    """Endpoints that joined the graph after its gates opened, per topic, as the nodes saw them."""
    out: dict[str, list[str]] = {}
    for f in sorted((work / "logs").glob("*.stats.json")):
        for topic, endpoints in ((_read_json(f) or {}).get("strangers") or {}).items():
            seen = out.setdefault(topic, [])
            seen.extend(e for e in endpoints if e not in seen)
    return out
