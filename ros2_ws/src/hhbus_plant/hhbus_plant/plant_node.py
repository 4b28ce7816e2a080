"""plant_node: the vehicle + HST plant on the graph (time master in lockstep mode).

Thin shell over the plant ``hhbus_plant.transmissions.make_transmission_plant`` picks (parameter
``transmission``: hst | power_split | electric; for the HST ``plant_model``: dynamic | quasi_static,
"" = maps/dynamics.yaml's plant.model);
docs/plant_contract.md is the contract it implements:

lockstep (default)
    publishes /clock t_k then PlantState k; steps k -> k+1 only when CycleReference k,
    DriverCommand k and HstCommand k have all arrived (matched by ``step``); if they do not
    arrive within ``step_timeout_s`` (wall) it reports the missing ones on /diagnostics and
    exits with status 3. After stepping with the reference flagged ``finished`` it publishes the
    final state and exits 0.
realtime
    a thread of its own steps the plant every period of ``rate_hz`` (monotonic clock: a sleep,
    then a spin of ``rt_spin_us`` to the deadline; SCHED_FIFO ``rt_priority``, mlockall and the
    CPU ``rt_cpu`` where the OS allows them: hhbus_common.realtime, docs/realtime.md) with the last
    command received (zero-order hold). A command older than ``stale_periods`` periods puts the plant in its safe
    state (accelerator 0, brake ``safe_brake_pedal``, displacements held), reported on
    /diagnostics; the fault is latched and the node exits with status 4 after
    ``fault_exit_after_s``. With ``qos_deadline_periods`` (./hhbus run sets it in realtime) the
    command topics also carry a DDS deadline and AUTOMATIC liveliness of that many periods: a missed
    deadline or a lost liveliness of a command stream that has not answered the current state is
    the same safe state (``Realtime._check_qos``). Period error p50/p99/max, missed deadlines, late commands, overruns
    and the command latency (state k published -> each command answering it at the plant) are
    published on /diagnostics at 1 Hz.

The two clocks are two policies (``Lockstep``, ``Realtime``) behind one node: the node owns the
plant, the topics, the state publication, the safe state (``fault``, the held displacement) and the
diagnostics; the policy decides when to step and with which commands. The policies step through
``PlantNode._step_once`` (lockstep) and ``PlantNode._tick`` (realtime), so a subclass (the CAN
gateway) can wrap one step. ``safe_commands`` builds the safe state's commands. Messages go in
and out as CDR bytes through ``hhbus_node_shell.cdr`` (``SampleCodec``, raw subscriptions): the
policies see samples.
"""
from __future__ import annotations

import math
import sys
import threading
import time
import traceback

from hhbus_msgs.msg import CycleReference, DriverCommand, HstCommand, PlantState
from rosgraph_msgs.msg import Clock as ClockMsg

from hhbus_node_shell.cdr import SampleCodec, cdr_stamp_ns, clock_cdr
from hhbus_node_shell.conversions import stamp_of, step_stamp_ns, time_of_ns
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node, steady_clock
from hhbus_node_shell.qos import graph_qos
from hhbus_node_shell.topics import TOPIC_CLOCK, TOPIC_DRIVER, TOPIC_HST, TOPIC_REFERENCE, TOPIC_STATE
from hhbus_common.data_directory import DataDirectory
from hhbus_common.realtime import (Histogram, apply_realtime_settings, loop_cpu, pin_process_threads,
                                   raise_process_threads, wait_until)
from hhbus_common.signals import (
    VALVE_MODE_DRIVE, CycleReferenceSample, DriverCommandSample, HstCommandSample, PlantStateSample,
)
from hhbus_plant.params import load_parameters
from hhbus_plant.transmissions import TRANSMISSIONS, make_transmission_plant

