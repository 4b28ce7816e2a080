"""The studies on the compiled loop (issue 26, hhbus_analysis.loop_choice): compare.run_variant, the
batch (the mismatch study's runs) and the sweep's `closed_loop` kernel run a variant on the compiled
loop where compiled_loop.compiled_support says it compiles, and give the very numbers the Python
objects' loop gives (every summary key and every plotted series, bit for bit); the summary names the
loop; a variant that does not compile runs on the objects, or is refused where the compiled loop
is demanded. No ROS.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hhbus_analysis import batch, loop_choice
from hhbus_analysis.compare import run_variant
from hhbus_analysis.mismatch import draw_plants
from hhbus_analysis.variants import variant
from hhbus_common.errors import ArgumentError
from hhbus_plant.params import load_parameters

SECONDS = 30.0
MEASURED = ("loop", "real_time_factor")  # what may differ between the two loops: which one, and its speed


def _same_summary(a: dict, b: dict) -> list:
    """The keys whose values differ (NaN equals NaN), MEASURED aside."""
    assert a.keys() == b.keys()
    return [k for k in a if k not in MEASURED and not (
        a[k] == b[k] or (isinstance(a[k], float) and isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k])))]


@pytest.fixture(scope="module")
def fuzzy_runs():
    return {loop: run_variant("fuzzy", "sort1", duration_s=SECONDS, loop=loop) for loop in ("auto", "objects")}


def test_fuzzy_runs_compiled_and_equals_the_objects(fuzzy_runs):
    compiled, objects = fuzzy_runs["auto"], fuzzy_runs["objects"]
    assert compiled.summary["loop"] == "compiled" and objects.summary["loop"] == "objects"
    assert _same_summary(compiled.summary, objects.summary) == []
    assert compiled.series.keys() == objects.series.keys()
    for name in compiled.series:
        assert np.array_equal(compiled.series[name], objects.series[name], equal_nan=True), name
    assert compiled.balance == objects.balance
    assert compiled.summary["energy_electric_kwh"] > 0 and compiled.summary["distance_km"] > 0.05  # it drove


@pytest.mark.parametrize("name", ["fixed", "fuzzy+regen"])
def test_every_variant_says_its_loop_and_auto_equals_objects(name):
    params = load_parameters()
    auto = run_variant(name, "sort1", duration_s=SECONDS)
    objects = run_variant(name, "sort1", duration_s=SECONDS, loop="objects")
    expected = "compiled" if loop_choice.compiled_reason(variant(name), params) is None else "objects"
    assert auto.summary["loop"] == expected and objects.summary["loop"] == "objects"
    assert _same_summary(auto.summary, objects.summary) == []


def test_the_environment_forces_the_objects(monkeypatch):
    monkeypatch.setenv(loop_choice.LOOP_ENV, "objects")
    assert run_variant("fuzzy", "sort1", duration_s=2.0).summary["loop"] == "objects"
    monkeypatch.setenv(loop_choice.LOOP_ENV, "fastest")
    with pytest.raises(ArgumentError, match="fastest"):
        run_variant("fuzzy", "sort1", duration_s=2.0)


def test_a_plugin_runs_on_the_objects_and_compiled_is_refused(tmp_path):
    path = tmp_path / "mine.py"
    path.write_text("from hhbus_hst_ctrl.strategies import Strategy\n\n\nclass Mine(Strategy):\n"
                    "    def _displacements(self, state, optimum):\n        return 1.0, 1.0\n")
    spec = f"{path}:Mine"
    assert run_variant(spec, "sort1", duration_s=2.0).summary["loop"] == "objects"
    with pytest.raises(ArgumentError, match="compiled"):
        run_variant(spec, "sort1", duration_s=2.0, loop="compiled")


def test_a_mismatched_plant_runs_compiled_and_equals_the_objects(monkeypatch, tmp_path):
    """The batch's `variant` kernel (the mismatch study): controllers on the nominal model, the plant
    drawn; the compiled loop takes the two apart as the objects do."""
    from hhbus_driver.cycles import DrivingCycle, load_cycle, write_cycle_csv

    c = load_cycle("sort1", dt=0.01)
    csv = tmp_path / "sort1_20s.csv"
    write_cycle_csv(DrivingCycle.from_speed("sort1_20s", "first 20 s of sort1", c.speed[:2001], c.dt), csv)
    s = batch.scenario(str(csv), "fuzzy", plant=draw_plants(1, 5)[0])
    compiled = batch.run_scenario(s)
    monkeypatch.setenv(loop_choice.LOOP_ENV, "objects")
    objects = batch.run_scenario(s)
    assert compiled["loop"] == "compiled" and objects["loop"] == "objects"
    strip = lambda r: json.dumps({k: v for k, v in r.items() if k not in batch.TIMING_KEYS + ("loop",)},  # noqa: E731
                                 sort_keys=True)
    assert strip(compiled) == strip(objects)
    nominal = batch.run_scenario(batch.scenario(str(csv), "fuzzy"))
    assert nominal["energy_electric_kwh"] != compiled["energy_electric_kwh"]  # the drawn plant reached the run
