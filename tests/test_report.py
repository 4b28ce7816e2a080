"""`hhbus report` draws every figure of a run from its bag alone (issue 7)."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from hhbus_bringup.inprocess_bag import write_run_bag
from hhbus_bringup.report import write_report
from hhbus_analysis.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
FIGURES = {"report_speed.png", "report_pedals.png", "report_emotor_speed.png", "report_displacement.png",
           "report_power.png", "report_pressure_efficiency.png", "report_accumulator.png",
           "report_cruise_zoom.png"}  # the cycle's cruise (issue 24)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    params = load_parameters().with_plant("quasi_static")  # the quasi-static plant's numbers, whatever the default
    cycle = load_cycle("sort1")
    short = cycle.resample(0.01)
    from dataclasses import replace
    n = 5000  # 50 s: a launch, a cruise, a regenerative stop (from 17 s), an assisted launch (from 45 s)
    short = replace(short, time=short.time[:n], speed=short.speed[:n], acceleration=short.acceleration[:n], grade=short.grade[:n])
    strategy = make_strategy("fuzzy", params, 0.01, regeneration=True)
    result = run_closed_loop(short, "fuzzy", params, 0.01, strategy=strategy)
    bag = tmp_path_factory.mktemp("run") / "bag"
    counts = write_run_bag(result, bag)
    return result, bag, counts


def _bag_field(bag, topic, field):
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        rows = [(reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(connections=conns)]
    rows.sort(key=lambda m: m.step)
    return np.array([m.step for m in rows]), np.array([getattr(m, field) for m in rows], dtype=float)


def test_report_writes_every_figure_from_the_bag(recorded, tmp_path):
    result, bag, counts = recorded
    assert counts["/hhbus/plant/state"] == len(result.states)
    out = write_report(bag, tmp_path / "report")
    assert {p.name for p in out["figures"]} == FIGURES
    for p in out["figures"]:
        assert p.stat().st_size > 10_000
    series = np.load(tmp_path / "report" / "report_series.npz")
    # the plotted series are the bag's, decoded independently with rosbags' AnyReader
    steps, speed = _bag_field(bag, "/hhbus/plant/state", "vehicle_speed")
    np.testing.assert_array_equal(series["vehicle_speed"], speed)
    _, emotor = _bag_field(bag, "/hhbus/plant/state", "emotor_speed")
    np.testing.assert_array_equal(series["emotor_speed"], emotor)
    hst_steps, ref_w = _bag_field(bag, "/hhbus/hst/command", "reference_emotor_speed")
    np.testing.assert_array_equal(series["reference_emotor_speed"][1:], ref_w)
    drv_steps, acc = _bag_field(bag, "/hhbus/driver/command", "accelerator_pedal")
    np.testing.assert_array_equal(series["accelerator_pedal"][1:], acc)
    assert np.any(series["valve_mode"] == 1) and np.any(series["valve_mode"] == 2)


def test_report_summary_equals_the_in_process_summary(recorded, tmp_path):
    result, bag, _ = recorded
    summary = write_report(bag, tmp_path / "r")["summary"]
    expected = result.summary()
    for key in ("duration_s", "distance_km", "energy_electric_kwh", "energy_wheel_kwh", "speed_error_pct",
                "em_speed_error_pct", "max_pressure_bar", "limit_violations"):
        assert summary[key] == pytest.approx(expected[key], rel=1e-12), key


def test_report_cli_and_bad_bag(recorded, tmp_path):
    _, bag, _ = recorded
    env = {"PYTHONPATH": ":".join(str(p) for p in (ROOT / "ros2_ws" / "src").iterdir()), "PATH": "/usr/bin:/bin"}
    ok = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "report", str(bag), "--out", str(tmp_path / "o")],
                        capture_output=True, text=True, env=env)
    assert ok.returncode == 0, ok.stderr
    assert "kWh" in ok.stdout and (tmp_path / "o" / "report_speed.png").is_file()
    bad = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "report", str(tmp_path)],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "not a rosbag2 directory" in bad.stderr
