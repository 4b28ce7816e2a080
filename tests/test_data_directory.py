"""One data directory (issue 12): --maps DIR is used for the parameters, both .fis files and the map.

The end-to-end test copies maps/, makes the bus heavier, builds the copy's map and runs compare,
run and size on the copy: each must use the copy (energy differs from the default, no stale-map
error) and the repository's map must stay untouched.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from hhbus_common.data_directory import INPUT_FILES, DataDirectory, default_root
from hhbus_common.errors import HhbusError, ParameterError

ROOT = Path(__file__).resolve().parents[1]
HEAVIER_MASS = 7200.0  # kg, the copy's bus (the committed one is 5,600 kg)


def _cli(*args, timeout=600):
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    return subprocess.run([str(ROOT / "hhbus"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def _digest(*paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def test_default_is_the_repository_maps_and_has_every_file():
    data = DataDirectory.resolve()
    assert data.root == default_root() == ROOT / "maps"
    assert data.driver_fis == ROOT / "maps" / "driver.fis"
    assert data.controller_fis == ROOT / "maps" / "hst_controller.fis"
    assert data.optimal_map == ROOT / "maps" / "optimal_map.npz"
    assert [p.name for p in data.parameter_files] == ["vehicle.yaml", "hydrostatic_transmission.yaml", "emotor.yaml"]
    assert DataDirectory.resolve("") == data and DataDirectory.resolve(data) is data


def test_missing_directory_and_missing_file_are_named(tmp_path):
    with pytest.raises(ParameterError, match="nowhere: data directory not found"):
        DataDirectory.resolve(tmp_path / "nowhere")
    copy = tmp_path / "maps"
    shutil.copytree(ROOT / "maps", copy)
    DataDirectory.resolve(copy)  # complete: no error
    for name in INPUT_FILES:
        (copy / name).rename(copy / (name + ".away"))
        with pytest.raises(ParameterError, match=rf"{name}: file not found in the data directory"):
            DataDirectory.resolve(copy)
        (copy / (name + ".away")).rename(copy / name)


def test_strategy_and_driver_read_the_copy_they_are_given(tmp_path):
    """A copy whose controller .fis is broken is the one read (not the repository's)."""
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    copy = tmp_path / "maps"
    shutil.copytree(ROOT / "maps", copy)
    (copy / "hst_controller.fis").write_text("[System]\nName='broken'\n")
    (copy / "driver.fis").write_text("[System]\nName='broken'\n")
    params = load_parameters(copy)
    with pytest.raises(HhbusError, match="hst_controller.fis"):
        make_strategy("fuzzy", params, 0.01)
    with pytest.raises(HhbusError, match=str(copy / "driver.fis")):
        make_driver(params, 0.01)


def test_node_refuses_an_incomplete_data_directory(tmp_path):
    """The nodes resolve their maps_dir parameter the same way: a missing file is exit 2, named."""
    copy = tmp_path / "maps"
    shutil.copytree(ROOT / "maps", copy)
    (copy / "driver.fis").unlink()
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    r = subprocess.run([str(ROOT / "tools" / "env.sh"), "python", "-m", "hhbus_driver.driver_node", "--ros-args",
                        "-p", f"maps_dir:={copy}"], capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert f"{copy / 'driver.fis'}: file not found" in r.stderr


def test_a_copied_maps_directory_is_used_by_build_compare_run_and_size(tmp_path):
    repo_map = (ROOT / "maps" / "optimal_map.npz", ROOT / "maps" / "optimal_map.json")
    before = _digest(*repo_map)
    copy = tmp_path / "heavy_maps"
    shutil.copytree(ROOT / "maps", copy)
    vehicle = copy / "vehicle.yaml"
    text = vehicle.read_text()
    assert "mass: 5600.0" in text
    vehicle.write_text(text.replace("mass: 5600.0", f"mass: {HEAVIER_MASS}", 1))
    # a short cycle of our own: 25 s, a launch to 30 km/h and a stop
    cycle = tmp_path / "short.csv"
    rows = ["time_s,speed_kmh"] + [f"{t},{min(3.0 * t, 30.0) if t <= 15 else max(30.0 - 4.0 * (t - 15), 0.0):g}"
                                   for t in range(26)]
    cycle.write_text("\n".join(rows) + "\n")

    # the copy's map is stale until it is rebuilt; the default command names it
    r = _cli("compare", "--maps", copy, "--cycle", cycle, "--variants", "fixed,fuzzy", "--out", tmp_path / "c0")
    assert r.returncode == 2 and "stale" in r.stderr and str(copy) in r.stderr, r.stderr

    # a coarse map (the copy's, what it is built from is the question here, not its resolution: the
    # default 100x100 x 101x101 search: tests/test_maps.py); compare below finds it current
    r = _cli("maps", "build", "--maps", copy, "--mesh", "20x20", "--grid", "17x17")
    assert r.returncode == 0, r.stderr
    assert str(copy / "optimal_map.npz") in r.stdout
    assert _digest(*repo_map) == before, "maps build --maps COPY overwrote the repository's map"
    meta = json.loads((copy / "optimal_map.json").read_text())
    assert meta["parameter_directory"] == str(copy)
    assert "mesh [20, 20], grid [17, 17]" in r.stdout

    # the copy through the CLI; the default maps' figures beside it in-process (what the CLI runs without
    # --maps: compare's run_variant, size's size_components; the CLI's default path is every other test's)
    from hhbus_analysis.compare import run_variant
    from hhbus_analysis.sizing import size_components
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    out = tmp_path / "compare-copy"
    r = _cli("compare", "--maps", copy, "--cycle", cycle, "--variants", "fixed,fuzzy", "--rate", "20", "--workers", "1",
             "--out", out)  # 20 Hz: the copy's heavier bus shows at any rate
    assert r.returncode == 0, r.stderr
    variants = json.loads((out / "compare.json").read_text())["variants"]
    energies = {"copy": {v: s["energy_electric_kwh"] for v, s in variants.items()},
                "default": {v: run_variant(v, str(cycle), 0.05).summary["energy_electric_kwh"] for v in ("fixed", "fuzzy")}}
    for variant in ("fixed", "fuzzy"):
        assert energies["copy"][variant] > 1.1 * energies["default"][variant], energies

    r = _cli("size", "--maps", copy, "--cycle", cycle, "--out", tmp_path / "size-copy", "--json", tmp_path / "size-copy.json")
    assert r.returncode == 0, r.stderr
    size = {"copy": json.loads((tmp_path / "size-copy.json").read_text()),
            "default": size_components(load_cycle(str(cycle), dt=0.1), load_parameters()).as_dict()}  # size's --dt 0.1
    assert size["copy"]["energy_wheel_kwh"]["positive"] > 1.1 * size["default"]["energy_wheel_kwh"]["positive"]

    # the graph: every node gets the copy (its parameter files say so) and the energy is the
    # in-process loop's on the copy, not the default's
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle

    out = tmp_path / "run"
    r = _cli("run", "--maps", copy, "--cycle", cycle, "--duration", "3", "--out", out, "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr
    for node in ("plant", "driver", "hst_ctrl"):
        assert f"maps_dir: {copy}" in (out / "params" / f"{node}.yaml").read_text(), node
    summary = json.loads((out / "summary.json").read_text())
    short = truncate_cycle(load_cycle(str(cycle), dt=0.01), 3.0)
    expected = {name: run_closed_loop(short, "fuzzy", load_parameters(d), dt=0.01).summary()["energy_electric_kwh"]
                for name, d in (("copy", copy), ("default", None))}
    assert summary["energy_electric_kwh"] == pytest.approx(expected["copy"], rel=1e-9)
    assert abs(expected["copy"] - expected["default"]) > 1e-3 * expected["default"]
