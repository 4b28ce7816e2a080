"""CAN traces (issue 28): ``--can-log FILE.blf|.asc|.log`` writes the link through python-can's Logger,
the TCP CAN FD segment is the python-can interface ``hhbus_tcp`` (entry point ``can.interface``), and a
recorded BLF replays against the gateway: the gateway's core, given the bench's recorded answers,
sends again every frame it sent in the recording."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cantools")

import can  # noqa: E402

from graph_support import requires_ros  # noqa: E402
from hhbus_can_bench.buses import CanTcpHub  # noqa: E402
from hhbus_can_bench.protocol import STATUS, BenchProtocol, Endpoint, StateAssembler  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 2.0


def hhbus(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout, env=dict(os.environ))


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """The gateway's trace of SECONDS of SORT 1 over the virtual bus (`./hhbus can-bench --can-interface virtual`)."""
    path = tmp_path_factory.mktemp("trace") / "run.blf"
    r = hhbus("can-bench", "--can-interface", "virtual", "--cycle", "sort1", "--seconds", SECONDS, "--can-log", path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert not list(path.parent.glob(".*partial*")), "the partial trace was not moved to its name"
    return path


def decode_states(frames, protocol):
    """The states a gateway assembles from the bench's frames of a trace, and its link counters."""
    endpoint, assembler, states = Endpoint(protocol), StateAssembler(protocol), []
    for msg in frames:
        unpacked = endpoint.accept(msg)
        if unpacked and unpacked[0] in assembler.expected:
            state = assembler.add(*unpacked)
            if state is not None:
                states.append(state)
    return states, endpoint.counters


def test_the_trace_holds_both_directions_and_the_interface_is_registered(trace):
    assert "hhbus_tcp" in can.interfaces.VALID_INTERFACES
    frames = list(can.LogReader(str(trace)))
    steps = int(SECONDS * 100)
    sent = [m for m in frames if not m.is_rx]
    received = [m for m in frames if m.is_rx]
    assert {m.arbitration_id for m in sent} == {0x100, 0x101}
    assert {m.arbitration_id for m in received} == {0x200, 0x201, 0x202, 0x203, 0x2F0}
    assert sum(m.arbitration_id == 0x100 for m in sent) >= steps
    assert all(m.is_fd and len(m.data) in (12, 24, 48, 64) for m in frames)
    states, counters = decode_states(received, BenchProtocol())
    assert counters.bad_frames == 0 and counters.lost_frames == 0
    assert [s.step for s in states[:3]] == [0, 1, 2] and states[-1].step >= steps
    assert max(s.vehicle_speed for s in states) > 0.5


def signals(msg, protocol):
    """(identifier, raw signal values) of a frame without its E2E bytes (checksum, alive counter)."""
    raw = protocol.by_id[msg.arbitration_id].message.decode(bytes(msg.data), scaling=False, decode_choices=False)
    return msg.arbitration_id, {k: v for k, v in raw.items() if k not in ("Checksum", "AliveCounter")}


class ReplayingBench:
    """The bench of a recorded trace: waits for each frame the gateway sent in the recording and answers
    it with the frames the bench sent then (verbatim: data, alive counters, checksums).

    A frame the recorded gateway sent again (the same signals: a lockstep resend after ``resend_s``
    without an answer, which a loaded machine causes) is one turn with the answers of both; the replay's
    gateway never resends (its resend_s is longer than the test), so frames compare by their signals,
    as the alive counters then run apart by the recording's resends."""

    def __init__(self, frames, bus, protocol):
        self.bus = bus
        self.protocol = protocol
        self.turns = []  # (gateway frame's signals, [the bench's answer frames])
        self.recorded_resends = 0
        for msg in frames:
            if not msg.is_rx:
                sent = signals(msg, protocol)
                if self.turns and self.turns[-1][0] == sent:
                    self.recorded_resends += 1
                else:
                    self.turns.append((sent, []))
            elif self.turns:
                self.turns[-1][1].append(msg)
        self.matched = self.mismatched = 0
        self.first_mismatch = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        turn = 0
        while not self.stop.is_set() and turn < len(self.turns):
            msg = self.bus.recv(timeout=0.05)
            if msg is None:
                continue
            expected, answers = self.turns[turn]
            if signals(msg, self.protocol) == expected:
                self.matched += 1
            else:
                self.mismatched += 1
                self.first_mismatch = self.first_mismatch or (turn, signals(msg, self.protocol), expected)
            for answer in answers:
                self.bus.send(can.Message(arbitration_id=answer.arbitration_id, data=answer.data, is_fd=True,
                                          bitrate_switch=True, is_extended_id=False))
            turn += 1


def test_a_recorded_blf_replays_against_the_gateway(trace):
    """The gateway's core (CanPlant, in the closed loop of the recording) against the bench's recorded
    answers, both on the TCP segment through python-can's interface hhbus_tcp: it sends every frame of
    the recording again, signal for signal, and assembles the recorded states."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_can_bench.can_plant import CanPlant
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    frames = list(can.LogReader(str(trace)))
    hub = CanTcpHub("127.0.0.1", 0)
    bench_bus = can.Bus(interface="hhbus_tcp", channel=hub.channel)
    gateway_bus = can.Bus(interface="hhbus_tcp", channel=hub.channel)
    protocol = BenchProtocol()
    bench = ReplayingBench(frames, bench_bus, protocol)
    try:
        cycle = truncate_cycle(load_cycle("sort1", dt=0.01), SECONDS)
        plant = CanPlant(gateway_bus, 100.0, protocol, step_timeout_s=60.0, resend_s=60.0)
        result = run_closed_loop(cycle, "fuzzy", load_parameters(), dt=0.01, plant=plant)
        bench.thread.join(timeout=10.0)
    finally:
        bench.stop.set()
        gateway_bus.shutdown()
        bench_bus.shutdown()
        hub.close()
    assert bench.mismatched == 0, bench.first_mismatch
    assert bench.matched == len(bench.turns)
    assert plant.resent_commands == 0 and plant.counters.bad_frames == 0
    recorded, _ = decode_states([m for m in frames if m.is_rx], protocol)
    by_step = {s.step: s for s in recorded}  # a resent command is answered with the same state again
    assert [s.step for s in result.states] == sorted(by_step)
    for a in result.states:
        b = by_step[a.step]
        assert a == b or all(x == y or (x != x and y != y) for x, y in zip(vars(a).values(), vars(b).values()))


def terminal_sigint() -> None:
    """preexec_fn: SIGINT as a terminal's process has it (default action, not blocked), whatever the
    test process inherited: in the full suite can.logger ran on through the SIGINT below (passed alone)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


# realtime replay over TCP: under a load of 10+ a late frame trips the gateway's window (passes alone; pytest-rerunfailures)
@pytest.mark.flaky(reruns=2)
def test_can_player_and_can_logger_open_the_tcp_segment(trace, tmp_path):
    """python-can's own tools on the segment: can.logger records to ASC what can.player replays from
    the BLF; the frames arrive unchanged (no bad or lost frame at a listener)."""
    hub = CanTcpHub("127.0.0.1", 0)
    listener = can.Bus(interface="hhbus_tcp", channel=hub.channel)
    asc = tmp_path / "copy.asc"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "hhbus_tcp", "-c", hub.channel,
                               "-f", str(asc)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              preexec_fn=terminal_sigint)
    try:
        import time
        deadline = time.monotonic() + 30
        while len(hub.clients) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(hub.clients) == 2, "can.logger did not connect"
        r = subprocess.run([sys.executable, "-m", "can.player", "-i", "hhbus_tcp", "-c", hub.channel,
                            "--ignore-timestamps", str(trace)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        recorded = list(can.LogReader(str(trace)))
        got = []
        while len(got) < len(recorded):
            msg = listener.recv(timeout=5.0)
            assert msg is not None, f"{len(got)} of {len(recorded)} frames arrived"
            got.append(msg)
        assert [bytes(m.data) for m in got] == [bytes(m.data) for m in recorded]
        states, counters = decode_states([m for m in got if m.arbitration_id >= 0x200], BenchProtocol())
        assert counters.bad_frames == 0 and counters.lost_frames == 0 and len(states) > SECONDS * 100
    finally:
        logger.send_signal(2)
        logger.wait(timeout=20)
        listener.shutdown()
        hub.close()
    copied = list(can.LogReader(str(asc)))
    assert [bytes(m.data) for m in copied] == [bytes(m.data) for m in recorded]


@requires_ros
def test_run_plant_can_writes_the_gateways_trace(tmp_path):
    """`./hhbus run --plant can --can-log FILE.log`: the gateway node's trace (candump log); the states
    it assembles are the ones the bag holds."""
    from hhbus_bringup.bag import read_columns

    log = tmp_path / "gateway.log"
    r = hhbus("run", "--plant", "can", "--can-interface", "virtual", "--cycle", "sort1", "--duration", "1",
              "--can-log", log, "--out", tmp_path / "run", "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr[-3000:]
    frames = list(can.LogReader(str(log)))
    states, counters = decode_states(frames, BenchProtocol())
    assert counters.bad_frames == 0
    cols = read_columns(tmp_path / "run" / "bag", ["/hhbus/plant/state"])["/hhbus/plant/state"]
    by_step = {s.step: s for s in states}
    for k in (0, 50, int(cols["step"][-1])):
        i = int(np.flatnonzero(cols["step"] == k)[-1])
        assert by_step[k].vehicle_speed == cols["vehicle_speed"][i]
        assert by_step[k].pressure == cols["pressure"][i]
    r = hhbus("run", "--can-log", tmp_path / "x.blf", "--duration", "1")
    assert r.returncode == 2 and "needs --plant can" in r.stderr
    r = hhbus("can-bench", "--can-interface", "virtual", "--can-log", tmp_path / "x.txt")
    assert r.returncode == 2 and r.stderr.startswith("hhbus: error: argument --can-log")
