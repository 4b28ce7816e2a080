"""The launch file for a full ROS 2 install (issue 28): the wheels here have no ``launch`` package,
so it is checked without running it: it compiles, and every package, executable, parameter file,
parameter and profile it names exists (tests/test_install_tree.py: setup.py installs it and the
config/ it reads to share/hhbus_bringup)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
LAUNCH = SRC / "hhbus_bringup" / "launch" / "hhbus.launch.py"


def _literal(name: str):
    tree = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{name} not found in {LAUNCH}")


def test_launch_file_compiles_and_defines_generate_launch_description():
    code = compile(LAUNCH.read_text(), str(LAUNCH), "exec")
    assert "generate_launch_description" in code.co_names or "generate_launch_description" in LAUNCH.read_text()
    tree = ast.parse(LAUNCH.read_text())
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {"launch", "launch_ros.actions", "ament_index_python.packages"} <= imported


def _console_scripts(package: str) -> set[str]:
    text = (SRC / package / "setup.py").read_text()
    return set(re.findall(r"'(\w+) = [\w.]+:main'", text))


def test_every_node_it_starts_exists_with_its_parameter_file():
    nodes = _literal("NODES")
    assert [n[2] for n in nodes] == ["recorder_node", "cycle_node", "driver_node", "hst_ctrl_node", "plant_node"]
    for package, executable, node_name, params in nodes:
        assert executable in _console_scripts(package), (package, executable)
        data = yaml.safe_load((ROOT / "config" / params).read_text())
        assert list(data) == [node_name], params
    configs = {n[2]: yaml.safe_load((ROOT / "config" / n[3]).read_text())[n[2]]["ros__parameters"] for n in nodes}
    for argument, (default, takers) in _literal("ARGUMENTS").items():
        assert default != "", argument  # launch_ros would pass a null parameter
        for node_name in takers:
            assert argument in configs[node_name], (argument, node_name)
            assert type(yaml.safe_load(default)) is type(configs[node_name][argument]), (argument, node_name)
    assert "output" in configs["recorder_node"]

