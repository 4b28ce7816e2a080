"""Lifecycle (managed) nodes (issue 28): ./hhbus run configures, then activates, every node over its
change_state service; a node started by hand configures itself once built and activates when its
discovery gate opens; each deactivates and cleans up when the run ends; /<node>/get_state says where it is."""
from __future__ import annotations

import json
import subprocess
import sys

from graph_support import graph_env, hhbus_run, read_json, requires_ros, unique_domain_id

pytestmark = requires_ros

GET_STATE = """
import json, sys, rclpy
from lifecycle_msgs.srv import GetState
rclpy.init()
node = rclpy.create_node("lifecycle_client")
out = {}
for arg in sys.argv[1:]:  # NAME:EXPECTED: asked until the node is there, or 30 s have passed
    name, expected = arg.split(":")
    client = node.create_client(GetState, f"/{name}/get_state")
    assert client.wait_for_service(timeout_sec=60), name
    deadline = node.get_clock().now().nanoseconds + 30e9
    while True:
        fut = client.call_async(GetState.Request())
        rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
        label = fut.result().current_state.label
        if label == expected or node.get_clock().now().nanoseconds > deadline:
            break
    out[name] = label
print(json.dumps(out))
"""


def test_a_node_is_inactive_until_its_gate_opens_then_active(tmp_path):
    """Two plant nodes on one domain: one waits for a cycle node that never comes (its gate stays
    shut: inactive), the other expects nothing (its gate opens: active)."""
    env = graph_env(unique_domain_id())
    common = ["-p", "step_timeout_s:=0.0", "-p", "expected_publishers.driver:=0", "-p", "expected_publishers.hst:=0"]
    waiting = subprocess.Popen([sys.executable, "-m", "hhbus_plant.plant_node", "--ros-args", "-r", "__node:=waiting_plant",
                                *common, "-p", "expected_publishers.reference:=1"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    running = subprocess.Popen([sys.executable, "-m", "hhbus_plant.plant_node", "--ros-args", "-r", "__node:=open_plant",
                                *common, "-p", "expected_publishers.reference:=0"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # the open one first: once it is active, the waiting one has had the same time to open
        r = subprocess.run([sys.executable, "-c", GET_STATE, "open_plant:active", "waiting_plant:inactive"], env=env,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-3000:]
        states = json.loads(r.stdout.strip().splitlines()[-1])
    finally:
        for p in (waiting, running):
            p.terminate()
            p.wait(30)
    assert states == {"waiting_plant": "inactive", "open_plant": "active"}


def test_the_launcher_brings_every_node_to_active_and_each_passes_through_its_states(tmp_path):
    """./hhbus run drives configure, then activate, over each node's change_state (the plant last);
    the nodes wait for it (lifecycle_managed) and pass through the five states."""
    out = tmp_path / "run"
    r = hhbus_run(out, "--cycle", "sort1", "--duration", "5", "--no-plots")
    assert r.returncode == 0, r.stderr
    driven = read_json(out / "logs" / "lifecycle.json")
    assert driven["driven_by"] == "launcher"
    seconds = driven["seconds"]
    assert set(seconds) == {"recorder_node", "cycle_node", "driver_node", "hst_ctrl_node", "plant_node"}
    for name, t in seconds.items():
        assert 0 < t["configure"] <= t["activate"], name
        assert t["activate"] <= seconds["plant_node"]["activate"], name  # the plant is activated last
    for node in ("recorder", "cycle", "driver", "hst_ctrl", "plant"):
        stats = read_json(out / "logs" / f"{node}.stats.json")
        assert stats["lifecycle_managed"] is True, node
        assert stats["lifecycle"] == ["unconfigured", "inactive", "active", "inactive", "unconfigured"], node


BROKEN_STRATEGY = """
from hhbus_hst_ctrl.strategies import Strategy


class Broken(Strategy):
    name = "broken"

    def __init__(self, *args, **kwargs):
        raise RuntimeError("no calibration file for this bench")
"""


def test_a_node_that_fails_configure_fails_the_launch_with_a_clear_error(tmp_path):
    """A strategy plugin whose constructor raises: the controller refuses configure (it stays
    unconfigured, the reason in its log), the launcher names the node and the reason in one error
    line, exit 2, nothing written."""
    plugin = tmp_path / "broken.py"
    plugin.write_text(BROKEN_STRATEGY)
    out = tmp_path / "run"
    r = hhbus_run(out, "--cycle", "sort1", "--duration", "2", "--no-plots", "--strategy", f"{plugin}:Broken")
    assert r.returncode == 2, r.stderr
    lines = [line for line in r.stderr.strip().splitlines() if line.startswith("hhbus")]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("hhbus: error: node hst_ctrl_node failed to configure: strategy plugin"), lines[0]
    assert "RuntimeError: no calibration file for this bench" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".run.tmp-*"))


def test_a_node_started_by_hand_configures_itself_and_a_failed_configure_is_exit_2(tmp_path):
    """The fallback (no manager: a node started by hand, the launch file): configure right after it is
    built; a refused configure is one error line and exit status 2, as a bad parameter."""
    plugin = tmp_path / "broken.py"
    plugin.write_text(BROKEN_STRATEGY)
    r = subprocess.run([sys.executable, "-m", "hhbus_hst_ctrl.hst_ctrl_node", "--ros-args", "-p",
                        f"strategy:={plugin}:Broken"], env=graph_env(unique_domain_id()), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "error: strategy plugin" in r.stderr and "no calibration file for this bench" in r.stderr
