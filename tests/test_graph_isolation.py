"""Runs that keep to themselves (issue 19): concurrent runs each in a DDS domain of their own,
strangers refused at the gate, a killed run's domain free again."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graph_support import ROOT, graph_env, read_json, requires_ros, wait_for, work_dir

pytestmark = requires_ros

DURATION = "3"


def _run_argv(out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet",
            "--duration", DURATION, "--no-plots", *args]


def _env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("ROS_DOMAIN_ID", None)  # an isolated run chooses its own
    return env


def _graph_messages(bag: Path) -> dict[str, list[bytes]]:
    """Every /hhbus and /clock message of a bag (serialized bytes, in log order); /diagnostics carry
    wall-clock figures and differ between any two runs."""
    from mcap.reader import make_reader
    out: dict[str, list[bytes]] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic != "/diagnostics":
                out.setdefault(channel.topic, []).append(bytes(message.data))
    return out


def _without_resends(messages: dict[str, list[bytes]]) -> dict[str, list[bytes]]:
    return {t: [m for i, m in enumerate(ms) if i == 0 or m != ms[i - 1]] for t, ms in messages.items()}


def _resend_only(a: dict, b: dict) -> bool:
    """Counts that differ only by the contract's start-up resends (checked on the messages below)."""
    return all(abs(a["messages_per_topic"][t] - n) <= 2 for t, n in b["messages_per_topic"].items()
               if t != "/diagnostics")


def test_two_runs_together_each_equal_their_solo_run(tmp_path):
    cycles = ("sort1", "sort2")
    solo = {}
    for cycle in cycles:
        out = tmp_path / f"solo_{cycle}"
        r = subprocess.run(_run_argv(out, "--cycle", cycle), env=_env(), capture_output=True, text=True,
                           timeout=240)
        assert r.returncode == 0, r.stderr
        solo[cycle] = out
    procs = {c: subprocess.Popen(_run_argv(tmp_path / f"together_{c}", "--cycle", c), env=_env(),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cycles}
    for cycle, proc in procs.items():
        _out, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, f"{cycle}: {err}"
    domains = set()
    for cycle in cycles:
        a, b = read_json(solo[cycle] / "summary.json"), read_json(tmp_path / f"together_{cycle}" / "summary.json")
        assert b["energy_electric_kwh"] == a["energy_electric_kwh"]
        # /diagnostics is 1 Hz of wall clock: its count follows the machine's load, not the graph
        graph_topics = lambda s: {t: n for t, n in s["messages_per_topic"].items() if t != "/diagnostics"}  # noqa: E731
        assert graph_topics(b) == graph_topics(a) or _resend_only(a, b)
        assert isinstance(b["ros_domain_id"], int)
        domains.add(b["ros_domain_id"])
        assert (_without_resends(_graph_messages(tmp_path / f"together_{cycle}" / "bag"))
                == _without_resends(_graph_messages(solo[cycle] / "bag")))
        assert not b.get("strangers")
    assert len(domains) == 2  # run together, they held two different domains


def _wait_until_visible(domain: int, topic: str, timeout: float = 30.0) -> None:
    """Until a fresh participant on `domain` sees a publisher of `topic` (the stray is discoverable)."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("hhbus_test_watch", context=context)
    try:
        wait_for(lambda: node.count_publishers(topic) >= 1, timeout, f"a publisher of {topic} on domain {domain}")
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.parametrize("processes", ["composed", "separate"])
def test_stranger_on_a_joined_domain_is_refused_and_named(tmp_path, processes):
    """The stray is up before the run: a joined domain's gates wait for the DDS discovery of
    participants already there (graph_parameters.DISCOVERY_WINDOW_S), so the stray is seen at the gate."""
    from hhbus_bringup.domains import lease_domain
    from hhbus_node_shell.stray import start as start_stray
    lease = lease_domain().share()  # a domain the test joins, like a bench's
    stray = start_stray(graph_env(lease.domain_id))  # returns once it is up
    try:
        _wait_until_visible(lease.domain_id, "/hhbus/driver/command")
        out = tmp_path / "run"
        r = subprocess.run(_run_argv(out, "--domain", str(lease.domain_id), "--processes", processes), env=_env(),
                           capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert "/hhbus/driver/command" in r.stderr and "stray_pedal" in r.stderr, r.stderr
        assert not out.exists()  # nothing recorded
        assert not list(tmp_path.glob(".run.tmp-*"))
    finally:
        stray.kill()
        stray.wait(10)
        lease.release()


def test_sigkilled_run_leaves_its_domain_free(tmp_path):
    from hhbus_bringup.domains import domain_is_free
    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", "--duration", "60"]
    proc = subprocess.Popen(argv, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    work = work_dir(out, proc.pid)
    pids = wait_for(lambda: (work / "pids.json").is_file() and read_json(work / "pids.json"), 60, "pids.json")
    domain = pids["ros_domain_id"]
    wait_for(lambda: (work / "bag").is_dir(), 60, "the recorder's bag")
    assert not domain_is_free(domain)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    wait_for(lambda: domain_is_free(domain), 15, f"domain {domain} to be free after SIGKILL")
    for name, pid in pids.items():
        if name == "ros_domain_id":
            continue
        wait_for(lambda: not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
                 or " Z " in Path(f"/proc/{pid}/stat").read_text(), 10, f"{name} ({pid}) to end")