EXIT_TIMEOUT = 3
EXIT_STALE = 4
EXIT_INTRUDER = 5  # realtime: a stranger published on a command topic after the gates opened
#: the topics whose publishers move the plant: a late stranger there is a fault in realtime (issue 30)
COMMAND_TOPICS = (TOPIC_REFERENCE, TOPIC_DRIVER, TOPIC_HST)
#: realtime, the DDS watchdog (qos_deadline_periods): each command stream and its topic
COMMAND_STREAMS = (("reference", TOPIC_REFERENCE), ("driver", TOPIC_DRIVER), ("hst", TOPIC_HST))
#: how the faults of the DDS watchdog begin (the others: a stale stream's name, "stranger on ...")
QOS_FAULTS = ("deadline missed", "liveliness lost")
RESEND_AFTER_S = 1.0  # wall s without a command before the current state is published again
GIL_SWITCH_INTERVAL_S = 50e-6  # realtime: sys.setswitchinterval (docs/realtime.md)
LATE_TICK_PERIODS = 0.5  # realtime: a tick later than this is a missed deadline, the step waits for the next period


def safe_commands(step: int, held_displacement: tuple[float, float],
                  brake_pedal: float) -> tuple[DriverCommandSample, HstCommandSample]:
    """The safe state's commands for step `step` (docs/plant_contract.md): no tractive demand,
    friction brake `brake_pedal`, displacements held, drive mode."""
    driver = DriverCommandSample(step=step, accelerator_pedal=0.0, brake_pedal=brake_pedal,
                                 pedal_compression=-brake_pedal)
    hst = HstCommandSample(step=step, motor_displacement_fraction=held_displacement[0],
                           pump_displacement_fraction=held_displacement[1],
                           reference_emotor_speed=float("nan"), valve_mode=VALVE_MODE_DRIVE)
    return driver, hst


