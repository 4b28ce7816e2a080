"""``hhbus info``: the parameter set in force and the software environment.

Prints every bus parameter (SI units, as loaded and validated by
hhbus_plant.params.load_parameters) with its source directory and hash, then the
ROS distribution, middleware, Python, the hhbus packages and the library versions.
``--json`` prints the same as one JSON object.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "info"

#: distributions whose versions are reported (PyPI names)
LIBRARIES = (
    "ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-rmw-fastrtps-cpp",
    "ros-fastrtps", "colcon-common-extensions", "numpy", "scipy", "scikit-fuzzy",
    "matplotlib", "PyYAML", "mcap", "rosbags", "pytest", "hypothesis",
)

HHBUS_PACKAGES = ("hhbus_msgs", "hhbus_plant", "hhbus_fuzzy", "hhbus_driver",
                  "hhbus_hst_ctrl", "hhbus_bringup")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="print the parameter set and the environment",
                              description=__doc__.split("\n\n")[1] if __doc__ else None)
    add_maps_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-params", action="store_true", help="environment only")
    p.set_defaults(_run=run)
    return p


def _plain(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        for name in dir(type(value)):  # derived quantities (properties) too
            if isinstance(getattr(type(value), name, None), property):
                try:
                    out[name] = _plain(getattr(value, name))
                except Exception:  # a property that cannot be computed is left out
                    pass
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _hhbus_package_versions() -> dict[str, str | None]:
    """Version of each hhbus colcon package from its installed package.xml (ament index)."""
    out: dict[str, str | None] = {}
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for pkg in HHBUS_PACKAGES:
        version = None
        for prefix in prefixes:
            xml = prefix / "share" / pkg / "package.xml"
            if xml.is_file():
                try:
                    version = ET.parse(xml).getroot().findtext("version")
                except ET.ParseError:
                    version = "unreadable package.xml"
                break
        out[pkg] = version
    return out


def _git_describe(root: Path) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"],
                           capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout.strip() or None


def environment() -> dict:
    from hhbus_bringup.cli import repo_root  # deferred: hhbus_bringup.cli imports this module (a circle at the top)

    root = repo_root()
    return {
        "repository": str(root),
        "code_version": _git_describe(root),
        "ros_distro": os.environ.get("ROS_DISTRO"),
        "rmw_implementation": os.environ.get("RMW_IMPLEMENTATION"),
        "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0 (default)"),
        "python": f"{platform.python_implementation()} {platform.python_version()} ({sys.executable})",
        "platform": platform.platform(),
        "hhbus_packages": _hhbus_package_versions(),
        "libraries": {d: _version(d) for d in LIBRARIES},
    }


def parameters(directory) -> dict:
    from hhbus_plant.params import load_parameters  # deferred: numpy (CLI startup); raises ParameterError

    return _plain(load_parameters(directory))


def _print_tree(data, indent: int = 0) -> None:
    pad = "  " * indent
    for key, value in data.items():
        if isinstance(value, dict):
            print(f"{pad}{key}:")
            _print_tree(value, indent + 1)
        else:
            if isinstance(value, float):
                value = f"{value:.6g}"
            print(f"{pad}{key}: {value if value is not None else '-'}")


def run(args: argparse.Namespace) -> int:
    out: dict = {}
    if not args.no_params:
        out["parameters"] = parameters(data_directory(args))
    out["environment"] = environment()
    if args.json:
        json.dump(out, sys.stdout, indent=2, sort_keys=False)
        sys.stdout.write("\n")
    else:
        if "parameters" in out:
            print("parameters (SI units):")
            _print_tree(out["parameters"], 1)
        print("environment:")
        _print_tree(out["environment"], 1)
    return 0
