"""Who can reach the graph (issue 30): every socket of a running graph binds 127.0.0.1, and a
stranger on a command topic after the gates opened puts a realtime run into the safe state."""
from __future__ import annotations

import os
import signal
import socket
import time

import pytest

from graph_support import (read_json, requires_ros, shared_domain_id, start_hhbus_run, wait_for, work_dir)

pytestmark = requires_ros


def _sockets(pids: list[int]) -> list[tuple[int, str, str, int]]:
    """(pid, kind, local address, port) of every inet socket of these processes (psutil)."""
    import psutil
    out = []
    for pid in pids:
        try:
            conns = psutil.Process(pid).net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        for c in conns:
            kind = "udp" if c.type == socket.SOCK_DGRAM else "tcp"
            out.append((pid, kind, c.laddr.ip, c.laddr.port))
    return out


def _stepping(work) -> bool:
    from graph_support import live_state_step
    mcap = next((work / "bag").glob("*.mcap"), None) if (work / "bag").is_dir() else None
    return mcap is not None and live_state_step(mcap) > 50


def test_running_graph_listens_on_the_loopback_only(tmp_path):
    """A run of a process per node (the launcher's probe, the live view too): sockets listed while
    it runs, none on another address than 127.0.0.1; then stopped (SIGINT: the run's summary still
    written), as the rest of the cycle adds nothing to what is listed."""
    out = tmp_path / "run"
    proc = start_hhbus_run(out, "--cycle", "bogota_urban", "--duration", "100", "--processes", "separate",
                           "--no-plots", "--live", "--live-port", "0")
    try:
        work = work_dir(out, proc.pid)
        wait_for(lambda: (work / "pids.json").is_file(), 60, "the run's pids.json")
        # once the plant steps, every participant has discovered the others (all sockets are open)
        wait_for(lambda: _stepping(work), 60, "the plant stepping")
        pids = [proc.pid] + sorted({v for k, v in read_json(work / "pids.json").items() if k != "ros_domain_id"})
        assert len(pids) == 6, pids  # the launcher, recorder, cycle, driver, controller, plant
        found = _sockets(pids)
        assert proc.poll() is None, "the run ended before its sockets were listed"
        proc.send_signal(signal.SIGINT)
    finally:
        stdout, stderr = proc.communicate(timeout=400)
    assert proc.returncode == 130, stderr + stdout  # interrupted: nodes stopped, bag finalised
    assert len(found) >= 4 * 6, found  # DDS: at least 4 UDP sockets per participant
    elsewhere = [s for s in found if s[2] != "127.0.0.1"]
    assert not elsewhere, f"sockets not on the loopback: {elsewhere}"
    assert {kind for _pid, kind, _ip, _port in found} == {"udp", "tcp"}  # DDS and the live view
    assert read_json(out / "summary.json")["dds_network"] == "loopback"


# realtime: a run whose own graph misses its deadlines on a loaded machine ends before the stranger joins (passes alone; pytest-rerunfailures)
@pytest.mark.flaky(reruns=2)
def test_stranger_on_a_command_topic_puts_realtime_run_in_safe_state(tmp_path):
    """A stray DriverCommand publisher that appears after the gates opened: the plant enters its
    safe state (ERROR on /diagnostics, naming it) and the run ends non-zero, instead of going on."""
    from hhbus_node_shell.stray import start as start_stray
    from graph_support import graph_env

    domain = shared_domain_id()
    out = tmp_path / "run"
    # --stale-periods 500: on a loaded machine a late command must not be the fault that ends it
    proc = start_hhbus_run(out, "--cycle", "sort1", "--duration", "60", "--mode", "realtime", "--no-plots",
                           "--stale-periods", "500", "--domain", str(domain), domain_id=domain)
    stray = None
    try:
        work = work_dir(out, proc.pid)
        wait_for(lambda: _stepping(work), 60, "the plant stepping (gates open)")
        stray = start_stray(graph_env(domain), node_name="late_pedal", lifetime_s=60)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        if stray is not None:
            stray.kill()
            stray.wait(10)
    assert proc.returncode == 1, stderr + stdout
    assert "(exit status 5) ended the run: safe state: stranger on /hhbus/driver/command" in stderr, stderr
    assert "late_pedal" in stderr, stderr
    summary = read_json(out / "summary.json")
    assert any("late_pedal" in e for e in summary["strangers"].get("/hhbus/driver/command", [])), summary["strangers"]
    from hhbus_bringup.run_summary import plant_diagnostics
    diag = plant_diagnostics(out / "bag")
    assert diag["values"].get("fault", "").startswith("stranger on /hhbus/driver/command"), diag
    # the run stopped long before the 60 s cycle's end
    assert summary["duration_s"] < 40.0


def test_network_flag_names_an_interface_or_is_refused(tmp_path):
    from graph_support import hhbus_run
    r = hhbus_run(tmp_path / "run", "--network", "203.0.113.0/24", "--duration", "1")
    assert r.returncode == 2
    assert r.stderr.startswith("hhbus: error: argument --network: no interface of this machine is in 203.0.113.0/24")
    assert not (tmp_path / "run").exists()
    assert os.listdir(tmp_path) == []


def test_network_flag_runs_the_graph_on_that_interface_too(tmp_path):
    """--network ADDR: the run's profile allows 127.0.0.1 and ADDR (multicast discovery on them),
    every process of a separate-processes run uses it, and the run completes."""
    import psutil
    address = next((a.address for addrs in psutil.net_if_addrs().values() for a in addrs
                    if a.family == socket.AF_INET and not a.address.startswith("127.")), None)
    if address is None:
        pytest.skip("no network interface besides the loopback")
    from graph_support import hhbus_run
    out = tmp_path / "run"
    r = hhbus_run(out, "--cycle", "sort1", "--duration", "3", "--processes", "separate", "--no-plots",
                  "--network", address)
    assert r.returncode == 0, r.stderr
    summary = read_json(out / "summary.json")
    assert summary["dds_network"] == address
    profile = (out / "fastdds_profile.xml").read_text()
    assert f"<address>{address}</address>" in profile and "<address>127.0.0.1</address>" in profile
    assert summary["messages_recorded"] > 0
