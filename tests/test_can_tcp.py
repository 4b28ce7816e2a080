"""The bench in another process, over the loopback CAN FD segment (``--can-interface tcp``, 127.0.0.1):
``./hhbus can-bench`` serves it, the gateway's core (CanPlant) drives it from this process."""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

pytest.importorskip("cantools")

from hhbus_can_bench.buses import CanTcpHub, TcpBus, is_loopback, parse_tcp_channel  # noqa: E402
from hhbus_can_bench.can_plant import BenchLate, BenchTimeout, CanPlant, QuantisedPlant  # noqa: E402
from hhbus_can_bench.protocol import BenchProtocol, CanProtocolError  # noqa: E402
from hhbus_common.signals import DriverCommandSample, HstCommandSample  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_bench(port: int, rate: float = 100.0) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.cli", "can-bench", "--can-interface", "tcp",
                             "--can-channel", f"127.0.0.1:{port}", "--rate", f"{rate:g}", "--seconds", "120"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()  # "can-bench: tcp 127.0.0.1:PORT ... Ctrl-C stops." once it serves
    if "Ctrl-C stops" not in line:
        proc.kill()
        raise AssertionError(f"can-bench did not start: {line}{proc.stderr.read()}")
    return proc


def test_the_tcp_segment_is_loopback_by_default():
    assert parse_tcp_channel("") == ("127.0.0.1", 29536)
    assert parse_tcp_channel(":4000") == ("127.0.0.1", 4000)
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and not is_loopback("10.0.0.1")
    hub = CanTcpHub("127.0.0.1", 0)
    try:
        assert hub.address[0] == "127.0.0.1"
    finally:
        hub.close()
    with pytest.raises(CanProtocolError, match="not HOST:PORT"):
        parse_tcp_channel("127.0.0.1:http")


def test_a_run_against_a_bench_process_equals_the_quantised_run_and_a_killed_bench_is_caught():
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters
    from hhbus_plant.dynamic_plant import make_plant

    params, protocol = load_parameters(), BenchProtocol()  # the bench process runs the default plant model
    cycle = truncate_cycle(load_cycle("sort1", dt=0.01), 2.0)
    port = free_port()
    bench = start_bench(port)
    bus = TcpBus(f"127.0.0.1:{port}")
    try:
        plant = CanPlant(bus, 100.0, protocol, step_timeout_s=5.0, resend_s=0.1)
        over_can = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=plant)
        quantised = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=QuantisedPlant(make_plant(params, 0.01), protocol))
        for a, b in zip(over_can.states, quantised.states):
            assert all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                       for x, y in zip(vars(a).values(), vars(b).values())), a.step
        assert plant.counters.bad_frames == 0
        # the bench dies (SIGKILL): lockstep gives up after step_timeout_s, naming the step
        plant.step_timeout_s = 0.5
        os.kill(bench.pid, signal.SIGKILL)
        bench.wait(timeout=10)
        k = over_can.states[-1].step
        t0 = time.monotonic()
        with pytest.raises(BenchTimeout, match=f"(no state {k + 1} within 0.5 s|CAN link lost at step {k})"):
            plant.step(DriverCommandSample(k, 0.0, 0.5, -0.5), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
        assert time.monotonic() - t0 < 2.0
    finally:
        bus.shutdown()
        if bench.poll() is None:
            bench.kill()
            bench.wait()


@pytest.mark.flaky(reruns=2)  # realtime over TCP: load-sensitive (pytest-rerunfailures)
def test_realtime_over_tcp_answers_within_the_window():
    port = free_port()
    bench = start_bench(port, rate=50.0)
    bus = TcpBus(f"127.0.0.1:{port}")
    try:
        plant = CanPlant(bus, 50.0, BenchProtocol(), realtime=True, answer_window=0.9)
        plant.initial_state()
        late = 0
        for k in range(50):  # 1 s at 50 Hz
            t_next = time.monotonic() + 0.02
            try:
                plant.step(DriverCommandSample(k, 0.5, 0.0, 0.5), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
            except BenchLate:
                late += 1
                break
            time.sleep(max(0.0, t_next - time.monotonic()))
        assert late == 0, f"answer time p99 {plant.link_values()['can_answer_p99_ms']:.1f} ms"
        assert plant.state.step == 50 and plant.state.vehicle_speed > 0.0
    finally:
        bus.shutdown()
        bench.kill()
        bench.wait()
