"""The loop over CAN in one process (python-can's virtual bus): gateway core, bench simulator, figures.

A run over CAN equals the in-process run whose plant commands and states pass through the DBC's
scaling (QuantisedPlant) bit for bit; each state it publishes is within half a DBC step (factor / 2)
of the bench's own state; against the plant in place of the bench the closed loop differs by the
quantisation fed back through the controllers (bounded here, printed by ./hhbus can-bench).
"""
from __future__ import annotations

import contextlib
import itertools
import math
import time

import can
import numpy as np
import pytest

pytest.importorskip("cantools")

from hhbus_can_bench.bench import BenchSimulator  # noqa: E402
from hhbus_can_bench.buses import drain, open_bus  # noqa: E402
from hhbus_can_bench.can_plant import BenchLate, BenchTimeout, CanPlant, QuantisedPlant  # noqa: E402
from hhbus_can_bench.protocol import BenchProtocol  # noqa: E402
from hhbus_common.signals import DriverCommandSample, HstCommandSample, PlantStateSample  # noqa: E402

RATE = 100.0
DT = 1.0 / RATE
RATE_RT = 20.0  # realtime tests: a 50 ms period keeps the answer window clear of a loaded machine's jitter
DT_RT = 1.0 / RATE_RT
_names = itertools.count()


@pytest.fixture(scope="module")
def params():
    from hhbus_plant.params import load_parameters
    return load_parameters().with_plant("quasi_static")  # the quasi-static plant's numbers, whatever the default


@pytest.fixture(scope="module")
def protocol():
    return BenchProtocol()


@pytest.fixture(scope="module")
def cycle():
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    return truncate_cycle(load_cycle("sort1", dt=DT), 6.0)  # standstill and the first launch


class LossyBus(can.BusABC):
    """A bus that loses every ``every``-th frame it would receive (a flaky link)."""

    def __init__(self, inner: can.BusABC, every: int):
        self.inner, self.every, self.seen, self.dropped = inner, every, 0, 0
        super().__init__(channel="lossy")

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.seen += 1
            if self.seen % self.every == 0:
                self.dropped += 1
                return None, False
        return msg, False

    def shutdown(self):
        super().shutdown()
        self.inner.shutdown()


@contextlib.contextmanager
def bench_link(params, protocol, rate: float = RATE, wrap=lambda bus: bus):
    """(bench, gateway bus) on a fresh virtual channel (the gateway's bus through ``wrap``); the
    bench answers in a thread."""
    channel = f"hhbus-test-{next(_names)}"
    bench_bus, gateway_bus = open_bus("virtual", channel), wrap(open_bus("virtual", channel))
    bench = BenchSimulator(bench_bus, params, rate, protocol)
    bench.keep_states = True
    thread = bench.start_thread()
    try:
        yield bench, gateway_bus
    finally:
        bench.stop()
        thread.join(timeout=2.0)
        bench_bus.shutdown()
        gateway_bus.shutdown()


@pytest.fixture
def link(params, protocol):
    with bench_link(params, protocol) as pair:
        yield pair


def _same(a: PlantStateSample, b: PlantStateSample) -> bool:
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for x, y in zip(vars(a).values(), vars(b).values()))


def test_a_run_over_can_equals_the_quantised_run_and_the_plant_within_the_dbc(link, params, protocol, cycle):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_plant.plant import Plant

    bench, bus = link
    plant = CanPlant(bus, RATE, protocol)
    over_can = run_closed_loop(cycle, "fuzzy", params, dt=DT, plant=plant)
    quantised = run_closed_loop(cycle, "fuzzy", params, dt=DT, plant=QuantisedPlant(Plant(params, DT), protocol))
    direct = run_closed_loop(cycle, "fuzzy", params, dt=DT)
    assert len(over_can.states) == len(cycle) + 1
    assert all(_same(a, b) for a, b in zip(over_can.states, quantised.states)), "CAN != DBC quantisation"
    # open loop, step by step: what the gateway publishes is the bench's own state within factor / 2
    assert [s.step for s in bench.states] == [s.step for s in over_can.states]
    for ours, theirs in zip(over_can.states, bench.states):
        for name, sig in protocol.state_signals.items():
            a, b = getattr(ours, name), getattr(theirs, name)
            if isinstance(b, float) and math.isnan(b):
                assert math.isnan(a), name
            else:
                assert abs(a - b) <= sig.factor / 2 * (1 + 1e-6) + 1e-12 * abs(b), (ours.step, name, a, b)
    # closed loop against the plant in place of the bench: the controllers see quantised states,
    # so the error grows past one DBC step, but stays below 1,000 of them and 1e-5 of the value
    for name in ("vehicle_speed", "emotor_speed", "tractive_torque", "pressure", "motor_displacement_fraction",
                 "pump_displacement_fraction", "energy_electric", "distance"):
        a, b = over_can.series(name), direct.series(name)
        err = np.nanmax(np.abs(a - b))
        lsb = protocol.state_signals[name].factor
        assert err <= max(1000 * lsb, 1e-5 * np.nanmax(np.abs(b))), (name, err, lsb)
    link_values = plant.link_values()
    assert link_values["can_bad_frames"] == 0 and link_values["can_lost_frames"] == 0
    # bus load: every step's frames, measured, equal the DBC's figure at the graph's rate
    assert link_values["can_bus_load_pct"] == pytest.approx(100 * protocol.bus_load(RATE), rel=0.01)


