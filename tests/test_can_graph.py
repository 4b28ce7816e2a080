"""The CAN gateway on the graph: it is the plant (the conformance suite passes against it, the bench
in another process over the loopback CAN segment), and in realtime a silent bench puts it in the
contract's safe state within two periods, reported on /diagnostics, exit 4."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cantools")

from graph_support import graph_env, requires_ros, unique_domain_id  # noqa: E402

pytestmark = requires_ros
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_bench(port: int, rate: float) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.cli", "can-bench", "--can-interface", "tcp",
                             "--can-channel", f"127.0.0.1:{port}", "--rate", f"{rate:g}", "--seconds", "200"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    if "Ctrl-C stops" not in line:
        proc.kill()
        raise AssertionError(f"can-bench did not start: {line}")
    return proc


def gateway_command(port: int) -> list[str]:
    return [sys.executable, "-m", "hhbus_can_bench.gateway_node", "--ros-args",
            "-p", "can_interface:=tcp", "-p", f"can_channel:=127.0.0.1:{port}"]


def test_the_plant_contract_suite_passes_against_the_gateway():
    port = free_port()
    bench = start_bench(port, 100.0)
    try:
        env = dict(os.environ, HHBUS_PLANT_EXECUTABLE=" ".join(gateway_command(port)))
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            str(ROOT / "tests" / "test_graph_plant_contract.py")],
                           env=env, capture_output=True, text=True, timeout=240, cwd=ROOT)
        assert r.returncode == 0, r.stdout[-3000:]
    finally:
        bench.kill()
        bench.wait()


@pytest.mark.flaky(reruns=2)  # realtime: two 10 ms periods, load-sensitive on a shared 2-core machine
def test_a_silent_bench_puts_the_gateway_in_the_safe_state_within_two_periods(tmp_path):
    from test_graph_plant_contract import Bench

    rate = 25.0  # a 40 ms period: a loaded 2-core machine's scheduling stays inside the answer window
    port = free_port()
    bench_proc = start_bench(port, rate)
    domain = unique_domain_id()
    params = tmp_path / "gateway.yaml"
    params.write_text("plant_node:\n  ros__parameters:\n    mode: realtime\n    rate_hz: 25.0\n"
                      "    step_timeout_s: 30.0\n    fault_exit_after_s: 0.5\n    stats_file: "
                      f"{tmp_path / 'stats.json'}\n    expected_subscribers:\n      state: 1\n")
    graph = Bench(domain)
    log = open(tmp_path / "gateway.log", "wb")
    gateway = subprocess.Popen([*gateway_command(port), "--params-file", str(params)], env=graph_env(domain),
                               stdout=log, stderr=subprocess.STDOUT)
    try:
        graph.spin_until(lambda: graph.states, 60, "state 0")
        answered = -1
        killed_at = None
        deadline = time.monotonic() + 30
        while gateway.poll() is None and time.monotonic() < deadline:
            graph.executor.spin_once(timeout_sec=0.002)
            k = graph.states[-1].step
            if k > answered:  # the rest of the graph answers every state at once
                graph.send(k, accelerator=0.4, motor=1.0, pump=1.0, speed=5.0)
                answered = k
            if killed_at is None and k >= 25:  # 1 s of driving, then the bench dies
                os.kill(bench_proc.pid, signal.SIGKILL)
                killed_at = time.monotonic()
        assert killed_at is not None, ("the run never reached step 25: "
                                       + (tmp_path / "gateway.log").read_text()[-1500:]
                                       + ((tmp_path / "stats.json").read_text() if (tmp_path / "stats.json").exists() else ""))
        assert gateway.wait(timeout=20) == 4
        graph.spin_for(0.3)
    finally:
        if gateway.poll() is None:
            gateway.kill()
        if bench_proc.poll() is None:
            bench_proc.kill()
        log.close()
        graph.close()
    silent = [st for d in graph.diags for st in d.status if st.message.startswith("bench silent")]
    assert silent, (tmp_path / "gateway.log").read_text()[-2000:]
    values = {kv.key: kv.value for kv in silent[0].values}
    silent_ms = float(values["silent_ms"])
    period_ms = 1e3 / rate
    # the last state came at most one period before the first unanswered tick; the fault latches at
    # the second unanswered tick's answer window: within two periods (+ the window, + scheduling)
    assert silent_ms <= 2.0 * period_ms + 0.8 * period_ms + 15.0, silent_ms
    assert values["safe_state"] == "True" and values["stale.count"] == "1" and values["stale.0"] == "bench"
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["exit_code"] == 4 and stats["values"]["can_bad_frames"] == 0
    print(f"silent bench -> safe state after {silent_ms:.1f} ms ({silent_ms / period_ms:.2f} periods at {rate:g} Hz)")


def test_a_lockstep_run_over_can_equals_the_quantised_loop_and_the_plant_within_the_dbc(tmp_path):
    """``./hhbus run --plant can`` (lockstep, the bench in another process over the loopback segment):
    the recorded states equal the in-process loop with the DBC's quantisation bit for bit, and the
    plant node's loop within the closed-loop bound of tests/test_can_virtual.py."""
    import math

    import numpy as np

    from graph_support import hhbus_run
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.bag import read_messages
    from hhbus_can_bench.can_plant import QuantisedPlant
    from hhbus_can_bench.protocol import BenchProtocol
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.params import load_parameters

    port = free_port()
    bench = start_bench(port, 100.0)
    try:
        r = hhbus_run(tmp_path / "run", "--cycle", "sort1", "--duration", "2", "--plant", "can",
                      "--can-interface", "tcp", "--can-channel", f"127.0.0.1:{port}", "--no-plots", timeout=200)
    finally:
        bench.kill()
        bench.wait()
    assert r.returncode == 0, r.stderr[-2000:]
    states = {}
    for _topic, _ts, msg in read_messages(tmp_path / "run" / "bag", ["/hhbus/plant/state"]):
        states.setdefault(int(msg.step), msg)
    params, protocol = load_parameters(), BenchProtocol()
    cycle = truncate_cycle(load_cycle("sort1", dt=0.01), 2.0)
    quantised = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=QuantisedPlant(make_plant(params, 0.01), protocol))
    direct = run_closed_loop(cycle, "fuzzy", params, dt=0.01, plant=make_plant(params, 0.01))
    assert sorted(states) == [s.step for s in quantised.states]
    for s in quantised.states:
        m = states[s.step]
        for name in protocol.state_signals:
            a, b = getattr(m, name), getattr(s, name)
            assert a == b or (isinstance(b, float) and math.isnan(a) and math.isnan(b)), (s.step, name, a, b)
    for name in ("vehicle_speed", "emotor_speed", "pressure", "energy_electric"):
        a = np.array([getattr(states[s.step], name) for s in direct.states])
        b = direct.series(name)
        lsb = protocol.state_signals[name].factor
        assert np.nanmax(np.abs(a - b)) <= max(1000 * lsb, 1e-5 * np.nanmax(np.abs(b))), name
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ok"
    stats = json.loads((tmp_path / "run" / "logs" / "plant.stats.json").read_text())
    load = stats["values"]["can_bus_load_pct"]
    assert abs(load - 100 * protocol.bus_load(100.0)) < 0.5, load  # measured = the DBC's figure
