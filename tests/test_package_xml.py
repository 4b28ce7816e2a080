"""package.xml of every package declares every dependency (issue 28): each third-party module
its sources import (ast, lazy imports inside functions included) is an exec_depend with its rosdep
key, or, where ros/rosdistro has no key for it, a ``<hhbus_pip_depend>`` of the package's
``<export>`` (pinned in requirements.txt); every hhbus package and ROS interface package it
imports is an exec_depend too. catkin_pkg (what colcon and rosdep read) parses every file."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))

#: import name -> rosdep key (ros/rosdistro rosdep/python.yaml, checked 2026-12)
ROSDEP = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
          "matplotlib": "python3-matplotlib", "numba": "python3-numba", "psutil": "python3-psutil",
          "lxml": "python3-lxml", "pandas": "python3-pandas", "can": "python3-can",
          "cantools": "python3-cantools-pip", "rosbags": "python3-rosbags-pip"}
#: import name -> PyPI distribution, where rosdistro has no key (pip, requirements.txt)
PIP_ONLY = {"pyarrow": "pyarrow", "mcap": "mcap", "zstandard": "zstandard", "lz4": "lz4", "dask": "dask",
            "distributed": "distributed", "skfuzzy": "scikit-fuzzy", "control": "control", "asammdf": "asammdf",
            "fmpy": "fmpy", "pythonfmu": "pythonfmu", "foxglove": "foxglove-sdk", "backports": "backports.zstd"}
#: the standard library of a later Python (imported where present, else the backport above)
LATER_STDLIB = {"compression"}
#: ROS packages imported as Python modules (the message packages, rclpy)
ROS = {"rclpy", "std_msgs", "diagnostic_msgs", "rosgraph_msgs", "builtin_interfaces", "rcl_interfaces",
       "lifecycle_msgs", "launch", "launch_ros"}


def _imports(package: str) -> set[str]:
    names: set[str] = set()
    for path in (SRC / package).rglob("*.py"):
        if "launch" in path.parts:  # the launch file: for a full ROS 2 install, declared below
            continue
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in LATER_STDLIB
            and n not in ("setuptools", package)}


def _declared(package: str) -> tuple[set[str], set[str]]:
    root = ET.parse(SRC / package / "package.xml").getroot()
    deps = {e.text.strip() for tag in ("depend", "exec_depend", "build_depend", "build_export_depend")
            for e in root.findall(tag)}
    pip = {e.text.strip() for e in root.findall("export/hhbus_pip_depend")}
    return deps, pip


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_what_the_sources_import(package):
    deps, pip = _declared(package)
    missing = []
    for name in sorted(_imports(package)):
        if name in ROSDEP:
            ok = ROSDEP[name] in deps
        elif name in PIP_ONLY:
            ok = PIP_ONLY[name] in pip
        elif name.startswith("hhbus_") or name in ROS:
            ok = name in deps
        else:
            ok = False
            name += " (unknown to this test: add it to ROSDEP or PIP_ONLY)"
        if not ok:
            missing.append(name)
    assert not missing, f"{package}/package.xml does not declare: {missing}"


@pytest.mark.parametrize("package", PACKAGES)
def test_catkin_pkg_parses_it(package):
    from catkin_pkg.package import parse_package
    pkg = parse_package(SRC / package / "package.xml")
    assert pkg.name == package


def test_pip_dependencies_are_pinned():
    pinned = {line.split("==")[0].strip().lower() for line in (ROOT / "requirements.txt").read_text().splitlines()
              if "==" in line and not line.lstrip().startswith("#")}
    for package in PACKAGES:
        for dist in _declared(package)[1]:
            assert dist.lower() in pinned, f"{package}: {dist} is not pinned in requirements.txt"
