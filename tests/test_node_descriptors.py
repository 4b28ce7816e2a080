"""Parameter descriptors and runtime changes (issue 28): every parameter a node declares has a
description (with its unit), its range and its read-only flag; a change over the set_parameters
service on a running node is applied (a runtime parameter) or refused with a reason."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from graph_support import graph_env, requires_ros, unique_domain_id, wait_for

pytestmark = requires_ros

NODE_CLASSES = {"recorder": "RecorderNode", "cycle": "CycleNode", "driver": "DriverNode",
                "hst_ctrl": "HstCtrlNode", "plant": "PlantNode"}
BUILD = """
import importlib, json, sys, rclpy
from hhbus_bringup import graph_parameters as gp
rclpy.init(args=["x", "--ros-args", "-p", "output:=" + sys.argv[1]])
classes = json.loads(sys.argv[2])
bare = rclpy.create_node("bare")
builtin = set(bare._parameters)
bare.destroy_node()
out = {}
for node, cls in classes.items():
    inst = getattr(importlib.import_module(gp.MODULES[node]), cls)()
    out[node] = {n: {"description": d.description, "read_only": d.read_only,
                     "float_range": [[r.from_value, r.to_value] for r in d.floating_point_range],
                     "int_range": [[r.from_value, r.to_value] for r in d.integer_range],
                     "type": type(inst.get_parameter(n).value).__name__}
                 for n, d in inst._descriptors.items() if n not in builtin}
    inst.destroy_node()
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def descriptors(tmp_path_factory):
    bag = tmp_path_factory.mktemp("recorder") / "bag"
    r = subprocess.run([sys.executable, "-c", BUILD, str(bag), json.dumps(NODE_CLASSES)],
                       env=graph_env(unique_domain_id()), capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_every_parameter_has_a_descriptor(descriptors):
    from hhbus_node_shell.parameters import spec_of
    missing = [f"{node}.{name}" for node, params in descriptors.items() for name in params if spec_of(name) is None]
    assert not missing, f"parameters without a spec in hhbus_node_shell.parameters.SPECS: {missing}"
    count = 0
    for node, params in descriptors.items():
        for name, d in params.items():
            count += 1
            spec = spec_of(name)
            assert d["description"] == spec.description and d["read_only"] == spec.read_only, (node, name)
            if spec.low is not None and d["type"] in ("int", "float"):
                ranges = d["int_range"] if d["type"] == "int" else d["float_range"]
                assert ranges == [[spec.low, spec.high]], (node, name, d)
    assert count >= 42  # issue 28 counted 42 parameters


def test_descriptions_say_the_unit_where_the_name_does():
    from hhbus_node_shell.parameters import SPECS
    for name, spec in SPECS.items():
        if name.endswith("_s"):
            assert " s " in f" {spec.description} " or "s " in spec.description, name
        if name.endswith("_hz"):
            assert "Hz" in spec.description, name


SET = """
import json, sys, rclpy
from rclpy.parameter import Parameter
from rcl_interfaces.srv import SetParameters, GetParameters
rclpy.init()
node = rclpy.create_node("param_client")
setter = node.create_client(SetParameters, "/plant_node/set_parameters")
getter = node.create_client(GetParameters, "/plant_node/get_parameters")
assert setter.wait_for_service(timeout_sec=60) and getter.wait_for_service(timeout_sec=60)
out = []
for name, value in json.loads(sys.argv[1]):
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    fut = setter.call_async(req)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
    res = fut.result().results[0]
    fut = getter.call_async(GetParameters.Request(names=[name]))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
    now = Parameter.from_parameter_msg(type("P", (), {"name": name, "value": fut.result().values[0]})()).value
    out.append([name, res.successful, res.reason, now])
print(json.dumps(out))
"""


def test_set_parameters_on_a_running_node_applies_or_refuses(tmp_path):
    """A plant node waiting for its graph: step_timeout_s is applied (the node logs the change), a
    read-only parameter and an out-of-range value are refused with a reason, the value unchanged."""
    env = graph_env(unique_domain_id())
    plant = subprocess.Popen([sys.executable, "-m", "hhbus_plant.plant_node", "--ros-args", "-p", "step_timeout_s:=5.0"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        changes = [["step_timeout_s", 7.5], ["rate_hz", 50.0], ["safe_brake_pedal", 1.5], ["mode", "realtime"]]
        r = subprocess.run([sys.executable, "-c", SET, json.dumps(changes)], env=env, capture_output=True,
                           text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-3000:]
        results = {name: (ok, reason, now) for name, ok, reason, now in json.loads(r.stdout.strip().splitlines()[-1])}
    finally:
        plant.terminate()
        log, _ = plant.communicate(timeout=30)
    assert results["step_timeout_s"] == (True, "", 7.5)
    assert "parameter 'step_timeout_s': 5.0 -> 7.5, applied at runtime" in log
    ok, reason, now = results["rate_hz"]
    assert not ok and "read-only" in reason and now == 100.0
    ok, reason, now = results["safe_brake_pedal"]
    assert not ok and reason and now == 1.0  # rclpy's range check: 1.5 is outside 0..1
    ok, reason, now = results["mode"]
    assert not ok and "read-only" in reason and now == "lockstep"
