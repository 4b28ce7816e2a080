"""The report in bounded memory (issue 30): the summary streamed in one pass over a run's rows equals
the in-memory one (bit for bit where the arithmetic is the same, else within a relative 1e-12), the
lines' points equal the thinning of the whole lines, and the report of a recorded bag streamed equals
the report read whole."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hhbus_analysis import metrics_stream
from hhbus_analysis.control_quality import STATE_COLUMNS, cruise_window
from hhbus_analysis.metrics import summarize
from hhbus_analysis.metrics_stream import CruiseFinder, StreamingSummary
from hhbus_analysis.run_plots import OperatingPoints, energy_breakdown

#: the figures kept with the same arithmetic on the same values (the rest are means: sums per batch)
EXACT = {"cycle", "strategy", "mode", "duration_s", "distance_km", "energy_electric_kwh", "energy_wheel_kwh",
         "kwh_per_km", "max_pressure_bar", "limit_violations", "cruise_s", "launches",
         "launch_accelerator_reversals_max", "launch_accelerator_reversals_median", "launch_accelerator_overshoot_max",
         "launch_accelerator_overshoot_median", "launch_pressure_p2p_bar_max", "launch_pressure_p2p_bar_median",
         "pedal_flips", "relief_energy_j", "relief_open_s", "relief_pressure_bar", "max_pressure_of_relief_pct",
         "valve_mode_changes", "mode_change_jerk_max_m_s3"}
REL = 1e-12


def assert_same(streamed: dict, whole: dict):
    assert streamed.keys() == whole.keys()
    for key, want in whole.items():
        got = streamed[key]
        if isinstance(want, float) and math.isnan(want):
            assert isinstance(got, float) and math.isnan(got), key
        elif key in EXACT or not isinstance(want, float):
            assert got == want, (key, got, want)
        else:
            assert got == pytest.approx(want, rel=REL, abs=0.0), key


def synthetic_run(n=40_000, dt=0.01, seed=1):
    """400 s of rows: stops, launches (one with the accelerator pressed 60 s before the bus moves, so
    its history begins long before any window), cruise, pedal flips, a gap in the reference."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    v_ref = np.zeros(n)
    for a, b, top in ((2_000, 9_000, 8.0), (16_000, 24_000, 11.0), (27_000, 36_000, 6.0)):
        ramp = np.clip((np.arange(n) - a) / 500.0, 0, 1) * np.clip((b - np.arange(n)) / 400.0, 0, 1)
        v_ref = np.maximum(v_ref, top * ramp)
    v = np.maximum(0.0, v_ref + rng.normal(0, 0.05, n) * (v_ref > 0))
    acc = np.where(np.diff(v_ref, prepend=0) >= 0, 0.3 + 0.05 * np.sin(t * 3), 0.0) * (v_ref > 0)
    acc[10_000:16_100] = 0.4 + 0.02 * np.sin(t[10_000:16_100] * 7)  # pressed 60 s before the launch at 16,000
    acc[25_000:25_040] = 0.2  # a flip: brake, accelerator, brake within 0.3 s
    brk = np.where((np.diff(v_ref, prepend=0) < 0) & (v_ref > 0), 0.3, 0.0)
    brk[(v_ref == 0) & (acc == 0)] = 0.2
    brk[25_040:25_050] = 0.3
    brk[10_000:16_100] = 0.0
    ref = v_ref.copy()
    ref[30_000:30_040] = np.nan  # a gap in the reference
    w = 300 + 40 * v + rng.normal(0, 2, n)
    w_opt = np.where(v > 1, 300 + 39 * v, np.nan)
    p = 50e5 + 1e6 * acc + rng.normal(0, 1e4, n)
    d = np.cumsum(v * dt)
    e = np.cumsum(np.abs(acc) * 1e3 * dt)
    rows = {"time": t, "vehicle_speed": v, "reference_speed": ref, "distance": d, "energy_electric": e,
            "energy_wheel_positive": 0.8 * e, "emotor_speed": w, "optimal_emotor_speed": w_opt,
            "tractive_torque": acc - brk, "pressure": p, "limit_violations": np.cumsum(p > 60e5),
            "valve_mode": np.where(((t > 250) & (t < 252)) | ((t > 30) & (t < 30.2)), 1, 0),
            "vehicle_acceleration": np.diff(v, prepend=v[0]) / dt + rng.normal(0, 0.01, n),
            "emotor_electric_power": 1e4 * acc + rng.normal(0, 100, n),
            "motor_displacement_fraction": np.clip(0.5 + 0.3 * np.sin(t / 7), 0, 1),
            "pump_displacement_fraction": np.clip(0.9 + 0.1 * np.sin(t / 3), 0, 1),
            "accelerator_pedal": acc, "brake_pedal": brk, "energy_relief": np.cumsum(p > 62e5) * 1.5,
            "relief_flow": np.where(p > 62e5, 1e-5, 0.0)}
    return rows