class PlantNode(GraphNode):
    def __init__(self):
        super().__init__("plant_node")
        self.rate_hz = self.declare_rate()
        self.mode = str(declare(self, "mode", "lockstep"))
        if self.mode not in POLICIES:
            raise ValueError(f"parameter 'mode': {self.mode!r} is not 'lockstep' or 'realtime'")
        self.dt = 1.0 / self.rate_hz
        data = DataDirectory.resolve(str(declare(self, "maps_dir", "")))  # "" = the repository's maps/
        self.step_timeout_s = float(declare(self, "step_timeout_s", 5.0))
        self.stale_periods = float(declare(self, "stale_periods", 2.0))
        self.safe_brake = float(declare(self, "safe_brake_pedal", 1.0))
        self.fault_exit_after_s = float(declare(self, "fault_exit_after_s", 1.0))
        self.exit_on_finish = bool(declare(self, "exit_on_finish", True))
        self.max_steps = int(declare(self, "max_steps", 0))
        # realtime: the period thread (hhbus_common.realtime; what each setting buys: docs/realtime.md)
        self.rt_priority = int(declare(self, "rt_priority", 80))
        self.rt_cpu = int(declare(self, "rt_cpu", -1))  # -1: the last CPU, -2: none
        self.rt_lock_memory = bool(declare(self, "rt_lock_memory", True))
        self.rt_spin_s = float(declare(self, "rt_spin_us", 50.0)) * 1e-6
        self.rt_warmup_s = float(declare(self, "rt_warmup_s", 0.5))
        subs = expected_counts(self, "expected_subscribers", {"clock": 0, "state": 0})
        pubs = expected_counts(self, "expected_publishers", {"reference": 1, "driver": 1, "hst": 1})

        plant_model = str(declare(self, "plant_model", ""))  # "" = the parameters' plant.model
        transmission = str(declare(self, "transmission", "hst"))  # hst | power_split | electric (issue 17)
        if transmission not in TRANSMISSIONS:
            raise ValueError(f"parameter 'transmission': {transmission!r} is not one of {', '.join(TRANSMISSIONS)}")
        self.plant = make_transmission_plant(load_parameters(data), self.dt, transmission, plant_model or None)
        self.state = self.plant.initial_state()
        self.k = int(self.state.step)

        # /clock (lockstep only) keeps the plain graph QoS: in realtime it is never published
        self.pub_clock = self.gate.add_publisher(
            self.create_publisher(ClockMsg, TOPIC_CLOCK, graph_qos()), subs["clock"])
        self.pub_state = self.gate.add_publisher(self.graph_publisher(PlantState, TOPIC_STATE), subs["state"])
        self._state_codec = SampleCodec(PlantState, PlantStateSample)
        for kind, msg_type, sample_type, topic in (
                ("reference", CycleReference, CycleReferenceSample, TOPIC_REFERENCE),
                ("driver", DriverCommand, DriverCommandSample, TOPIC_DRIVER),
                ("hst", HstCommand, HstCommandSample, TOPIC_HST)):
            self.gate.add_subscription(self.graph_subscription(
                msg_type, topic, self._receiver(kind, SampleCodec(msg_type, sample_type))), pubs[kind])

        self.finished = False
        self.running = False
        self.started_wall = None
        self.last_progress = time.monotonic()
        self.last_resend = 0.0
        self.resent = 0
        self.rejected_reported = 0
        # the safe state (realtime): latched fault, since when, the displacement it holds
        self.fault: str | None = None
        self.fault_since = None
        self.safe_since_step = None
        self.held_displacement = (float(self.state.motor_displacement_fraction),
                                  float(self.state.pump_displacement_fraction))
        self.policy = POLICIES[self.mode](self)
        self.gate.on_open(self._start)
        self.get_logger().info(f"plant_node: mode {self.mode}, {self.rate_hz:g} Hz, waiting for discovery")

    def _receiver(self, kind: str, codec: SampleCodec):
        decode = codec.decode

        def on_message(data: bytes):
            self.policy.on_command(kind, decode(data), data)
        return on_message

    # ---------------------------------------------------------------- common
    def diagnostics_stamp(self):
        return time_of_ns(self.policy.stamp_ns())

    def _publish_state(self):
        stamp_ns = self.policy.stamp_ns()
        if self.policy.publishes_clock:
            self.gate.publish(self.pub_clock, clock_cdr(stamp_ns))
        self.gate.publish(self.pub_state, self._state_codec.encode(self.state, stamp_ns))
        if self.state.rejected_commands > self.rejected_reported:
            self.rejected_reported = int(self.state.rejected_commands)
            self.publish_diagnostic("warn", f"rejected or clamped commands: {self.rejected_reported} "
                                    f"(NaN, inf or out of range) at step {self.k}",
                                    {"rejected_commands": self.rejected_reported, "step": self.k})

    def _step_once(self) -> bool:
        """Lockstep: one step if the commands of step k are all there (what the policy decides)."""
        return self.policy.step_once()

    def _tick(self) -> None:
        """Realtime: one period of the wall-clock timer."""
        self.policy.tick()

    def stop_threads(self) -> None:
        """The realtime period thread ends (the run is over) and is joined before the node goes down."""
        self.finished = True
        thread = getattr(self.policy, "thread", None)
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def step_plant(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float) -> None:
        """state k -> k+1 with these commands, then publish it."""
        self.state = self.plant.step(driver, hst, road_grade)
        self.k = int(self.state.step)
        self._publish_state()

    def _start(self):
        self.running = True
        self.started_wall = time.monotonic()
        self.last_progress = self.started_wall
        self.get_logger().info("discovery complete, publishing state 0")
        self.policy.start()

    def sim_done(self, reference_finished: bool) -> bool:
        return reference_finished or (self.max_steps > 0 and self.k >= self.max_steps)

    def resend_if_stalled(self, now: float) -> None:
        """Self-healing of the handshake: DDS discovery is asymmetric, so a reader may match a
        writer just after the writer (which already saw it matched) sent the first sample; that
        sample is then lost. While no command has come for RESEND_AFTER_S, state k (and /clock) is
        published again; every consumer takes a step once, so a duplicate changes nothing."""
        if now - max(self.last_progress, self.last_resend) > RESEND_AFTER_S:
            self.last_resend = now
            self.resent += 1
            self._publish_state()

    def fail(self, code: int, text: str, values: dict, stamp=None) -> None:
        self.publish_diagnostic("error", text, values, stamp=stamp)
        self.finished = True
        self.finish(code, text)

    def finish_run(self):
        self.finished = True
        wall = time.monotonic() - (self.started_wall or time.monotonic())
        sim = self.k * self.dt
        self.publish_diagnostic("ok", f"finished at step {self.k}", self._values(wall, sim))
        if self.exit_on_finish:
            self.finish(0, f"cycle finished at step {self.k} (t = {sim:.3f} s)")

    # ---------------------------------------------------------------- diagnostics
    def _values(self, wall: float, sim: float) -> dict:
        values = {"mode": self.mode, "rate_hz": self.rate_hz, "step": self.k, "sim_time_s": sim,
                  "wall_time_s": wall, "real_time_factor": sim / wall if wall > 0 else 0.0,
                  "rejected_commands": int(self.state.rejected_commands),
                  "limit_violations": int(self.state.limit_violations)}
        values.update(self.policy.values())
        return values

    def report_diagnostics(self):
        if not self.running:
            missing = self.gate.missing()
            self.publish_diagnostic("warn", "waiting for discovery", {"missing": missing})
            return
        wall = time.monotonic() - self.started_wall
        sim = self.k * self.dt
        fault = self.fault
        level = "error" if fault else "ok"
        message = ((f"safe state: {fault}" if fault.startswith(("stranger",) + QOS_FAULTS)
                    else f"stale command: safe state ({fault})") if fault else f"running, step {self.k}")
        self.publish_diagnostic(level, message, self._values(wall, sim))

    def stats(self) -> dict:
        out = super().stats()
        out.update({"final_step": self.k, "mode": self.mode, "resent_states": self.resent,
                    "values": self._values(time.monotonic() - (self.started_wall or time.monotonic()),
                                           self.k * self.dt)})
        return out


