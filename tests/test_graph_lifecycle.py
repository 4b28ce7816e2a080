"""Lifecycle (managed) nodes (issue 28): every node configures itself once built, activates when its
discovery gate opens, deactivates and cleans up when the run ends; /<node>/get_state says where it is."""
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


def test_every_node_of_a_run_passes_through_its_states(tmp_path):
    out = tmp_path / "run"
    r = hhbus_run(out, "--cycle", "sort1", "--duration", "5", "--no-plots")
    assert r.returncode == 0, r.stderr
    for node in ("recorder", "cycle", "driver", "hst_ctrl", "plant"):
        stats = read_json(out / "logs" / f"{node}.stats.json")
        assert stats["lifecycle"] == ["unconfigured", "inactive", "active", "inactive", "unconfigured"], node
