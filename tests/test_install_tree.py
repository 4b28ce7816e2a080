"""An install tree can move (issue 28): hhbus_common, hhbus_plant and hhbus_bringup built by colcon
without --symlink-install, the tree moved elsewhere, then used with no repository in sight: the
data directory is share/hhbus_plant/maps of the moved tree (parameters, the optimal map with its
provenance), the loopback DDS profile and the launch file are in share/hhbus_bringup."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hhbus_common", "hhbus_plant", "hhbus_bringup")
CHECK = """
import json
from hhbus_common.data_directory import DataDirectory
from hhbus_plant.maps import load_map
from hhbus_plant.params import load_parameters
from hhbus_bringup.network import loopback_profile_path
import hhbus_common
data = DataDirectory.resolve()
params = load_parameters(data)
load_map(data.optimal_map, params)  # refuses a map whose parameters or model code differ
print(json.dumps({"module": hhbus_common.__file__, "root": str(data.root), "mass": params.vehicle.mass,
                  "profile": str(loopback_profile_path())}))
"""


def test_a_moved_install_tree_finds_its_data(tmp_path):
    built = tmp_path / "install"
    r = subprocess.run(["colcon", "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(ROOT / "ros2_ws" / "src"),
                        "--packages-select", *PACKAGES, "--build-base", str(tmp_path / "build"),
                        "--install-base", str(built)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    moved = tmp_path / "elsewhere" / "hhbus"
    moved.parent.mkdir()
    shutil.move(str(built), str(moved))
    shutil.rmtree(tmp_path / "build")  # nothing of the build left to point at
    site = [str(moved / p / "lib" / "python3.11" / "site-packages") for p in PACKAGES]
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp"), "PYTHONPATH": os.pathsep.join(site)}
    r = subprocess.run([sys.executable, "-c", CHECK], cwd=tmp_path / "elsewhere", env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    found = json.loads(r.stdout.strip().splitlines()[-1])
    assert found["module"].startswith(str(moved))  # the moved tree's code, not the repository's
    assert found["root"] == str(moved / "hhbus_plant" / "share" / "hhbus_plant" / "maps")
    assert found["mass"] == 5600.0
    share = moved / "hhbus_bringup" / "share" / "hhbus_bringup"
    assert found["profile"] == str(share / "config" / "fastdds_loopback.xml")
    assert (share / "launch" / "hhbus.launch.py").is_file()
    assert (share / "config" / "fastdds_loopback.xml").read_text() == (ROOT / "config" / "fastdds_loopback.xml").read_text()
    assert sorted(p.name for p in (moved / "hhbus_plant" / "share" / "hhbus_plant" / "maps").glob("*.yaml")) == \
        sorted(p.name for p in (ROOT / "maps").glob("*.yaml"))
