"""Control quality as figures (issue 24): hhbus_analysis.control_quality's definitions against
analytic signals, the keys in every output (summary, bag summary, compare, the results table), and
the cruise ripple of our strategies on the dynamic plant (test_cruise_ripple_per_strategy: fails on
the hunting `fuzzy` controller of before the fix, ~2 % / ~14 % on this segment)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hhbus_analysis import control_quality as cq

DT = 0.01
KEYS = ("cruise_s", "em_speed_ripple_pct", "power_ripple_pct", "pressure_ripple_pct", "em_speed_tracking_error_pct",
        "motor_displacement_travel_per_km", "pump_displacement_travel_per_km", "launches",
        "launch_accelerator_reversals_max", "launch_accelerator_reversals_median", "launch_accelerator_overshoot_max",
        "launch_accelerator_overshoot_median", "launch_pressure_p2p_bar_max", "launch_pressure_p2p_bar_median",
        "pedal_flips", "relief_energy_j", "relief_open_s", "relief_pressure_bar", "max_pressure_of_relief_pct")


def _t(seconds):
    return np.arange(int(round(seconds / DT)) + 1) * DT


def test_cruise_mask_is_the_steady_reference_above_3_m_s_with_5_s_either_side():
    t = _t(60.0)
    ref = np.where(t < 30.0, 5.0, 10.0)
    mask = cq.cruise_mask(ref, DT)
    # steady where +-5 s of the sample lies on one side of the step and inside the run
    expected = ((t >= 5.0 - 1e-9) & (t < 25.0 - 1e-9)) | ((t >= 35.0 - 1e-9) & (t <= 55.0 + 1e-9))
    np.testing.assert_array_equal(mask, expected)
    assert not np.any(cq.cruise_mask(np.full(t.size, 2.9), DT))  # too slow to be cruise
    wobble = 8.0 + 0.02 * np.sin(2 * np.pi * t / 3.0)  # every pair of samples within 0.05 m/s: cruise
    assert np.count_nonzero(cq.cruise_mask(wobble, DT)) == t.size - 2 * 500
    assert not np.any(cq.cruise_mask(8.0 + 0.1 * np.sin(2 * np.pi * t / 3.0), DT))  # outside it


def test_the_zooms_are_10_s_in_the_middle_of_the_longest_cruise():
    cruise_window = cq.cruise_window
    t = _t(120.0)
    ref = np.where(t < 40.0, 5.0, np.where(t < 50.0, 0.0, 8.0))  # cruise 5-35 s (30 s), then 55-115 s (60 s)
    assert cq.longest_cruise(ref, DT) == (5500, 11501)
    window = cruise_window(t, ref)
    assert t[window][0] == pytest.approx(80.0) and t[window][-1] == pytest.approx(90.0)  # 10 s in its middle
    assert cq.longest_cruise(np.zeros(t.size), DT) is None and cruise_window(t, np.zeros(t.size)) is None


@pytest.mark.parametrize("period", [0.25, 0.4, 0.5, 1.0])
def test_ripple_of_a_sine_is_its_rms_over_its_mean_and_of_a_constant_zero(period):
    t = _t(60.0)
    cruise = cq.cruise_mask(np.full(t.size, 8.0), DT)
    mean, amplitude = 160.0, 5.0
    x = mean + amplitude * np.sin(2 * np.pi * t / period)
    # the 2 s window is 201 samples: one sample more than whole periods, a 1/201 leak of the sine
    assert cq.ripple_pct(x, cruise, DT) == pytest.approx(100 * amplitude / math.sqrt(2) / mean, rel=1e-2)
    assert cq.ripple_pct(np.full(t.size, mean), cruise, DT) == 0.0
    assert math.isnan(cq.ripple_pct(x, np.zeros(t.size, dtype=bool), DT))  # no cruise, no figure


def test_moving_mean_is_centred_and_skips_what_is_not_finite():
    x = np.arange(1001, dtype=float)
    m = cq.moving_mean(x, DT)
    np.testing.assert_allclose(m[100:-100], x[100:-100])  # a ramp's centred mean is the ramp
    assert m[0] == pytest.approx(50.0)  # the edge: samples 0..100
    y = x.copy()
    y[500] = np.nan
    assert cq.moving_mean(y, DT)[500] == pytest.approx(500.0)
    assert math.isnan(cq.moving_mean(np.full(10, np.nan), DT)[3])


def test_tracking_error_leaves_the_ripple_out():
    t = _t(60.0)
    w_opt = np.full(t.size, 150.0)
    w = 151.5 + 4.0 * np.sin(2 * np.pi * t / 0.25)  # 1 % off, with a 4 Hz ripple of +-4 rad/s
    driving = np.ones(t.size, dtype=bool)
    assert cq.tracking_error_pct(w, w_opt, driving, DT) == pytest.approx(1.0, abs=0.02)
    from hhbus_analysis.metrics import emotor_speed_error_pct
    raw = emotor_speed_error_pct(w, w_opt, np.ones(t.size), np.full(t.size, 5.0))
    assert raw > 1.5  # the ripple adds to today's figure


def test_travel_per_km_counts_both_directions():
    d = np.concatenate([np.linspace(0, 1, 101), np.linspace(1, 0, 101)[1:], np.full(50, 0.0)])
    assert cq.travel_per_km(d, 2000.0) == pytest.approx(1.0)
    assert math.isnan(cq.travel_per_km(d, 0.0))


def test_reversals_count_direction_changes_beyond_the_hysteresis():
    assert cq.reversals([0, 0.5, 0.9, 0.9]) == 0
    assert cq.reversals([0, 0.9, 0.5, 0.7, 0.6, 0.6]) == 3
    assert cq.reversals([0, 0.6, 0.59, 0.605, 0.595, 0.6]) == 0  # wiggles inside 0.02
    assert cq.reversals([0, 0.6, 0.55, 0.6]) == 2


def _launch(accelerator_points, seconds=12.0):
    """A launch: standstill, the accelerator piecewise linear through `accelerator_points` (t, a),
    the bus moving from 1.205 s at 1 m/s^2, the pressure a 0.4 s sine of +-40 bar about 150 bar."""
    t = _t(seconds)
    ts, values = zip(*accelerator_points)
    acc = np.interp(t, ts, values)
    v = np.clip(t - 1.205, 0.0, None)
    p = 150e5 + 40e5 * np.sin(2 * np.pi * t / 0.4)
    return t, v, acc, np.zeros(t.size), p


def test_a_launch_with_three_reversals_and_its_overshoot_plateau_and_pressure():
    t, v, acc, brake, p = _launch([(0, 0), (1.0, 0), (1.5, 0.9), (2.0, 0.5), (2.5, 0.7), (3.0, 0.6), (12, 0.6)])
    (launch,) = cq.launches(v, acc, brake, p, DT)
    assert t[launch["start_index"]] == pytest.approx(1.31)  # the speed crosses 0.1 m/s
    assert launch["reversals"] == 3
    assert launch["plateau"] == pytest.approx(0.6, abs=0.01)  # the mean of its first 1 s within 0.04
    assert launch["overshoot"] == pytest.approx(0.9 - launch["plateau"])
    assert launch["pressure_p2p"] == pytest.approx(80e5, rel=1e-9)
    t, v, acc, brake, p = _launch([(0, 0), (1.0, 0), (3.0, 0.6), (12, 0.6)])
    (launch,) = cq.launches(v, acc, brake, p, DT)
    assert launch["reversals"] == 0 and launch["overshoot"] == pytest.approx(0.0, abs=1e-12)


def test_a_launch_released_before_a_plateau_has_no_overshoot_and_standstill_without_pedal_is_none():
    t, v, acc, brake, p = _launch([(0, 0), (1.0, 0), (1.5, 0.9), (2.0, 0.5), (2.4, 0.9), (2.8, 0.0), (12, 0.0)])
    (launch,) = cq.launches(v, acc, brake, p, DT)
    assert launch["reversals"] == 3 and math.isnan(launch["overshoot"])
    assert cq.launches(v, np.zeros(t.size), brake, p, DT) == []  # rolling away without the accelerator


def test_pedal_flips_need_less_than_the_dwell_between_the_pedals():
    def pedals(*segments):
        acc, brake = [], []
        for pedal, seconds in segments:
            n = int(round(seconds / DT))
            acc += [0.5 if pedal == "a" else 0.0] * n
            brake += [0.3 if pedal == "b" else 0.0] * n
        return np.array(acc), np.array(brake)
    assert cq.pedal_flips(*pedals(("b", 2), ("-", 0.1), ("a", 0.01), ("b", 1)), DT) == 2  # the stop's jab
    assert cq.pedal_flips(*pedals(("b", 2), ("-", 0.5), ("a", 2), ("-", 0.3), ("b", 1)), DT) == 0
    acc, brake = pedals(("b", 2), ("a", 2))
    brake[195:205] = 0.3  # both pressed for 0.1 s on the way over
    assert cq.pedal_flips(acc, brake, DT) == 1


def _segment(strategy, seconds=90.0, plant_model="dynamic"):
    from hhbus_analysis.compare import run_variant
    return run_variant(strategy, "bogota_urban", DT, None, plant_model, None, seconds)


def test_the_summary_the_bag_summary_and_compare_carry_the_keys(tmp_path):
    from hhbus_analysis.compare import CONTROL_COLUMNS, add_savings, table_text
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.commands.results import summary_table
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_bringup.report import bag_summary, load_bag_series
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    result = run_closed_loop(load_cycle("bogota_urban", dt=DT).head(40.0), "fixed", params, DT)
    summary = result.summary()
    assert set(KEYS) <= set(summary)
    assert summary["relief_pressure_bar"] == pytest.approx(params.transmission.relief_pressure / 1e5)
    assert summary["cruise_s"] > 5 and summary["launches"] == 1
    write_run_bag(result, tmp_path / "bag")
    from_bag = bag_summary(load_bag_series(tmp_path / "bag"), relief_pressure=params.transmission.relief_pressure)
    for key in KEYS:  # the bag's figures are the in-process loop's
        assert from_bag[key] == pytest.approx(summary[key], rel=1e-12, nan_ok=True), key
    results = [_segment("fixed", 40.0), _segment("electric", 40.0)]
    add_savings(results)
    for r in results:
        assert set(KEYS) - {"pressure_ripple_pct"} <= {k for k, v in r.summary.items() if v is not None}
    assert math.isnan(results[1].summary["em_speed_tracking_error_pct"])  # no ratio to control
    header = table_text(results, markdown=True, columns=CONTROL_COLUMNS).splitlines()[0]
    assert all(label in header for _, label, _ in CONTROL_COLUMNS)
    row = summary_table({"c": results}).splitlines()[2]
    assert f"| {results[0].summary['em_speed_ripple_pct']:.2f} % | {results[0].summary['power_ripple_pct']:.2f} % |" in row


@pytest.mark.parametrize("strategy", ["ideal", "pi", "fuzzy"])
def test_cruise_ripple_per_strategy(strategy):
    """Issue 24's limits in steady cruise on the dynamic plant (the first 90 s of bogota_urban: a
    launch, ~25 s of cruise at 32 km/h, a stop): e-motor speed ripple <= 0.3 %, power ripple <= 1 %."""
    s = _segment(strategy).summary
    assert s["cruise_s"] > 20.0
    assert s["em_speed_ripple_pct"] <= 0.3, s["em_speed_ripple_pct"]
    assert s["power_ripple_pct"] <= 1.0, s["power_ripple_pct"]


def test_mode_change_jerk_counts_the_steps_within_its_window_of_a_change():
    """A 1 m/s^2 step of the acceleration at a valve-mode change is 1 / dt m/s^3; one 0.5 s after the
    change, outside MODE_CHANGE_WINDOW_S, is not counted; no change: NaN."""
    from hhbus_analysis.control_quality import MODE_CHANGE_WINDOW_S, mode_change_steps
    dt = 0.01
    t = np.arange(200) * dt
    mode = np.where(t >= 0.5, 1.0, 0.0)        # one change, at sample 50
    a = np.zeros(200)
    a[50:] += 0.2                              # 0.2 m/s^2 as the mode changes
    a[100:] += 1.0                             # 1 m/s^2 0.5 s later
    changes, largest, last = mode_change_steps(t, mode, a)
    assert (changes, last) == (1, t[50]) and largest == pytest.approx(0.2)
    a[60:] += 0.5                              # 0.1 s after the change: inside the window
    assert mode_change_steps(t, mode, a)[1] == pytest.approx(0.5)
    assert 0.1 < MODE_CHANGE_WINDOW_S < 0.5
    assert mode_change_steps(t, np.zeros(200), a)[:2] == (0, -math.inf)


def test_window_extremes_equal_scipys_running_filters():
    """The cruise mask's running max / min (van Herk / Gil-Werman in numpy) equal scipy.ndimage's
    maximum_filter1d / minimum_filter1d (mode "nearest") bit for bit, at every length and width."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 50, 201, 202, 1000, 4321):
        for half in (0, 1, 2, 7, 100, 300):
            x = rng.normal(size=n)
            if n > 3:
                x[rng.integers(0, n, 3)] = -1e9   # the mask's NaN stand-in
            high, low = cq._window_extremes(x, half)
            assert np.array_equal(high, maximum_filter1d(x, 2 * half + 1, mode="nearest")), (n, half)
            assert np.array_equal(low, minimum_filter1d(x, 2 * half + 1, mode="nearest")), (n, half)