class Lockstep:
    """The plant is the time master: /clock t_k and state k, then step k -> k+1 when reference,
    driver and HST command k have all arrived (matched by ``step``); a step whose commands do
    not come within ``step_timeout_s`` ends the node with EXIT_TIMEOUT."""

    publishes_clock = True

    def __init__(self, node: PlantNode):
        self.node = node
        self.buffers: dict[str, dict[int, object]] = {"reference": {}, "driver": {}, "hst": {}}
        node.create_timer(0.1, self._watch, clock=steady_clock())

    def stamp_ns(self) -> int:
        return step_stamp_ns(self.node.k, self.node.dt)

    def values(self) -> dict:
        return {}

    def start(self) -> None:
        self.node._publish_state()
        self._try_step()

    def on_command(self, kind: str, sample, data: bytes = b"") -> None:
        if sample.step >= self.node.k:
            self.buffers[kind][sample.step] = sample
            self._try_step()

    def _try_step(self) -> None:
        # loop: commands of later steps may already be buffered (they arrived early)
        while self.node._step_once():
            pass

    def step_once(self) -> bool:
        node, k = self.node, self.node.k
        if node.finished or not node.running or any(k not in buf for buf in self.buffers.values()):
            return False
        ref = self.buffers["reference"].pop(k)
        node.step_plant(self.buffers["driver"].pop(k), self.buffers["hst"].pop(k), float(ref.road_grade))
        node.last_progress = time.monotonic()
        if node.sim_done(bool(ref.finished)):
            node.finish_run()
        return True

    def _watch(self) -> None:
        node = self.node
        if not node.running or node.finished:
            return  # the discovery wait is bounded by the launcher (--discovery-timeout), not here
        now = time.monotonic()
        node.resend_if_stalled(now)
        if node.step_timeout_s <= 0 or now - node.last_progress <= node.step_timeout_s:
            return
        k = node.k
        missing = [name for name, kind in (("CycleReference", "reference"), ("DriverCommand", "driver"),
                                           ("HstCommand", "hst")) if k not in self.buffers[kind]]
        text = f"lockstep timeout: no {', '.join(missing)} for step {k} within {node.step_timeout_s:g} s"
        node.fail(EXIT_TIMEOUT, text, {"step": k, "missing": missing, "timeout_s": node.step_timeout_s},
                  stamp=stamp_of(k, node.dt))


