"""Issue 14: `compare --mismatch N [--seed S]`: perturbed plants, seeded and reproducible."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from cycle_support import launch_and_stop_csv
from hhbus_analysis import mismatch as mm
from hhbus_common.errors import ArgumentError
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]


def test_draws_are_seeded_and_within_the_issue_ranges():
    a, b, c = mm.draw_plants(50, 7), mm.draw_plants(50, 7), mm.draw_plants(50, 8)
    assert a == b and a != c
    for d in a:
        for f in (d.viscosity_factor, d.leakage_factor, d.iron_loss_factor):
            assert 0.7 <= f <= 1.3
        assert 0.0 <= d.passenger_load_kg <= 3672.0 and 0.5 <= d.sensor_factor <= 2.0
    with pytest.raises(ArgumentError, match="--mismatch"):
        mm.draw_plants(0, 1)


def test_perturbed_plant_parameters():
    params = load_parameters()
    d = mm.PlantDraw(0, 1.2, 0.8, 1.1, 1000.0, 2.0, 99)
    p = mm.perturbed(params, d)
    assert p.vehicle.mass == pytest.approx(5600.0 - 3672.0 + 1000.0)
    for name in ("pump", "motor"):
        assert getattr(p, name).oil_viscosity == pytest.approx(1.2 * getattr(params, name).oil_viscosity)
        assert getattr(p, name).slip_coefficient == pytest.approx(0.8 * getattr(params, name).slip_coefficient)
    assert p.emotor.iron_loss_coefficient == pytest.approx(1.1 * params.emotor.iron_loss_coefficient)
    assert p.sensors.seed == 99 and p.sensors.pressure_lag == pytest.approx(2.0 * params.sensors.pressure_lag)
    assert params.vehicle.mass == 5600.0  # the nominal parameters are untouched


def _short_cycle(tmp_path):
    return launch_and_stop_csv(tmp_path / "short.csv")


def test_mismatch_is_reproducible_and_spreads(tmp_path):
    cycle = _short_cycle(tmp_path)
    kw = dict(variants=("fixed", "fuzzy"), dt=0.05, workers=1)
    first = mm.mismatch(cycle, 3, seed=5, **kw)
    again = mm.mismatch(cycle, 3, seed=5, **kw)
    other = mm.mismatch(cycle, 3, seed=6, **kw)
    assert first["runs"] == again["runs"] and first["stats"] == again["stats"]
    energies = [r["energy_electric_kwh"] for r in first["runs"] if r["variant"] == "fixed"]
    assert len(set(energies)) == 3  # the plants differ
    assert first["stats"]["fixed"]["energy_electric_kwh"]["std"] > 0.0
    assert first["stats"] != other["stats"]
    assert all(r["plant_model"] == "dynamic" for r in first["runs"])
    assert "fuzzy" in mm.table_text(first) and "+-" in mm.table_text(first, markdown=True)


def test_compare_mismatch_command(tmp_path):
    env = {"PYTHONPATH": ":".join(str(p) for p in (ROOT / "ros2_ws" / "src").iterdir()), "PATH": "/usr/bin:/bin"}
    out = tmp_path / "mm"
    cmd = [sys.executable, "-m", "hhbus_bringup.cli", "compare", "--cycle", _short_cycle(tmp_path), "--mismatch", "2",
           "--seed", "3", "--variants", "fixed,ideal", "--rate", "20", "--workers", "1", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    data = json.loads((out / "mismatch.json").read_text())
    assert data["plants"] == 2 and data["seed"] == 3 and set(data["stats"]) == {"fixed", "ideal"}
    assert (out / "mismatch.md").is_file() and (out / "mismatch.png").is_file()
    bad = subprocess.run(cmd[:-2] + ["--mismatch", "0"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "--mismatch" in bad.stderr
