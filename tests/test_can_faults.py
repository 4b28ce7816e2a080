"""The CAN fault matrix's fast subset (issue 30; the whole matrix: bench/can_faults.py): each fault does
to frames what docs/can_bench.md says and the receivers count it; lockstep heals lost and corrupted
frames by resending (the run equals the quantised in-process loop bit for bit); in realtime every frame
with a bad CRC puts the gateway in the safe state, with the counters on /diagnostics."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

pytest.importorskip("cantools")

import can  # noqa: E402

from graph_support import requires_ros  # noqa: E402
from hhbus_can_bench.faults import FAULTS, FaultInjector  # noqa: E402
from hhbus_can_bench.protocol import BadFrame, BenchProtocol, Endpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.01


@pytest.fixture(scope="module")
def protocol():
    return BenchProtocol()


def frames(protocol, n, step=0):
    """n command frames of consecutive steps from one sender (alive counters 0, 1, 2, ...)."""
    tx = Endpoint(protocol)
    values = {"step": 0, "road_grade": 0.0, "accelerator_pedal": 0.3, "brake_pedal": 0.0, "pedal_compression": 0.3,
              "motor_displacement_fraction": 1.0, "pump_displacement_fraction": 1.0, "reference_emotor_speed": 100.0,
              "valve_mode": 0, "emotor_enabled": 1}
    return [tx.pack("HHBUS_COMMAND", {**values, "step": step + i}) for i in range(n)]


def through(injector, msgs):
    out = []
    for msg in msgs:
        out.extend(injector.apply("gateway", msg, 0.0))
    return out


def test_every_fault_does_what_it_says(protocol):
    msgs = frames(protocol, 6)
    # before the onset (the gateway's command of step 3) nothing is touched
    inj = FaultInjector("drop", 1.0, PERIOD, onset_step=3)
    assert [m for _d, m in through(inj, msgs)] == msgs[:3]
    assert inj.counts.hit == 3 and inj.counts.first_hit_step == 3

    rx = Endpoint(protocol)
    (_d, bad), = FaultInjector("bad_crc", 1.0, PERIOD).apply("gateway", msgs[0], 0.0)
    with pytest.raises(BadFrame, match="checksum"):
        rx.unpack(bad)

    rx = Endpoint(protocol)
    out = [m for _d, m in through(FaultInjector("stale_counter", 1.0, PERIOD), msgs)]
    rx.unpack(out[0])  # the first has nothing older to repeat
    for m in out[1:]:
        with pytest.raises(BadFrame, match="alive counter .* repeated"):
            rx.unpack(m)  # a stuck counter: every later frame repeats it

    rx = Endpoint(protocol)
    out = [m for _d, m in through(FaultInjector("duplicate", 1.0, PERIOD), msgs[:2])]
    assert len(out) == 4
    rx.unpack(out[0])
    with pytest.raises(BadFrame, match="repeated"):
        rx.unpack(out[1])

    out = [m for _d, m in through(FaultInjector("reorder", 1.0, PERIOD), msgs[:5])]
    assert out == [msgs[1], msgs[0], msgs[3], msgs[2]]  # pairs swap places; the 5th is held
    out = [m for _d, m in through(FaultInjector("reorder", 0.5, PERIOD, seed=2), msgs)]
    assert sorted(out, key=lambda m: m.data[1] & 15) == msgs[:len(out)] and out != msgs[:len(out)]

    inj = FaultInjector("late", 1.0, PERIOD, seed=3)
    delays = [d for d, _m in through(inj, frames(protocol, 200))]
    assert {round(d / PERIOD) for d in delays} == {1, 2, 3, 4, 5}

    rx = Endpoint(protocol)
    out = FaultInjector("error_passive", 1.0, PERIOD).apply("gateway", msgs[0], 0.0)
    assert out[0][1].is_error_frame and out[1][1] is msgs[0] and 0 < out[1][0] < 1e-3
    assert rx.accept(out[0][1]) is None and rx.counters.ignored_frames == 1 and rx.unpack(out[1][1])

    inj = FaultInjector("bus_off", 1.0, PERIOD, restart_s=0.1)
    assert inj.apply("gateway", msgs[0], 0.00) == []  # bus-off ...
    assert inj.apply("gateway", msgs[1], 0.05) == []  # ... for 100 ms
    assert inj.apply("bench", msgs[2], 0.05) == []  # the other node is hit on its own (rate 1)
    assert inj.apply("gateway", msgs[3], 0.11) == []  # back, and hit again at 100 %
    assert inj.counts.bus_off_events == 3 and inj.counts.lost == 4


@pytest.mark.parametrize("kind", FAULTS)
def test_the_rate_is_the_share_of_frames_hit_and_a_seed_repeats_it(protocol, kind):
    msgs = frames(protocol, 3000)
    a = FaultInjector(kind, 0.1, PERIOD, seed=7, restart_s=0.0)
    b = FaultInjector(kind, 0.1, PERIOD, seed=7, restart_s=0.0)
    out_a, out_b = through(a, msgs), through(b, msgs)
    assert a.counts.hit == b.counts.hit and [bytes(m.data) for _d, m in out_a] == [bytes(m.data) for _d, m in out_b]
    assert 0.08 < a.counts.hit / a.counts.frames < 0.12, a.counts


def test_a_state_the_dbc_cannot_carry_goes_out_as_not_available(protocol):
    """The bench sends a transient hst_efficiency above the DBC's 1.2 as NaN and counts it (it raised
    and killed the bench's thread: the fault matrix's safe-state braking met it)."""
    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_plant.params import load_parameters

    bus = can.Bus(interface="virtual", channel="faults-unencodable", fd=True)
    peer = can.Bus(interface="virtual", channel="faults-unencodable", fd=True)
    try:
        bench = BenchSimulator(bus, load_parameters(), 100.0, protocol)
        bench.handle(Endpoint(protocol).pack("HHBUS_CONTROL", {"step": 0, "request": 1, "rate_hz": 100.0, "realtime": 0}))
        from dataclasses import replace
        bench.state = replace(bench.state, hst_efficiency=1.4)
        bench._send_state()
        rx = Endpoint(protocol)
        got = {}
        while (msg := peer.recv(timeout=0.2)) is not None:
            unpacked = rx.accept(msg)
            if unpacked:
                got.setdefault(unpacked[0], []).append(unpacked[1])
        carrier = [v for vs in got.values() for v in vs if "hst_efficiency" in v]
        assert math.isnan(carrier[-1]["hst_efficiency"]) and rx.counters.bad_frames == 0
        assert bench.unencodable_states == 1 and "hst_efficiency" in bench.last_unencodable
    finally:
        bus.shutdown()
        peer.shutdown()


def test_lockstep_heals_dropped_and_corrupted_frames_bit_for_bit(protocol):
    """The gateway's core over the faulty TCP segment (10 % of the frames dropped, then 10 % with a bad
    CRC): every lost answer is resent for, and the run equals the quantised in-process loop."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_can_bench.buses import TcpBus
    from hhbus_can_bench.can_plant import CanPlant, QuantisedPlant
    from hhbus_can_bench.faults import FaultyHub
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = truncate_cycle(load_cycle("sort1", dt=0.01), 0.6)
    reference = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=QuantisedPlant(make_plant(params, 0.01), protocol))
    for kind in ("drop", "bad_crc"):
        injector = FaultInjector(kind, 0.1, 0.01, seed=1, onset_step=5)
        hub = FaultyHub(injector)
        bench_bus, gateway_bus = TcpBus(hub.channel), TcpBus(hub.channel)
        bench = BenchSimulator(bench_bus, params, 100.0, protocol)
        thread = bench.start_thread()
        try:
            plant = CanPlant(gateway_bus, 100.0, protocol, resend_s=0.02, step_timeout_s=10.0)
            result = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=plant)
        finally:
            bench.stop()
            thread.join(timeout=2.0)
            bench_bus.shutdown()
            gateway_bus.shutdown()
            hub.close()
        assert injector.counts.hit > 5, injector.counts
        assert plant.resent_commands > 0
        if kind == "bad_crc":
            assert plant.counters.bad_frames + bench.endpoint.counters.bad_frames == injector.counts.hit
        for a, b in zip(result.states, reference.states):
            assert all(x == y or (x != x and y != y) for x, y in zip(vars(a).values(), vars(b).values())), (kind, a.step)
        assert len(result.states) == len(reference.states)