class Realtime:
    """A thread of its own steps the plant every period of ``rate_hz`` with the newest commands
    (zero-order hold): monotonic clock, a sleep then a spin of ``rt_spin_us`` to the deadline
    (hhbus_common.realtime.wait_until), SCHED_FIFO / mlockall / affinity where the OS allows them.
    The watchdog arms once every command stream delivered its first message; a command
    ``stale_periods`` steps old puts the plant in its safe state (latched), and after
    ``fault_exit_after_s`` the node ends with EXIT_STALE. Timing statistics (fixed-bin histograms,
    no allocation per step) go on /diagnostics."""

    publishes_clock = False

    def __init__(self, node: PlantNode):
        self.node = node
        self.latest: dict[str, object] = {"reference": None, "driver": None, "hst": None}
        self.period_errors = Histogram()
        self.work_times = Histogram()
        # state k published (its stamp, system clock) -> a command answering it (driver k, hst k) at the plant
        self.latency = Histogram()
        self.missed_deadlines = 0
        self.late_commands = 0
        self.overruns = 0
        self.ticks = 0
        self.t0 = None
        self.armed = False
        # the DDS watchdog: deadline totals already looked at, per topic; the plant's own last late tick
        self.qos_seen: dict[str, int] = {}
        self.qos_excused = 0
        self.last_late_tick = -math.inf
        self.settings: dict[str, str] = {}
        self.executor_settings: dict[str, str] = {}
        self.thread: threading.Thread | None = None
        # mlockall now, while discovery runs: locking (and faulting in) the whole process holds its
        # address space's lock for some 100 ms, which stalls every thread that faults a page meanwhile
        self.mlockall = apply_realtime_settings(lock_memory=node.rt_lock_memory)["mlockall"]
        self.warmup_steps = int(round(node.rt_warmup_s * node.rate_hz))

    def stamp_ns(self) -> int:
        return time.time_ns()  # the node's ROS clock without sim time: the system clock

    def start(self) -> None:
        node = self.node
        # the executor's thread (this one: the gate opened in a callback) answers the commands: it
        # runs just below the period thread (in a composed graph it is the driver's and controller's too)
        if node.rt_priority > 2:
            self.executor_settings = apply_realtime_settings(node.rt_priority - 1)
            self.executor_settings["other_threads"] = raise_process_threads(node.rt_priority - 2)
        cpu = loop_cpu(node.rt_cpu)
        if cpu is not None:  # the period thread, created below, inherits it
            self.executor_settings["affinity"] = pin_process_threads(cpu)
        # a thread waiting for the GIL asks for it after the switch interval (5 ms by default: five
        # periods at 1 kHz); the period thread must get it within microseconds of its deadline
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        self.t0 = time.monotonic()
        node._publish_state()  # tick 0: state 0 at t0
        self.thread = threading.Thread(target=self._run, name="plant_period", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        """The period thread: wait for each deadline of the grid t0 + i dt, then tick."""
        node = self.node
        self.settings = {**apply_realtime_settings(node.rt_priority, -1, False), "mlockall": self.mlockall}
        deadline = time.monotonic()
        try:
            while not node.finished and not node.done.done():
                deadline = (self.t0 + (self.ticks + 1) * node.dt) if self.armed else deadline + node.dt
                wait_until(deadline, node.rt_spin_s)
                node._tick()
        except Exception as exc:  # noqa: BLE001 - a fault of the period thread ends the node, loudly
            traceback.print_exc(file=sys.stderr)
            node.finish(1, f"plant period thread: {exc!r}")

    def on_command(self, kind: str, sample, data: bytes = b"") -> None:
        self.latest[kind] = sample
        if kind == "reference":
            return
        self.latency.add((time.time_ns() - cdr_stamp_ns(data)) * 1e-9)

    def _arm(self, now: float) -> None:
        """Until every command stream has delivered its first message (the answers to state 0)
        the plant holds state 0 and steps nothing. Then the warm-up: the first ``rt_warmup_s`` of
        steps go at the pace of the answers (a step once the commands of step k are in, checked every
        period, no watchdog), so that the nodes' first calls (compiled kernels loaded from numba's
        cache, the first pass of each branch: tens to hundreds of ms) do not count as stale commands;
        then the wall-clock period and the watchdog start."""
        node = self.node
        latest = self.latest
        if all(latest[n] is not None for n in ("reference", "driver", "hst")):
            k = node.k
            answered = min(int(latest[n].step) for n in ("reference", "driver", "hst")) >= k
            if answered and k >= self.warmup_steps:
                self.armed, self.t0, self.ticks = True, now, 0
                # the deadlines missed during discovery and warm-up (the answers' pace) do not count
                self.qos_seen = dict(node.qos_watch.deadline_missed)
            elif answered:
                ref = latest["reference"]
                node.step_plant(latest["driver"], latest["hst"], float(ref.road_grade))
                node.last_progress = now
                if node.sim_done(bool(ref.finished)):
                    node.finish_run()
            elif node.step_timeout_s > 0 and now - node.last_progress > node.step_timeout_s:
                node.fail(EXIT_TIMEOUT, f"realtime warm-up: no commands for step {k} within "
                          f"{node.step_timeout_s:g} s", {"step": k})
        elif node.step_timeout_s > 0 and now - node.started_wall > node.step_timeout_s:
            missing = [n for n in ("reference", "driver", "hst") if self.latest[n] is None]
            node.fail(EXIT_TIMEOUT, f"realtime start: no first {', '.join(missing)} command within "
                      f"{node.step_timeout_s:g} s", {"step": node.k, "missing": missing})
        else:
            node.resend_if_stalled(now)

    def tick(self) -> None:
        node = self.node
        if node.finished:
            return
        now = time.monotonic()
        if not self.armed:
            self._arm(now)
            return
        self.ticks += 1
        err = now - (self.t0 + self.ticks * node.dt)
        if err > LATE_TICK_PERIODS * node.dt:
            # the thread woke more than half a period late (the loop was frozen: a vCPU the hypervisor
            # took away, a stall): this tick and the ones it skipped are missed deadlines, and the
            # plant steps at the next period, a whole period from now (the grid re-phased). Stepping
            # now would leave the commands answering the state published before the freeze (frozen
            # too) less than a period, and the tick after would count them stale.
            skipped = int(err // node.dt)
            self.missed_deadlines += skipped + 1
            self.last_late_tick = now
            self.ticks += skipped
            self.t0 = now - self.ticks * node.dt
            self.period_errors.add(err - skipped * node.dt)
            return
        self.period_errors.add(abs(err))
        k = node.k
        # stale: the newest command is more than `stale_periods` periods old in plant time, i.e.
        # it answers a state at least that many steps back (the answers to the last states never
        # came). Counting in steps, not wall age, keeps a late tick of the plant itself (which
        # published no new state meanwhile) from blaming the commands; that is a missed deadline.
        latest = self.latest
        stale = [name for name in ("reference", "driver", "hst")
                 if k - int(latest[name].step) >= node.stale_periods]
        if latest["driver"].step < k or latest["hst"].step < k:
            self.late_commands += 1
        if stale and node.fault is None:
            self._enter_safe_state(stale, k, now)
        if node.watchdog_periods > 0 and node.fault is None:
            self._check_qos(k, now)
        if node.gate.strangers and node.fault is None:
            self._check_intruders(k, now)
        if node.fault is not None:
            drv, hst = safe_commands(k, node.held_displacement, node.safe_brake)
        else:
            drv, hst = latest["driver"], latest["hst"]
            node.held_displacement = (float(hst.motor_displacement_fraction), float(hst.pump_displacement_fraction))
        ref = latest["reference"]
        node.step_plant(drv, hst, float(ref.road_grade))
        work = time.monotonic() - now
        self.work_times.add(work)
        if work > node.dt:
            self.overruns += 1
        if node.fault is not None and now - node.fault_since >= node.fault_exit_after_s:
            intruder = node.fault.startswith("stranger")
            if intruder and node.gate.strangers_unnamed() and now - node.fault_since < node.fault_exit_after_s + STRANGER_NAME_WAIT_S:
                return  # the safe state is held while the stranger's node name is on its way
            if intruder:
                node.fault = _intruder_fault(node.gate.strangers) or node.fault
            node.finished = True
            node.report_diagnostics()
            named = intruder or node.fault.startswith(QOS_FAULTS)
            node.finish(EXIT_INTRUDER if intruder else EXIT_STALE,
                        f"safe state held {node.fault_exit_after_s:g} s after "
                        f"{node.fault if named else 'stale ' + node.fault}")
            return
        if node.fault is None and node.sim_done(bool(ref.finished)):
            node.finish_run()

    def _enter_safe_state(self, stale: list[str], k: int, now: float) -> None:
        node = self.node
        node.fault, node.fault_since, node.safe_since_step = ", ".join(stale), now, k
        last = {n: int(self.latest[n].step) for n in stale}
        text = (f"stale command ({node.fault}): older than {node.stale_periods:g} periods; "
                f"safe state from step {k} (accelerator 0, brake {node.safe_brake:g}, displacement held)")
        node.publish_diagnostic("error", text, {"step": k, "stale": stale, "last_step": last, "safe_state": True})
        node.get_logger().error(text)

    def _check_qos(self, k: int, now: float) -> None:
        """The DDS watchdog (qos_deadline_periods, hhbus_node_shell.qos.watchdog_qos): a command topic
        whose requested deadline was missed since the last tick, or whose publishers all lost their
        liveliness, puts the plant in the safe state (latched, as a stale command) when that stream is
        also ``qos_deadline_periods`` steps behind the plant. A deadline is wall time: a freeze of the
        plant itself also starves its readers (a late tick within the deadline: excused), and on a loaded
        machine a 1 kHz deadline of 3 ms passes while the answer is one step late; the step count keeps
        both from tripping it (counted in ``qos_excused``), as a late tick is not a stale command. With
        the defaults (``stale_periods`` 2, 3 periods here) the step watchdog acts first on a dead node
        and this one is the second line; a ``stale_periods`` above ``qos_deadline_periods`` lets DDS
        act first."""
        node, watch = self.node, self.node.qos_watch
        deadline_s = node.watchdog_periods * node.dt
        for kind, topic in COMMAND_STREAMS:
            total = watch.deadline_missed.get(topic, 0)
            missed = total - self.qos_seen.get(topic, 0)
            lost = watch.lost(topic)
            if missed <= 0 and not lost:
                continue
            self.qos_seen[topic] = total
            last = int(self.latest[kind].step)
            if k - last < node.watchdog_periods or now - self.last_late_tick < deadline_s + node.dt:
                self.qos_excused += max(missed, 0)
                continue
            event = "liveliness lost" if lost else "deadline missed"
            node.fault, node.fault_since, node.safe_since_step = f"{event} on {topic}", now, k
            text = (f"{node.fault}: {total} missed deadlines of {deadline_s * 1e3:g} ms since the start, liveliness lost "
                    f"{watch.liveliness_lost.get(topic, 0)} times, the last {kind} command for step {last}; "
                    f"safe state from step {k} (accelerator 0, brake {node.safe_brake:g}, displacement held)")
            node.publish_diagnostic("error", text, {
                "step": k, "safe_state": True, "last_step": last, "qos.event": event, "qos.topic": topic,
                "qos.deadline_ms": deadline_s * 1e3, "qos.deadline_missed": total,
                "qos.liveliness_lost": watch.liveliness_lost.get(topic, 0), "qos.alive": watch.alive.get(topic, -1)})
            node.get_logger().error(text)
            return

    def _check_intruders(self, k: int, now: float) -> None:
        """A publisher that matched a command topic after the gates opened (the gate's late
        strangers) may be moving the swash plates: the same safe state as a stale command, latched,
        then EXIT_INTRUDER (docs/ros_conventions.md: why stop rather than report)."""
        node = self.node
        intruders = {t: list(e) for t, e in list(node.gate.strangers.items()) if t in COMMAND_TOPICS}
        if not intruders:
            return
        node.fault = _intruder_fault(intruders)
        node.fault_since, node.safe_since_step = now, k
        text = (f"{node.fault}: a publisher the graph does not have joined a command topic; safe state "
                f"from step {k} (accelerator 0, brake {node.safe_brake:g}, displacement held)")
        node.publish_diagnostic("error", text, {"step": k, "safe_state": True,
                                                **{f"stranger:{t}": ", ".join(e) for t, e in intruders.items()}})
        node.get_logger().error(text)

    def values(self) -> dict:
        errs, work, lat = self.period_errors, self.work_times, self.latency
        settings = {f"period_thread.{k}": v for k, v in self.settings.items()}
        settings.update({f"executor_thread.{k}": v for k, v in self.executor_settings.items()
                         if k in ("sched", "other_threads", "affinity")})
        return {
            "period_error_p50_ms": errs.percentile(50) * 1e3,
            "period_error_p99_ms": errs.percentile(99) * 1e3,
            "period_error_max_ms": errs.max * 1e3,
            "work_p99_ms": work.percentile(99) * 1e3,
            "command_latency_p50_ms": lat.percentile(50) * 1e3,
            "command_latency_p99_ms": lat.percentile(99) * 1e3,
            "command_latency_max_ms": lat.max * 1e3,
            "missed_deadlines": self.missed_deadlines + self.overruns,
            "late_commands": self.late_commands, "overruns": self.overruns,
            "ticks": self.ticks, "warmup_steps": self.warmup_steps, "fault": self.node.fault or "",
            "qos_deadline_ms": self.node.watchdog_periods * self.node.dt * 1e3, "qos_excused": self.qos_excused,
            **self.node.qos_watch.values(),
            "safe_since_step": -1 if self.node.safe_since_step is None else self.node.safe_since_step,
            "realtime_settings": ", ".join(f"{k} {v}" for k, v in settings.items()),
        }


POLICIES = {"lockstep": Lockstep, "realtime": Realtime}

#: s beyond fault_exit_after_s the safe state is held while a stranger is known by its GID only
#: (its ros_discovery_info lagged its endpoint by over 1 s in CI), so the exit names its node
STRANGER_NAME_WAIT_S = 5.0


def _intruder_fault(strangers: dict[str, list[str]]) -> str:
    """'stranger on <topic>: <endpoints>' for the command topics among the gate's strangers."""
    intruders = {t: e for t, e in strangers.items() if t in COMMAND_TOPICS and e}
    return ("stranger on " + "; ".join(f"{t}: {', '.join(e)}" for t, e in sorted(intruders.items()))
            if intruders else "")


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    exit_process(main())