def whole_summary(rows, relief=350e5):
    control = {name: rows[name] for name in STATE_COLUMNS}
    return summarize(cycle="c", strategy="s", mode="lockstep", rate_hz=100.0, time=rows["time"],
                     vehicle_speed=rows["vehicle_speed"], reference_speed=rows["reference_speed"],
                     distance=rows["distance"], energy_electric=rows["energy_electric"],
                     energy_wheel_positive=rows["energy_wheel_positive"], emotor_speed=rows["emotor_speed"],
                     optimal_emotor_speed=rows["optimal_emotor_speed"], tractive_torque=rows["tractive_torque"],
                     pressure=rows["pressure"], limit_violations=rows["limit_violations"],
                     valve_mode=rows["valve_mode"], control={**control, "relief_pressure": relief})


def streamed_summary(rows, sizes, relief=350e5):
    s = StreamingSummary(cycle="c", strategy="s", mode="lockstep", rate_hz=100.0, relief_pressure=relief)
    n, at, i = len(rows["time"]), 0, 0
    while at < n:
        size = sizes[i % len(sizes)]
        s.add({k: v[at:at + size] for k, v in rows.items()})
        at, i = at + size, i + 1
    return s.result()


@pytest.mark.parametrize("sizes", [[40_000], [1], [7, 3_000, 1, 250], [32_768]])
def test_streamed_summary_equals_the_whole_arrays(sizes, monkeypatch):
    monkeypatch.setattr(metrics_stream, "FOLD_ROWS", 500)  # the long press folded, not kept as values
    rows = synthetic_run(n=40_000 if sizes != [1] else 6_000)
    whole = whole_summary(rows)
    if sizes != [1]:  # (row by row: the first 60 s only, one launch)
        assert whole["launches"] >= 3 and whole["pedal_flips"] >= 1 and whole["cruise_s"] > 50
    assert whole["valve_mode_changes"] == (4 if sizes != [1] else 2) and whole["mode_change_jerk_max_m_s3"] > 0
    assert_same(streamed_summary(rows, sizes), whole)


def test_streamed_cruise_window_equals_the_whole_arrays():
    rows = synthetic_run()
    want = cruise_window(rows["time"], rows["reference_speed"])
    for size in (1_000, 17, 40_000):
        finder = CruiseFinder()
        for at in range(0, 40_000, size):
            finder.add(rows["time"][at:at + size], rows["reference_speed"][at:at + size])
        assert finder.window() == want


def inner_gaps_dropped(x, y):
    """(x, y) without the NaNs between two NaNs (a gap draws by its edges)."""
    nan = np.isnan(y)
    inner = nan & np.concatenate(([False], nan[:-1])) & np.concatenate((nan[1:], [False]))
    return x[~inner], y[~inner]


