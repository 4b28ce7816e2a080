"""Node defaults in one place (issue 12): each node's declare() calls.

config/<node>.yaml must say what the node declares (values too, but for use_sim_time, false for every
node: lockstep time comes from the message stamps, and the discovery-gate counts, which are the full graph's);
those counts must be what hhbus_bringup.graph_parameters derives from its wiring table; the
wiring table must be what the node modules subscribe; the launcher's run options default to the
nodes' own defaults.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from graph_support import requires_ros
from hhbus_bringup import graph_parameters as gp

pytestmark = requires_ros

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
NODE_CLASSES = {"recorder": "RecorderNode", "cycle": "CycleNode", "driver": "DriverNode",
                "hst_ctrl": "HstCtrlNode", "plant": "PlantNode"}
GATE_PREFIXES = ("expected_subscribers.", "expected_publishers.")
SUBSCRIBED: dict[str, set[str]] = {}  # node -> topic keys of the subscriptions it made (filled by `declared`)


def _flatten(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _config(node: str) -> dict:
    name = gp.ROS_NAMES[node]
    data = yaml.safe_load((ROOT / "config" / f"{name}.yaml").read_text())
    return _flatten(data[name]["ros__parameters"])


@pytest.fixture(scope="module")
def declared(tmp_path_factory):
    """Every node built in this process with no parameter but the recorder's output: its
    declared parameters and their defaults. The default data directory is a copy of maps/ with a
    coarse map of its own ($HHBUS_MAPS_DIR), so the test does not depend on the committed map."""
    import importlib
    import os
    import shutil

    import rclpy

    from hhbus_plant.maps import build_optimal_map, save_map
    from hhbus_plant.params import load_parameters

    data = tmp_path_factory.mktemp("data") / "maps"
    shutil.copytree(ROOT / "maps", data)
    save_map(build_optimal_map(load_parameters(data), 12, 12, 11, 11), data / "optimal_map.npz")
    previous = os.environ.get("HHBUS_MAPS_DIR")
    os.environ["HHBUS_MAPS_DIR"] = str(data)
    out_dir = tmp_path_factory.mktemp("recorder") / "bag"
    rclpy.init(args=["test", "--ros-args", "-p", f"output:={out_dir}"])
    from hhbus_node_shell.topics import TOPIC_KEYS

    result = {}
    try:
        bare = rclpy.create_node("bare")  # rclpy's own parameters (use_sim_time ...)
        builtin = set(bare._parameters) - {"use_sim_time"}
        bare.destroy_node()
        for node, cls in NODE_CLASSES.items():
            instance = getattr(importlib.import_module(gp.MODULES[node]), cls)()
            try:
                instance.trigger_configure()  # as run_nodes or the launcher: the endpoints are made at configure
                result[node] = {name: p.value for name, p in instance._parameters.items() if name not in builtin}
                SUBSCRIBED[node] = {TOPIC_KEYS[sub.topic_name] for sub in instance.subscriptions}
            finally:
                instance.destroy_node()
    finally:
        rclpy.try_shutdown()
        if previous is None:
            os.environ.pop("HHBUS_MAPS_DIR", None)
        else:
            os.environ["HHBUS_MAPS_DIR"] = previous
    return result


@pytest.mark.parametrize("node", gp.NODES)
def test_config_file_says_what_the_node_declares(declared, node):
    config = _config(node)
    ours = dict(declared[node])
    assert set(config) == set(ours), (f"config/{gp.ROS_NAMES[node]}.yaml keys differ from the node's declared "
                                      f"parameters: only in config {sorted(set(config) - set(ours))}, only "
                                      f"declared {sorted(set(ours) - set(config))}")
    for key, value in config.items():
        if key == "use_sim_time" or key.startswith(GATE_PREFIXES):
            continue
        if node == "recorder" and key == "output":
            continue  # overridden to a temporary directory here
        assert ours[key] == value, f"{gp.ROS_NAMES[node]}: {key} = {value!r} in config, declared {ours[key]!r}"
    assert config["use_sim_time"] is False  # no node follows /clock: lockstep time comes from the stamps (issue 15)


@pytest.mark.parametrize("node", gp.NODES)
def test_config_gate_counts_are_the_full_graph_s(declared, node):
    """The counts graph_parameters derives for the full graph; a gate count it leaves alone keeps
    the node's declared default in the config too."""
    gate = {k: v for k, v in _config(node).items() if k.startswith(GATE_PREFIXES)}
    derived = _flatten(gp.gate_parameters(node, set(gp.NODES), "lockstep", probe=False))
    assert {k: gate[k] for k in derived} == derived
    assert {k: v for k, v in gate.items() if k not in derived} == \
           {k: declared[node][k] for k in gate if k not in derived}


def test_launcher_counts_add_the_probe():
    full = set(gp.NODES)
    for node in ("cycle", "driver", "hst_ctrl", "plant"):
        with_probe = gp.gate_parameters(node, full, "lockstep")["expected_subscribers"]
        alone = gp.gate_parameters(node, full, "lockstep", probe=False)["expected_subscribers"]
        assert with_probe["diagnostics"] == alone["diagnostics"] + 1
        assert {k: v for k, v in with_probe.items() if k != "diagnostics"} == \
               {k: v for k, v in alone.items() if k != "diagnostics"}
    # without a local plant the probe follows the state and the bench plant still counts
    bench = full - {"plant"}
    assert gp.gate_parameters("cycle", bench, "lockstep")["expected_subscribers"]["reference"] == 3
    assert gp.subscriber_count("state", bench, "lockstep", probe=True) == 5
    # realtime: no use_sim_time; the plant's (unused) /clock publisher still has the recorder's subscription
    assert gp.gate_parameters("plant", full, "realtime")["expected_subscribers"]["clock"] == 1
    # lockstep: the recorder's alone too (the other nodes take time from the stamps they answer)
    assert gp.gate_parameters("plant", full, "lockstep")["expected_subscribers"]["clock"] == 1


@pytest.mark.parametrize("node", gp.NODES)
def test_wiring_table_is_what_the_nodes_subscribe(declared, node):
    """graph_parameters.SUBSCRIBES against the subscriptions each node, built, really has."""
    assert set(gp.SUBSCRIBES[node]) == SUBSCRIBED[node]


def test_run_options_default_to_the_nodes_defaults(declared):
    from hhbus_bringup.launcher import RunConfig

    cfg = RunConfig()
    owners = {"rate_hz": "plant", "mode": "plant", "step_timeout_s": "plant", "stale_periods": "plant",
              "executor": "plant", "maps_dir": "plant", "plant_model": "plant", "cycle": "cycle", "duration_s": "cycle",
              "strategy": "hst_ctrl", "regeneration": "hst_ctrl", "coast_policy": "hst_ctrl",
              "driver_variant": "driver"}
    for name, node in owners.items():
        assert getattr(cfg, name) == declared[node][name], name
    for node in ("cycle", "driver", "hst_ctrl"):
        assert declared[node]["rate_hz"] == cfg.rate_hz and declared[node]["executor"] == cfg.executor
    assert {f.name for f in dataclasses.fields(cfg)} >= set(owners)