def _bench_module():
    spec = importlib.util.spec_from_file_location("can_faults_bench", ROOT / "bench" / "can_faults.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@requires_ros
def test_realtime_bad_crc_on_every_frame_is_the_safe_state_with_the_counters_on_diagnostics(tmp_path):
    """One case of the matrix on the graph: realtime at 10 Hz, every frame from step 20 on with a bad
    CRC: the gateway drops them, counts them (can_bad_frames on /diagnostics), and two periods without
    a state put it in the safe state (exit 4)."""
    bench = _bench_module()

    class Args:
        rt_rate, rt_seconds, ls_seconds, seed, onset = 10.0, 4.0, 2.0, 0, 20

    case = bench.run_case("bad_crc", 1.0, "realtime", Args, tmp_path / "case")
    assert "safe_step" in case, case.get("stderr", case)
    assert case["exit"] == 4
    period_ms = 100.0
    assert case["silent_ms"] <= 2.0 * period_ms + 0.8 * period_ms + 100.0, case["silent_ms"]
    counters = case["counters"]
    assert counters["can_bad_frames"] > 0 and counters["can_late_answers"] >= 2
    assert counters["bench_bad_frames"] is not None
    assert case["injected"]["hit"] == case["injected"]["frames"] > 0


def test_the_bench_tolerates_one_lost_command_and_brakes_after_two(protocol):
    """Realtime at 10 Hz: a lost command is a gap of two periods between valid commands; the bench
    goes on (it latched its safe state there when its threshold was 2.0 periods: the matrix found it
    at 1 % of bad CRCs). Two lost in a row (2.5 periods without one) and it brakes itself."""
    import time

    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_can_bench.protocol import COMMAND, CONTROL
    from hhbus_plant.params import load_parameters

    dt = 0.1
    bus = can.Bus(interface="virtual", channel="faults-watchdog", fd=True)
    peer = can.Bus(interface="virtual", channel="faults-watchdog", fd=True)
    bench = BenchSimulator(bus, load_parameters(), 1.0 / dt, protocol)
    thread = bench.start_thread()
    tx = Endpoint(protocol)
    values = {"road_grade": 0.0, "accelerator_pedal": 0.3, "brake_pedal": 0.0, "pedal_compression": 0.3,
              "motor_displacement_fraction": 1.0, "pump_displacement_fraction": 1.0,
              "reference_emotor_speed": 100.0, "valve_mode": 0, "emotor_enabled": 1}
    try:
        peer.send(tx.pack(CONTROL, {"step": 0, "request": 1, "rate_hz": 1.0 / dt, "realtime": 1}))
        deadline = time.monotonic() + 5.0
        while bench.state is None and time.monotonic() < deadline:
            time.sleep(0.01)
        t0 = time.monotonic()
        for k, at in ((0, 0.0), (1, 1.0), (2, 3.0), (3, 4.0)):  # the command of period 2 is lost
            time.sleep(max(0.0, t0 + at * dt - time.monotonic()))
            peer.send(tx.pack(COMMAND, {**values, "step": k}))
        time.sleep(0.5 * dt)
        assert not bench.safe_state and bench.steps == 4 and bench.command_timeouts == 0
        last = time.monotonic()
        while not bench.safe_state and time.monotonic() < last + 10 * dt:
            time.sleep(0.005)
        assert bench.safe_state and bench.command_timeouts == 1
        assert bench.safe_since_s - bench.last_command_s >= 2.5 * dt
    finally:
        bench.stop()
        thread.join(timeout=2.0)
        bus.shutdown()
        peer.shutdown()