def test_lost_frames_heal_in_lockstep_and_are_counted(params, protocol, cycle):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_plant.plant import Plant

    short = truncate_cycle(cycle, 1.0)
    with bench_link(params, protocol, wrap=lambda bus: LossyBus(bus, every=23)) as (_bench, lossy):
        plant = CanPlant(lossy, RATE, protocol, resend_s=0.02)
        over_can = run_closed_loop(short, "fuzzy", params, dt=DT, plant=plant)
    quantised = run_closed_loop(short, "fuzzy", params, dt=DT, plant=QuantisedPlant(Plant(params, DT), protocol))
    assert lossy.dropped > 5
    assert plant.resent_commands > 0 and plant.counters.lost_frames > 0
    assert all(_same(a, b) for a, b in zip(over_can.states, quantised.states))


def test_a_silent_bench_is_a_timeout_in_lockstep_and_late_in_realtime(params, protocol):
    channel = f"hhbus-test-{next(_names)}"
    bus = open_bus("virtual", channel)
    try:
        with pytest.raises(BenchTimeout, match="no state 0 within 0.3 s"):
            CanPlant(bus, RATE, protocol, step_timeout_s=0.3, resend_s=0.1).initial_state()
        bench_bus = open_bus("virtual", channel)
        bench = BenchSimulator(bench_bus, params, RATE_RT, protocol)
        rt = CanPlant(bus, RATE_RT, protocol, realtime=True, step_timeout_s=2.0)
        thread = bench.start_thread()
        state = rt.initial_state()
        cmd = (DriverCommandSample(0, 0.3, 0.0, 0.3), HstCommandSample(0, 1.0, 1.0, float("nan")), 0.0)
        state = rt.step(*cmd)
        assert state.step == 1
        bench.stop()
        thread.join(timeout=2.0)  # the bench is gone: no answer within the window
        drain(bus)  # (what it sent before, e.g. its own safe-state steps on a slow machine)
        late_before = rt.late_answers
        # realtime waits the answer window (0.8 of a period), not the lockstep step_timeout_s (2 s)
        with pytest.raises(BenchLate, match=f"no state 2 within {0.8 * DT_RT * 1e3:.1f} ms"):
            rt.step(DriverCommandSample(1, 0.3, 0.0, 0.3), *cmd[1:])
        assert rt.late_answers == late_before + 1 and rt.resent_commands == 0
        bench_bus.shutdown()
    finally:
        bus.shutdown()


def test_the_bench_goes_to_its_safe_state_after_two_missed_command_periods(params, protocol):
    """Realtime: commands stop (the gateway died or its frames are lost) -> the bench brakes itself
    once two command periods in a row brought none (2.5 periods after the last command; one lost
    command, a gap of two periods, is tolerated: tests/test_can_faults.py)."""
    with bench_link(params, protocol, RATE_RT) as (bench, bus):
        plant = CanPlant(bus, RATE_RT, protocol, realtime=True)
        plant.initial_state()
        for k in range(10):  # 0.5 s of accelerator, in real time
            t_next = time.monotonic() + DT_RT
            plant.step(DriverCommandSample(k, 0.8, 0.0, 0.8), HstCommandSample(k, 1.0, 1.0, float("nan")), 0.0)
            time.sleep(max(0.0, t_next - time.monotonic()))
        last = bench.last_command_s
        deadline = time.monotonic() + 1.0
        while not bench.safe_state and time.monotonic() < deadline:
            time.sleep(0.001)
        assert bench.safe_state, "the bench never reached its safe state"
        latency = bench.safe_since_s - last
        # never before 2.5 periods (the rule); after it, as soon as the bench's thread is scheduled
        # (0.5 s of allowance: a loaded CI machine delays a thread, not the rule)
        assert 2.5 * DT_RT <= latency <= 2.5 * DT_RT + 0.5, f"safe state {latency * 1e3:.1f} ms after the last command"
        time.sleep(5 * DT_RT)
        safe = [s for s in bench.states if s.step > bench.states[0].step + 10]
        assert safe and all(s.accelerator_pedal == 0.0 and s.brake_pedal == 1.0 for s in safe)
        assert plant._receive_until(time.monotonic() + 0.05, 0) is not None  # it keeps reporting
        assert plant.status["bench_safe_state"] == 1 and plant.status["command_timeouts"] == 1


def test_socketcan_needs_a_vcan_interface():
    import os
    if not os.path.exists("/sys/class/net/vcan0"):
        pytest.skip("no vcan0: this kernel has no vcan module (modprobe vcan fails); the tcp segment covers "
                    "cross-process tests")
    bus = open_bus("socketcan", "vcan0")
    bus.shutdown()