def test_line_points_equal_the_thinned_whole_line():
    from hhbus_bringup.report import drawn
    from hhbus_bringup.report_stream import LinePoints

    rng = np.random.default_rng(3)
    n = 20_011
    x = np.arange(n) * 0.01
    y = np.cumsum(rng.normal(size=n))
    y[5_000] = 1e3  # a spike: kept
    y[[0, 7, 8, 9_999, n - 1]] = np.nan  # gaps one and two samples long, at the ends too
    y[12_000:12_200] = np.nan  # a whole bucket of NaN
    for buckets, size in ((100, 333), (1_000, 4_096), (100, n)):
        line = LinePoints(n, buckets)
        for at in range(0, n, size):
            line.add(x[at:at + size], y[at:at + size])
        gx, gy = line.xy()
        wx, wy = drawn(x, y, buckets)
        # the same points, but a long gap's inner NaNs (its edges and their neighbours draw it)
        np.testing.assert_array_equal(inner_gaps_dropped(gx, gy)[0], inner_gaps_dropped(wx, wy)[0])
        np.testing.assert_array_equal(inner_gaps_dropped(gx, gy)[1], inner_gaps_dropped(wx, wy)[1])
        assert set(gx.tolist()) <= set(wx.tolist())
        assert 1e3 in gy


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """60 s of the square signal with regeneration (a launch, a cruise, a regenerative stop), in-process,
    written as the recorder writes (the graph's topics, types and bytes)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.maps import default_map_path, read_map
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle("square", dt=0.01)
    n = 6000
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    # the map as stored (its provenance is not this test's business: any run's bag is)
    strategy = make_strategy("fuzzy", params, 0.01, optimal_map=read_map(default_map_path()), regeneration=True)
    result = run_closed_loop(cycle, "fuzzy", params, 0.01, strategy=strategy)
    path = tmp_path_factory.mktemp("run") / "bag"
    write_run_bag(result, path)
    return path, params


def test_the_streamed_report_equals_the_report_read_whole(bag, tmp_path):
    from hhbus_bringup.report import aligned, bag_summary, load_bag_series, write_report
    from hhbus_bringup.report_stream import digest_bag

    path, params = bag
    relief = params.transmission.relief_pressure
    data = load_bag_series(path)
    whole = bag_summary(data, cycle="square", strategy="fuzzy+regen", mode="lockstep", rate_hz=100.0,
                        relief_pressure=relief)
    digest = digest_bag(path, tmp_path / "s", summary={"cycle": "square", "strategy": "fuzzy+regen",
                                                        "mode": "lockstep", "rate_hz": 100.0,
                                                        "relief_pressure": relief})
    assert whole["launches"] >= 1 and whole["cruise_s"] > 10
    assert_same(digest.summary, whole)
    # report_series.npz, written as the rows came, holds the series of the report read whole
    streamed = write_report(path, tmp_path / "s", relief_pressure=relief)
    read = write_report(path, tmp_path / "w", data=data, relief_pressure=relief)
    assert {p.name for p in streamed["figures"]} == {p.name for p in read["figures"]}
    assert_same({k: (math.nan if v is None else v) for k, v in streamed["summary"].items()},
                {k: (math.nan if v is None else v) for k, v in read["summary"].items()})
    a, b = np.load(tmp_path / "s" / "report_series.npz"), np.load(tmp_path / "w" / "report_series.npz")
    assert sorted(a.files) == sorted(b.files)
    for name in b.files:
        assert a[name].dtype == b[name].dtype, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    # the cruise zoom's window: the same rows
    s = data["state"]
    window = cruise_window(s["time"], aligned(data, "reference", "reference_speed", s["step"]))
    np.testing.assert_array_equal(digest.zoom["time"], s["time"][window])
    np.testing.assert_array_equal(digest.zoom["commanded_motor_displacement"],
                                  aligned(data, "hst", "motor_displacement_fraction", s["step"] - 1)[window])
    # the operating points and the energy breakdown
    points = OperatingPoints()
    points.add(s)
    for unit, fields in OperatingPoints.FIELDS.items():
        for f in fields:
            np.testing.assert_array_equal(digest.points.unit(unit)[f], points.unit(unit)[f], err_msg=f"{unit}.{f}")
    for part, kwh in energy_breakdown(s).items():
        assert digest.energy[part] == pytest.approx(kwh, rel=REL, abs=1e-15), part
    assert digest.last["step"] == s["step"][-1] and digest.rows == len(s["step"])


def test_a_bag_that_cannot_be_streamed_is_read_whole(bag, tmp_path):
    """A step recorded twice (a replay recorded over the run): NotStreamable, and the report reads
    the bag whole, as before (the step's last message)."""
    from hhbus_bringup.bag import BagWriter, read_raw
    from hhbus_bringup.bag_stream import NotStreamable
    from hhbus_bringup.inprocess_bag import TOPIC_TYPES
    from hhbus_bringup.report import bag_summary, load_bag_series, write_report
    from hhbus_bringup.report_stream import digest_bag

    path, _params = bag
    twice = tmp_path / "twice"
    writer = BagWriter(twice, TOPIC_TYPES)
    messages = list(read_raw(path))
    for topic, _t, stamp, raw in messages + [m for m in messages if m[2] <= 2_000_000_000]:
        writer.write(topic, stamp, raw)
    writer.close()
    with pytest.raises(NotStreamable):
        digest_bag(twice, None)
    got = write_report(twice, tmp_path / "r")["summary"]
    want = bag_summary(load_bag_series(twice))
    assert got["energy_electric_kwh"] == want["energy_electric_kwh"] and got["launches"] == want["launches"]
