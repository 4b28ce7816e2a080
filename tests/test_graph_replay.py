"""Open-loop replay: recorded plant states replayed into hst_ctrl_node alone give the recorded
HstCommands exactly (issue 6); replay options are validated."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graph_support import graph_env, hhbus_run, requires_ros, shared_domain_id, unique_domain_id, wait_for

pytestmark = requires_ros


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "run"
    proc = hhbus_run(out, "--cycle", "square", "--duration", "7", "--strategy", "pi", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    return out


def _wait_for_messages(bag_dir: Path, topic: str, count: int, timeout_s: float = 60.0) -> int:
    """Until the bag being written in `bag_dir` holds `count` messages on `topic` in its closed chunks
    (the recorder closes one at least every 0.5 s), or `timeout_s`; returns the count last seen."""
    import time
    from hhbus_bringup.bag import read_mcap_prefix
    seen, deadline = 0, time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        seen = 0
        for mcap in Path(bag_dir).glob("*.mcap"):
            _schemas, channels, messages, _complete = read_mcap_prefix(mcap)
            ids = {i for i, c in channels.items() if c.topic == topic}
            seen += sum(1 for m in messages if m.channel_id in ids)
        if seen >= count:
            break
        time.sleep(0.2)
    return seen


def test_replayed_states_into_controller_reproduce_its_commands(recorded, tmp_path):
    from hhbus_bringup.bag import read_messages
    domain = shared_domain_id()  # the controller and recorder under test are there; replay joins it
    env = graph_env(domain)
    params = tmp_path / "hst.yaml"
    params.write_text("hst_ctrl_node:\n  ros__parameters:\n    strategy: pi\n    rate_hz: 100.0\n"
                      "    use_sim_time: true\n    expected_subscribers:\n      hst: 1\n")
    original = {int(m.step): m for _t, _ts, m in read_messages(recorded / "bag", ["/hhbus/hst/command"])}
    bag2 = tmp_path / "commands"
    stats = {name: tmp_path / f"{name}.json" for name in ("recorder", "controller")}
    rec = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.recorder_node", "--ros-args",
                            "-p", f"output:={bag2}", "-p", "topics:=['/hhbus/hst/command']",
                            "-p", f"stats_file:={stats['recorder']}"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctrl = subprocess.Popen([sys.executable, "-m", "hhbus_hst_ctrl.hst_ctrl_node", "--ros-args",
                             "--params-file", str(params), "-p", f"stats_file:={stats['controller']}"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # replay the states (and /clock) at 20x; waits for the controller's subscription first
        rp = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "replay", str(recorded / "bag"),
                             "--topics", "/hhbus/plant/state", "/clock", "--rate", "20", "--domain", str(domain)],
                            env=env, capture_output=True, text=True, timeout=120)
        assert rp.returncode == 0, rp.stderr
        n_states = sum(1 for _ in read_messages(recorded / "bag", ["/hhbus/plant/state"]))
        assert f"/hhbus/plant/state" in rp.stdout and str(n_states) in rp.stdout
        # the controller may still be answering the last states (a loaded machine: the last 61 commands
        # were lost to an early SIGINT once): wait until the recorder holds one command per state
        _wait_for_messages(bag2, "/hhbus/hst/command", len(original))
        ctrl.send_signal(2)
        assert ctrl.wait(30) == 0
        rec.send_signal(2)
        assert rec.wait(30) == 0
    finally:
        for p in (ctrl, rec):
            if p.poll() is None:
                p.kill()
    replayed = {int(m.step): m for _t, _ts, m in read_messages(bag2, ["/hhbus/hst/command"])}
    counts = {name: json.loads(f.read_text()) if f.exists() else None for name, f in stats.items()}
    missing = sorted(set(original) - set(replayed))
    assert not missing and sorted(replayed) == sorted(original), (
        f"{len(missing)} commands missing ({missing[:1]}..{missing[-1:]}), "
        f"{len(set(replayed) - set(original))} extra; the nodes' stats: {counts}")
    fields = ("motor_displacement_fraction", "pump_displacement_fraction", "reference_emotor_speed", "valve_mode")
    for k, m in original.items():
        r = replayed[k]
        for f in fields:
            a, b = getattr(m, f), getattr(r, f)
            assert a == b or (a != a and b != b), (k, f, a, b)


def test_replay_rejects_unknown_topic_and_bad_rate(recorded):
    env = graph_env(unique_domain_id())
    for extra, text in ((["--topics", "/nope"], "/nope not in"), (["--rate", "0"], "must be > 0")):
        rp = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "replay", str(recorded / "bag"), *extra],
                            env=env, capture_output=True, text=True, timeout=60)
        assert rp.returncode == 2 and text in rp.stderr, rp.stderr
