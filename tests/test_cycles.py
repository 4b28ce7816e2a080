"""Tests of hhbus_driver.cycles (cycle, csv_io, builtins, profile, plots, cli): built-in cycles, CSV loading
and validation, resampling."""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hhbus_driver import cycles
from hhbus_driver.cycles import (DEFAULT_MAX_SPEED, DrivingCycle, list_cycles, load_cycle, parse_cycle_csv,
                                 plot_cycle, square_cycle, write_cycle_csv)
from hhbus_common.errors import CycleError, HhbusError

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "cycles"


def write(tmp_path: Path, text: str, name: str = "cycle.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def read_reference(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Independent plain reader of the shared SORT files (time s, speed km/h)."""
    rows = [line.split(",") for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")][1:]
    data = np.array(rows, dtype=float)
    return data[:, 0], data[:, 1]


# ----------------------------------------------------------------------------- built-ins

def test_list_cycles_default_first():
    assert list_cycles() == ["bogota_urban", "square", "sort1", "sort2", "sort3", "vecto_urban_9m"]
    assert load_cycle().name == "bogota_urban"


@pytest.mark.parametrize("name", ["bogota_urban", "square", "sort1", "sort2", "sort3"])
def test_builtin_cycles_are_plausible(name):
    cycle = load_cycle(name)
    s = cycle.describe()
    assert cycle.name == name and cycle.source
    assert cycle.time[0] == 0.0 and np.allclose(np.diff(cycle.time), cycle.dt)
    assert cycle.speed[0] == 0.0 and cycle.speed[-1] == 0.0
    assert np.all(cycle.speed >= 0.0)
    assert 100.0 <= s["duration_s"] <= 1000.0
    assert 0.0 < s["max_speed_kmh"] < 70.0
    assert 5.0 < s["mean_speed_kmh"] < s["mean_running_speed_kmh"] <= s["max_speed_kmh"]
    assert 0.5 < s["max_acceleration"] <= 1.5
    assert 0.5 < s["max_deceleration"] <= 1.6
    assert s["stops"] >= 3
    assert 0.0 < s["idle_fraction"] < 0.5
    assert math.isclose(s["distance_km"] * 1000.0, cycle.distance)
    assert math.isclose(s["mean_speed_kmh"], cycle.distance / cycle.duration * 3.6)


def test_bogota_urban_matches_its_design():
    cycle = load_cycle("bogota_urban")
    s = cycle.describe()
    assert cycle.dt == pytest.approx(0.1)
    assert 600.0 <= s["duration_s"] <= 900.0
    assert 15.0 <= s["mean_speed_kmh"] <= 20.0  # SITP zonal commercial speed
    assert 2.0 <= s["stops_per_km"] <= 3.0
    assert 50.0 <= s["max_speed_kmh"] < 70.0  # one or two arterial stretches, below the HST limit
    assert 1.0 <= s["max_acceleration"] <= 1.2 + 1e-6
    assert 1.0 <= s["max_deceleration"] <= 1.5 + 1e-6
    assert 2.0 <= s["max_grade_pct"] <= 4.0 + 1e-9 and -4.0 - 1e-9 <= s["min_grade_pct"] <= -2.0
    # Smooth ramps: jerk (second difference of speed) bounded, no speed steps.
    jerk = np.diff(cycle.acceleration) / cycle.dt
    assert np.max(np.abs(jerk)) < 1.0
    # Dwell: every stop lasts at least 10 s.
    moving = cycle.speed >= cycles.STOP_SPEED
    edges = np.flatnonzero(np.diff(moving.astype(int)))
    stopped_runs = [(b - a) * cycle.dt for a, b in zip(edges[0::2] + 1, edges[1::2] + 1)]
    assert stopped_runs and min(stopped_runs) >= 10.0


def test_bogota_csv_is_what_the_generator_makes():
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "make_bogota_cycle.py"), "--check"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_square_signal():
    cycle = load_cycle("square")
    s = cycle.describe()
    assert 120.0 <= s["duration_s"] <= 200.0
    assert s["max_speed_kmh"] == pytest.approx(30.0)
    assert s["stops"] == 3
    assert s["max_acceleration"] == pytest.approx(1.0, abs=0.02)
    assert s["max_deceleration"] == pytest.approx(1.0, abs=0.02)
    plateau = np.isclose(cycle.speed, 30.0 / 3.6, atol=1e-9)
    assert plateau.sum() * cycle.dt == pytest.approx(3 * 20.0, abs=0.5)
    assert np.all(cycle.grade == 0.0)
    # Generated at the requested step rather than interpolated: same trace at dt = 0.01.
    fine = load_cycle("square", dt=0.01)
    assert fine.dt == 0.01
    assert np.allclose(np.interp(cycle.time, fine.time, fine.speed), cycle.speed, atol=1e-9)


# sha256 of the shared reference files (../shared/cycles, beside the checkout on the workplace's
# machines, not in a clone): a clone checks the packaged copy against them
SHARED_SHA256 = {"sort1": "47fea624348a95552ed3f4ba0072268a60119441d86cb86f99a2cdd421f52a4a",
                 "sort2": "2e4a8971d8092d099a4a636c74a1ec4c23f2e3726a89a03c5e102c5f38d0c145",
                 "sort3": "d652a2d2c2540ff3e70c69a9fdef652972f4cc2742b19357a164bd5dcc1ba5bd"}


@pytest.mark.parametrize("name", ["sort1", "sort2", "sort3"])
def test_sort_files_match_shared_reference(name):
    """The packaged SORT file is the shared reference byte for byte (the file itself where it is
    present, its sha256 in a clone), and load_cycle reads it as an independent reader does."""
    import hashlib
    reference = SHARED_CYCLES / f"{name}.csv"
    packaged = cycles.DATA_DIR / f"{name}.csv"
    if reference.exists():
        assert hashlib.sha256(reference.read_bytes()).hexdigest() == SHARED_SHA256[name]
        assert packaged.read_bytes() == reference.read_bytes()
    assert hashlib.sha256(packaged.read_bytes()).hexdigest() == SHARED_SHA256[name]
    time_s, speed_kmh = read_reference(packaged)
    cycle = load_cycle(name)
    assert cycle.dt == 1.0
    assert np.array_equal(cycle.time, time_s - time_s[0])
    assert np.allclose(cycle.speed * 3.6, speed_kmh, rtol=0, atol=1e-12)
    assert "UITP SORT" in cycle.source and "BSD-3" in cycle.source


def test_vecto_urban_9m_is_the_packaged_trace():
    # the VECTO 9 m urban trace of carculator-utils 1.3.7: 8072 samples at 1 Hz whose float64 km/h
    # sha256 is the one its vecto_cycle_provenance.json records (tools/make_vecto_cycles.py checks it)
    import hashlib
    cycle = load_cycle("vecto_urban_9m")
    assert cycle.dt == 1.0 and len(cycle) == 8072
    text = (cycles.DATA_DIR / "vecto_urban_9m.csv").read_text()
    assert "d47be23a28fdc91fe477ff39f6520723323a7cbb1136dac10d8b08488e9c9ad9" in text
    raw = np.array([float(line.split(",")[1]) for line in text.splitlines() if line[:1].isdigit()])
    assert hashlib.sha256(raw.tobytes()).hexdigest() == "d47be23a28fdc91fe477ff39f6520723323a7cbb1136dac10d8b08488e9c9ad9"
    assert np.allclose(cycle.speed * 3.6, raw, rtol=0, atol=1e-9)  # the loader keeps the trace
    s = cycle.describe()
    assert s["distance_km"] == pytest.approx(39.55, abs=0.01) and s["max_speed_kmh"] == pytest.approx(68.1)
    assert s["stops"] > 100 and 15.0 < s["mean_speed_kmh"] < 20.0 and np.all(cycle.grade == 0.0)
    assert "VECTO" in cycle.source and "BSD-3" in cycle.source


def test_sort_statistics_are_the_published_shape():
    # UITP SORT 1/2/3: ~520/920/1450 m, top speeds 40/50/60 km/h, mean speed rising 1 -> 3
    # (published ~12.6/18.6/26.3 km/h; the 1 Hz traces give a little more on SORT 1-2).
    stats = [load_cycle(n).describe() for n in ("sort1", "sort2", "sort3")]
    for s, metres, top in zip(stats, (520.0, 920.0, 1450.0), (40.0, 50.0, 60.0)):
        assert s["distance_km"] * 1000.0 == pytest.approx(metres, rel=0.03)
        assert s["max_speed_kmh"] == pytest.approx(top)
        assert s["stops"] == 3
    means = [s["mean_speed_kmh"] for s in stats]
    assert 11.0 < means[0] < 16.0 and 17.0 < means[1] < 22.0 and 24.0 < means[2] < 28.0


def test_builtins_do_not_need_shared_data():
    assert cycles.DATA_DIR.is_dir()
    assert cycles.DATA_DIR == Path(cycles.__file__).resolve().parent.parent / "data"  # where setup.py ships it
    modules = sorted(Path(cycles.__file__).parent.glob("*.py"))
    assert len(modules) >= 6
    for module in modules:
        assert "shared" not in re.sub(r'""".*?"""', "", module.read_text(), flags=re.S), module.name


def test_reference_samples():
    cycle = load_cycle("sort1")
    first, last = cycle.reference(0), cycle.reference(len(cycle) - 1)
    assert first.step == 0 and not first.finished and first.reference_speed == 0.0
    assert first.reference_acceleration == pytest.approx(4 / 3.6)
    assert last.finished and last.step == len(cycle) - 1
    with pytest.raises(IndexError):
        cycle.reference(len(cycle))
    with pytest.raises(IndexError):
        cycle.reference(-1)


def test_cycle_arrays_are_read_only():
    cycle = load_cycle("sort1")
    with pytest.raises(ValueError):
        cycle.speed[3] = 1.0
    with pytest.raises(AttributeError):
        cycle.dt = 2.0  # frozen


# ----------------------------------------------------------------------------- CSV variants

BASE_T = [0, 1, 2, 3, 4, 5, 6, 7]
BASE_KMH = [0, 3.6, 10.8, 18, 18, 10.8, 3.6, 0]
BASE_PCT = [0, 0, 2, 4, 4, 2, 0, -1]


def _csv(speed_col, speeds, grade_col=None, grades=None, comments=True):
    lines = ["# my test cycle", "# measured on a bench"] if comments else []
    lines.append(",".join(["time_s", speed_col] + ([grade_col] if grade_col else [])))
    for i, t in enumerate(BASE_T):
        cells = [repr(float(t)), repr(float(speeds[i]))] + ([repr(float(grades[i]))] if grade_col else [])
        lines.append(",".join(cells))
        if comments and i == 3:
            lines += ["", "# a comment in the middle", "   "]
    return "\n".join(lines) + "\n"


def test_csv_unit_variants_give_the_same_cycle(tmp_path):
    kmh = np.array(BASE_KMH, dtype=float)
    pct = np.array(BASE_PCT, dtype=float)
    variants = {
        "kmh_pct": _csv("speed_kmh", kmh, "grade_pct", pct),
        "mps_rad": _csv("speed_mps", kmh / 3.6, "grade_rad", np.arctan(pct / 100.0)),
        "mph_pct": _csv("speed_mph", kmh / 3.6 / 0.44704, "grade_pct", pct, comments=False),
    }
    loaded = [load_cycle(write(tmp_path, text, f"{k}.csv")) for k, text in variants.items()]
    for cycle in loaded:
        assert cycle.dt == 1.0
        assert np.allclose(cycle.speed, kmh / 3.6, rtol=1e-12, atol=1e-12)
        assert np.allclose(cycle.grade, np.arctan(pct / 100.0), atol=1e-12)
        assert np.allclose(cycle.acceleration, loaded[0].acceleration, atol=1e-12)
    assert loaded[0].name == "kmh_pct" and "my test cycle" in loaded[0].source
    no_grade = load_cycle(write(tmp_path, _csv("speed_kmh", kmh, comments=False), "flat.csv"))
    assert np.all(no_grade.grade == 0.0)


def test_csv_crlf_bom_quotes_and_offset_time(tmp_path):
    text = "\ufeff# windows export\r\n\"time_s\",\"speed_kmh\"\r\n10,0\r\n11, 7.2 \r\n12,0\r\n"
    cycle = load_cycle(write(tmp_path, text))
    assert np.array_equal(cycle.time, [0.0, 1.0, 2.0])
    assert np.allclose(cycle.speed, [0.0, 2.0, 0.0])
    assert "shifted" in cycle.source


def test_non_uniform_csv_is_resampled(tmp_path):
    text = "time_s,speed_mps\n0,0\n0.5,0.5\n2,2\n3,2\n"
    cycle = load_cycle(write(tmp_path, text))
    assert cycle.dt == 0.5
    assert np.allclose(cycle.speed, [0, 0.5, 1.0, 1.5, 2.0, 2.0, 2.0])
    assert load_cycle(write(tmp_path, text), dt=0.25).dt == 0.25


def test_write_then_load_round_trip(tmp_path):
    cycle = load_cycle("bogota_urban")
    for speed_unit, grade_unit in [("kmh", "pct"), ("mps", "rad"), ("mph", None)]:
        path = write_cycle_csv(cycle, tmp_path / f"rt_{speed_unit}.csv", comment="round trip",
                               speed_unit=speed_unit, grade_unit=grade_unit)
        back = load_cycle(path)
        assert back.dt == pytest.approx(cycle.dt) and len(back) == len(cycle)
        assert np.allclose(back.speed, cycle.speed, atol=1e-12)
        if grade_unit:
            assert np.allclose(back.grade, cycle.grade, atol=1e-12)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


# ----------------------------------------------------------------------------- bad input

BAD_INPUTS = [
    # (file text, line named or None, words the message must contain)
    ("", None, ["empty"]),
    ("# only a comment\n\n", None, ["empty"]),
    ("time_s,speed_kmh\n# nothing\n", 1, ["no data rows"]),
    ("speed_kmh\n0\n5\n", 1, ["time_s"]),
    ("time_s,grade_pct\n0,0\n1,0\n", 1, ["no speed column"]),
    ("time_s,speed_kmh,speed_mps\n0,0,0\n1,1,1\n", 1, ["two speed columns"]),
    ("time_s,speed_kmh,grade_pct,grade_rad\n0,0,0,0\n1,1,0,0\n", 1, ["two grade columns"]),
    ("time_s,speed_kmh,rpm\n0,0,0\n1,1,1\n", 1, ["unknown column 'rpm'", "allowed", "speed_mph"]),
    ("time_s,Speed_KMH\n0,0\n1,1\n", 1, ["unknown column", "case-sensitive"]),
    ("time_s;speed_kmh\n0;0\n1;1\n", 1, ["commas"]),
    ("time_s,speed_kmh,time_s\n0,0,0\n", 1, ["twice"]),
    ("time_s,speed_kmh,\n0,0,\n", 1, ["empty column name"]),
    ("0,0\n1,2\n", 1, ["header"]),
    ("# c\ntime_s,speed_kmh\n0,0\n1,abc\n", 4, ["column 2", "'abc' is not a number"]),
    ("time_s,speed_kmh\n0,0\n1,\n", 3, ["column 2", "empty cell"]),
    ("time_s,speed_kmh\n0,0\n1,1_0\n", 3, ["not a number"]),
    ("time_s,speed_kmh\n0,0\n1,2,3\n", 3, ["3 fields"]),
    ("time_s,speed_kmh\n0,0\n1,nan\n", 3, ["not a finite number"]),
    ("time_s,speed_kmh\n0,0\n1,-Infinity\n", 3, ["not a finite number"]),
    ("time_s,speed_kmh\n0,0\n1,1e999\n", 3, ["overflows"]),
    ("time_s,speed_kmh\n-1,0\n1,1\n", 2, ["negative time"]),
    ("time_s,speed_kmh\n0,0\n2,1\n1,2\n", 4, ["goes back", "strictly increase", "line 3"]),
    ("time_s,speed_kmh\n0,0\n1,1\n1,2\n", 4, ["repeats", "line 3"]),
    ("time_s,speed_kmh\n0,3\n", 2, ["at least 2 samples"]),
    ("time_s,speed_kmh\n0,0\n1,-2\n", 3, ["negative speed"]),
    ("time_s,speed_kmh\n0,0\n100,400\n", 3, ["speed limit", "150.0 km/h", "400.0 km/h", "sanity"]),
    ("time_s,speed_kmh\n0,0\n1,10\n2,40\n", 4, ["acceleration", "line 3", "5 m/s^2"]),
    ("time_s,speed_kmh\n0,40\n1,10\n", 3, ["acceleration", "-8.33", "line 2"]),
    ("time_s,speed_kmh,grade_pct\n0,0,0\n1,1,31\n", 3, ["column 3", "grade", "30 %"]),
    ("time_s,speed_kmh,grade_rad\n0,0,-0.3\n1,1,0\n", 2, ["grade", "30 %"]),
]


@pytest.mark.parametrize("text,line,words", BAD_INPUTS)
def test_bad_csv_is_rejected_naming_file_and_line(tmp_path, text, line, words):
    path = write(tmp_path, text)
    with pytest.raises(CycleError) as info:
        load_cycle(path)
    message = str(info.value)
    assert str(path) in message
    if line is not None:
        assert f"line {line}" in message, message
    for word in words:
        assert word in message, message
    assert isinstance(info.value, HhbusError) and isinstance(info.value, ValueError)


def test_missing_file_directory_and_unknown_name(tmp_path):
    with pytest.raises(CycleError, match="not found"):
        load_cycle(tmp_path / "nope.csv")
    with pytest.raises(CycleError, match="is a directory"):
        load_cycle(tmp_path)
    with pytest.raises(CycleError, match=r"unknown cycle 'bogota'.*bogota_urban"):
        load_cycle("bogota")


def test_not_utf8_names_line_and_column(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes("# ciclo\ntime_s,speed_kmh\n0,0\n1,1 \xe9\n".encode("latin-1"))
    with pytest.raises(CycleError, match=r"line 4, column 5: not UTF-8"):
        load_cycle(path)


def test_max_speed_argument(tmp_path):
    path = write(tmp_path, "time_s,speed_kmh\n0,0\n10,50\n20,0\n")
    assert load_cycle(path).describe()["max_speed_kmh"] == pytest.approx(50.0)
    with pytest.raises(CycleError, match=r"line 3.*above the speed limit 40.0 km/h"):
        load_cycle(path, max_speed=40 / 3.6)
    with pytest.raises(CycleError, match=r"'square'.*speed limit 20.0 km/h"):
        load_cycle("square", max_speed=20 / 3.6)
    with pytest.raises(CycleError, match="speed limit 30.0 km/h"):
        load_cycle("sort1", max_speed=30 / 3.6)
    for bad in (0.0, -1.0, float("nan"), "fast"):
        with pytest.raises(CycleError, match="max_speed"):
            load_cycle("sort1", max_speed=bad)
    assert DEFAULT_MAX_SPEED == pytest.approx(150 / 3.6)  # a sanity limit, not the bus's top speed (issue 13)


@pytest.mark.parametrize("dt", [0.0, -0.1, 10.5, float("nan"), float("inf"), "0.1", True])
def test_dt_out_of_range(dt):
    with pytest.raises(CycleError, match=r"dt"):
        load_cycle("sort1", dt=dt)
    with pytest.raises(CycleError, match=r"dt"):
        load_cycle("sort1").resample(dt)


def test_dt_limits_accepted():
    assert load_cycle("sort1", dt=10.0).dt == 10.0
    assert load_cycle("sort2", dt=0.01).dt == 0.01


# ----------------------------------------------------------------------------- resampling

@pytest.mark.parametrize("name", ["bogota_urban", "square", "sort1", "sort2", "sort3"])
@pytest.mark.parametrize("dt", [0.01, 0.05, 0.3, 1.0, 2.0])
def test_resampling_preserves_distance(name, dt):
    base = load_cycle(name)
    cycle = load_cycle(name, dt=dt)
    assert cycle.dt == dt
    assert np.allclose(np.diff(cycle.time), dt)
    assert base.duration <= cycle.duration < base.duration + dt + 1e-9
    assert cycle.distance == pytest.approx(base.distance, rel=0.005)
    assert np.all(np.isfinite(cycle.speed)) and np.all(cycle.speed >= 0.0)
    assert np.max(cycle.speed) <= np.max(base.speed) + 1e-12


def test_resampling_hits_original_samples():
    base = load_cycle("sort2")
    fine = base.resample(0.01)
    assert len(fine) == round(base.duration / 0.01) + 1
    assert np.allclose(fine.speed[::100], base.speed, atol=1e-12)
    # Linear interpolation at 0.01 s of 1 Hz data keeps the trapezoidal distance exactly.
    assert fine.distance == pytest.approx(base.distance, rel=1e-9)
    again = fine.resample(1.0)
    assert np.allclose(again.speed, base.speed, atol=1e-9)
    assert again.source.count("resampled") == 1


@pytest.mark.parametrize("name", ["bogota_urban", "square", "sort1", "sort3"])
@pytest.mark.parametrize("dt", [None, 0.01, 0.5])
def test_acceleration_consistent_with_speed(name, dt):
    cycle = load_cycle(name, dt=dt)
    v, a, h = cycle.speed, cycle.acceleration, cycle.dt
    assert np.allclose(a[1:-1], (v[2:] - v[:-2]) / (2 * h), atol=1e-12)
    assert a[0] == pytest.approx((v[1] - v[0]) / h) and a[-1] == pytest.approx((v[-1] - v[-2]) / h)
    # Integrating the acceleration gives back the speed change over the cycle.
    assert np.trapezoid(a, dx=h) == pytest.approx(v[-1] - v[0], abs=0.02 * np.max(v))
    # Speed rebuilt from the acceleration stays close to the trace everywhere.
    rebuilt = v[0] + np.concatenate([[0.0], np.cumsum((a[1:] + a[:-1]) / 2.0 * h)])
    assert np.max(np.abs(rebuilt - v)) < 0.05 * np.max(v)


def test_driving_cycle_validates_its_arrays():
    good = DrivingCycle.from_speed("x", "test", [0.0, 1.0, 0.0], 0.5)
    assert good.duration == 1.0 and good.distance == pytest.approx(0.5)
    ramp = DrivingCycle.from_speed("x", "test", [0.0, 1.0, 2.0], 0.5)
    assert ramp.distance == pytest.approx(1.0)  # trapezoidal, not a rectangle sum (1.5)
    with pytest.raises(CycleError, match="samples"):
        DrivingCycle(name="x", source="", time=np.array([0.0, 1.0]), speed=np.array([0.0, 1.0, 2.0]),
                     acceleration=np.zeros(2), grade=np.zeros(2), dt=1.0)
    with pytest.raises(CycleError, match="k \\* dt"):
        DrivingCycle(name="x", source="", time=np.array([0.0, 2.0]), speed=np.zeros(2),
                     acceleration=np.zeros(2), grade=np.zeros(2), dt=1.0)
    with pytest.raises(CycleError, match="NaN"):
        DrivingCycle.from_speed("x", "", [0.0, float("nan")], 1.0)
    with pytest.raises(CycleError, match="negative"):
        DrivingCycle.from_speed("x", "", [0.0, -1.0], 1.0)
    with pytest.raises(CycleError, match="at least 2"):
        DrivingCycle.from_speed("x", "", [0.0], 1.0)


def test_describe_counts_stops_and_idle():
    v = [0, 0, 2, 2, 0, 0, 0, 3, 0, 0]
    s = DrivingCycle.from_speed("x", "", v, 1.0).describe()
    assert s["stops"] == 2
    assert s["idle_fraction"] == pytest.approx(0.7)
    assert s["mean_running_speed_kmh"] == pytest.approx(7.0 / 3 * 3.6)
    assert s["max_speed_kmh"] == pytest.approx(10.8)
    assert s["distance_km"] == pytest.approx(0.007)
    # An idle start is not a stop, and a trace that ends moving has one stop fewer than starts.
    s = DrivingCycle.from_speed("x", "", [0, 0, 2, 2, 0, 0, 3, 3], 1.0).describe()
    assert s["stops"] == 1


# ----------------------------------------------------------------------------- properties

@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=400))
def test_arbitrary_text_raises_only_cycle_error(text):
    try:
        cycle = parse_cycle_csv(text, filename="fuzz.csv")
    except CycleError as exc:
        assert "fuzz.csv" in str(exc)
    else:
        assert np.all(np.isfinite(cycle.speed)) and len(cycle) >= 2


_cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
    st.integers(-100, 200).map(str),
    st.sampled_from(["", "x", "nan", "1e400", "-0", " 3 ", "1,2", "#", "0x10"]),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(header=st.lists(st.sampled_from(list(cycles.ALLOWED_COLUMNS) + ["other", ""]), min_size=1, max_size=4),
       rows=st.lists(st.lists(_cell, min_size=1, max_size=4), max_size=12),
       dt=st.one_of(st.none(), st.floats(0.01, 10.0)))
def test_structured_csv_raises_only_cycle_error(header, rows, dt):
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows)
    try:
        cycle = parse_cycle_csv(text, filename="fuzz.csv", dt=dt)
    except CycleError as exc:
        assert "fuzz.csv" in str(exc)
    else:
        assert np.all(np.isfinite(cycle.speed)) and np.all(np.isfinite(cycle.acceleration))


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_arbitrary_bytes_file_raises_only_cycle_error(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.csv"
        path.write_bytes(data)
        try:
            load_cycle(path)
        except CycleError as exc:
            assert str(path) in str(exc)


@settings(max_examples=200, deadline=None)
@given(speed=st.lists(st.floats(0.0, 22.0), min_size=2, max_size=60),
       grade=st.floats(-0.29, 0.29), dt_in=st.floats(0.01, 10.0), dt_out=st.floats(0.01, 10.0))
def test_resampling_never_makes_nan(speed, grade, dt_in, dt_out):
    cycle = DrivingCycle.from_speed("p", "", speed, dt_in, np.full(len(speed), grade))
    out = cycle.resample(dt_out)
    for array in (out.time, out.speed, out.acceleration, out.grade):
        assert np.all(np.isfinite(array))
    assert np.all(out.speed >= 0.0) and out.speed.max() <= max(speed) + 1e-12
    assert out.duration >= cycle.duration - 1e-9
    s = out.describe()
    assert all(math.isfinite(v) for v in s.values() if isinstance(v, float))


# ----------------------------------------------------------------------------- plotting

def test_plot_cycle_writes_png(tmp_path):
    path = plot_cycle(load_cycle("bogota_urban"), tmp_path / "sub" / "bogota.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert sorted(p.name for p in path.parent.iterdir()) == ["bogota.png"]


def test_one_resampling_routine():
    """DrivingCycle.resample and the CSV reader's non-uniform path both are resample_onto_step."""
    text = "time_s,speed_kmh,grade_pct\n0,0,0\n0.7,3,1\n1.0,5,1\n2.5,9,-2\n4.2,0,0\n"
    parsed = parse_cycle_csv(text, "x.csv", dt=0.4)
    raw_t = np.array([0, 0.7, 1.0, 2.5, 4.2])
    raw_v = np.array([0, 3, 5, 9, 0]) * cycles.KMH
    raw_g = np.arctan(np.array([0, 1, 1, -2, 0]) / 100)
    grid, speed, grade = cycles.resample_onto_step(raw_t, raw_v, raw_g, 0.4, "x")
    assert np.array_equal(parsed.time, grid) and np.array_equal(parsed.speed, speed)
    assert np.array_equal(parsed.grade, grade)
    assert grid[-1] == pytest.approx(4.4) and speed[-1] == 0.0  # past the end: the last sample holds
    base = load_cycle("sort1")
    again = base.resample(0.3)
    grid, speed, grade = cycles.resample_onto_step(base.time, base.speed, base.grade, 0.3, "x")
    assert np.array_equal(again.time, grid) and np.array_equal(again.speed, speed)
    with pytest.raises(CycleError, match=r"x\.csv: 4\.2 s at dt = 1e-07 s would need 42000001 samples"):
        cycles.resample_onto_step(raw_t, raw_v, raw_g, 1e-7, "x.csv")


def test_core_modules_import_neither_rclpy_nor_matplotlib():
    """Each module of the package alone (plots imports matplotlib only when it plots)."""
    for module in sorted(Path(cycles.__file__).parent.glob("*.py")):
        if module.stem == "__main__":
            continue
        name = "hhbus_driver.cycles" + ("" if module.stem == "__init__" else "." + module.stem)
        code = ("import sys; sys.path[:0] = %r; import %s; "
                "assert 'rclpy' not in sys.modules and 'matplotlib' not in sys.modules") % (
            [str(ROOT / "ros2_ws" / "src" / p) for p in ("hhbus_driver", "hhbus_plant", "hhbus_common")], name)
        subprocess.run([sys.executable, "-c", code], check=True, timeout=60, env={**os.environ, "PYTHONPATH": ""})


def test_core_module_does_not_import_rclpy():
    code = ("import sys; sys.path[:0] = %r; import hhbus_driver.cycles; "
            "assert 'rclpy' not in sys.modules and 'matplotlib' not in sys.modules") % (
        [str(ROOT / "ros2_ws" / "src" / p) for p in ("hhbus_driver", "hhbus_plant", "hhbus_common")],)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, env={**os.environ, "PYTHONPATH": ""})


def test_docs_statistics_table_is_current():
    table = cycles.statistics_table(load_cycle(n) for n in list_cycles())
    docs = (ROOT / "docs" / "cycles.md").read_text()
    for row in table.splitlines():
        assert row in docs, f"docs/cycles.md is stale; regenerate the table row: {row}"
    for name in list_cycles():
        assert (ROOT / "docs" / "figures" / f"cycle_{name}.png").is_file()


def test_command_line(tmp_path, capsys):
    assert cycles.main(["sort1", "--plot-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| sort1 | 133 |" in out and (tmp_path / "cycle_sort1.png").is_file()
    bad = write(tmp_path, "time_s,speed_kmh\n0,0\n1,x\n")
    assert cycles.main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "line 3" in err and err.count("\n") == 1


def test_dataclasses_replace_gives_fresh_statistics():
    import dataclasses

    cycle = load_cycle("sort1")
    assert cycle.describe()["duration_s"] == 133.0
    head = dataclasses.replace(cycle, time=cycle.time[:11], speed=cycle.speed[:11],
                               acceleration=cycle.acceleration[:11], grade=cycle.grade[:11])
    assert head.describe()["duration_s"] == 10.0 and len(head) == 11
    assert cycle.describe()["duration_s"] == 133.0
