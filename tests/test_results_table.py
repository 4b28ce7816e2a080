"""`hhbus results`' table (issue 13): the quasi-static figures beside the dynamic ones.

From a fake result set (the columns, the "-" cells), from compare(quasi_static=...) on a short CSV
cycle (the runs beside are the quasi-static runs themselves) and from a real `hhbus results` on it.
"""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from hhbus_analysis.compare import VariantResult, add_savings, compare, run_variant, table_text
from hhbus_analysis.variants import variant
from hhbus_bringup.commands.results import BEGIN, END, QUASI_STATIC_BESIDE, summary_table
from hhbus_common.errors import ArgumentError

HEADER = ("| cycle | variant | energy kWh | kWh/km | saving vs fixed | QS energy kWh | QS saving vs fixed | % of bound | "
          "speed error | e-motor speed error | EM speed ripple | power ripple | thesis |")


def _fake(variant, energy, plant_model="dynamic", qs_energy=None):
    summary = {"energy_electric_kwh": energy, "kwh_per_km": energy / 2.0, "speed_error_pct": 1.0,
               "em_speed_error_pct": 2.0, "plant_model": plant_model}
    beside = None if qs_energy is None else _fake(variant, qs_energy, "quasi_static")
    return VariantResult(variant, summary, {}, {}, quasi_static=beside)


def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_summary_table_puts_the_quasi_static_figures_beside_and_dashes_the_rest():
    results = [_fake("fixed", 1.0, qs_energy=0.8), _fake("fuzzy", 0.9, qs_energy=0.76), _fake("electric", 0.5),
               _fake("dp_bound", 0.7, "quasi_static")]
    add_savings(results)
    lines = summary_table({"c": results}).splitlines()
    assert lines[0] == HEADER
    rows = {cells[1]: cells for cells in map(_cells, lines[2:])}
    assert all(len(cells) == len(_cells(HEADER)) for cells in rows.values())
    assert rows["fixed"][4:7] == ["+0.0 %", "0.800", "+0.0 %"]
    assert rows["fuzzy"][4:7] == ["+10.0 %", "0.760", "+5.0 %"]  # against the quasi-static fixed, not the dynamic
    assert rows["electric"][5:7] == ["-", "-"] and rows["dp_bound"][5:7] == ["-", "-"]


def test_table_text_gains_the_quasi_static_columns_only_when_there_are_runs_beside():
    plain = [_fake("fixed", 1.0), _fake("fuzzy", 0.9)]
    add_savings(plain)
    assert "QS" not in table_text(plain, markdown=True)
    beside = [_fake("fixed", 1.0, qs_energy=0.8), _fake("pi", 0.9)]
    add_savings(beside)
    header, _, fixed, pi = table_text(beside, markdown=True).splitlines()
    assert "QS energy kWh" in header and "QS saving %" in header
    assert "0.8000" in fixed and "+0.00" in _cells(fixed)
    assert _cells(pi)[-3:-1] == ["-", "-"]


def test_variant_driver_is_the_thesis_driver_for_thesis_only():
    assert variant("thesis").driver == "thesis"
    assert {variant(v).driver for v in ("fixed", "fuzzy", "fuzzy_thesis", "fuzzy+regen", "electric")} == {"ours"}
    with pytest.raises(ArgumentError, match="unknown variant"):
        variant("nonsense")


@pytest.fixture(scope="module")
def short_cycle(tmp_path_factory):
    """20 s: up to 25 km/h and back to rest."""
    path = tmp_path_factory.mktemp("cycle") / "short.csv"
    speeds = [0, 3, 7, 11, 15, 19, 22, 25, 25, 25, 25, 25, 22, 18, 14, 10, 6, 3, 1, 0, 0]
    path.write_text("time_s,speed_kmh\n" + "".join(f"{t},{v}\n" for t, v in enumerate(speeds)))
    return path


def test_compare_runs_the_quasi_static_variants_beside_in_the_same_call(short_cycle):
    results = compare(str(short_cycle), ("fixed", "fuzzy", "pi"), dt=0.01, workers=2, quasi_static=("fixed", "fuzzy"))
    by = {r.variant: r for r in results}
    assert [r.variant for r in results] == ["fixed", "fuzzy", "pi"]
    assert by["pi"].quasi_static is None
    for name in ("fixed", "fuzzy"):
        assert by[name].summary["plant_model"] == "dynamic"
        qs = by[name].quasi_static
        assert qs.summary["plant_model"] == "quasi_static" and qs.variant == name
        alone = run_variant(name, str(short_cycle), 0.01, None, "quasi_static")
        assert qs.summary["energy_electric_kwh"] == alone.summary["energy_electric_kwh"]
        assert qs.summary["energy_electric_kwh"] != by[name].summary["energy_electric_kwh"]
    assert by["fixed"].quasi_static.summary["saving_pct"] == 0.0
    fuzzy_qs = by["fuzzy"].quasi_static.summary
    assert math.isclose(fuzzy_qs["saving_pct"],
                        100 * (1 - fuzzy_qs["energy_electric_kwh"] / by["fixed"].quasi_static.summary["energy_electric_kwh"]))
    already = compare(str(short_cycle), ("fixed",), dt=0.01, workers=1, plant_model="quasi_static", quasi_static=("fixed",))
    assert already[0].quasi_static is None


def test_hhbus_results_writes_the_quasi_static_columns(short_cycle, tmp_path):
    (tmp_path / "README.md").write_text(f"# x\n\n{BEGIN}\nold\n{END}\n")
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "results", "--cycles", str(short_cycle),
                           "--transmission", "hst", "--mismatch", "0", "--root", str(tmp_path)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = (tmp_path / "README.md").read_text().split(BEGIN)[1].split(END)[0].strip().splitlines()
    assert table[0] == HEADER
    rows = {cells[1]: cells for cells in map(_cells, table[2:])}
    for name in QUASI_STATIC_BESIDE:
        energy, saving = rows[name][5:7]
        assert float(energy) > 0 and saving.endswith(" %"), rows[name]
    for name in ("pi", "thesis", "dp_bound", "dp_bound_regen"):
        assert rows[name][5:7] == ["-", "-"], rows[name]
    doc = (tmp_path / "docs" / "results.md").read_text()
    assert "QS energy kWh" in doc and "QS saving %" in doc  # the per-cycle table too


def test_the_band_section_comes_from_bench_band_json(tmp_path):
    """docs/results.md's band of the headline savings (issue 26): bench/band.py's JSON, per cycle
    ideal and fuzzy with their bands and the backward kernel's band beside; none without the file."""
    import json

    from hhbus_bringup.commands.results import BAND_FILE, band_section

    assert band_section(tmp_path) == []
    band = {"commit": "abc1234", "bands": {
        "sort1": {"ideal": {"nominal_pct": 8.81, "min_pct": 7.04, "max_pct": 10.12},
                  "fuzzy": {"nominal_pct": 8.52, "min_pct": 6.9, "max_pct": 9.8}},
        "vecto_urban_9m": {"fuzzy": {"nominal_pct": 10.6, "min_pct": 9.0, "max_pct": 12.0}}},
        "backward_before": {"sort1": {"nominal_pct": 5.7, "min_pct": 4.6, "max_pct": 7.0}}}
    (tmp_path / BAND_FILE).parent.mkdir(parents=True)
    (tmp_path / BAND_FILE).write_text(json.dumps(band))
    text = "\n".join(band_section(tmp_path))
    assert "abc1234" in text
    assert "| sort1 | 8.8 % | 7.0 .. 10.1 % | 8.5 % | 6.9 .. 9.8 % | 5.7 % (4.6 .. 7.0 %) |" in text
    assert "| vecto_urban_9m | - | - | 10.6 % | 9.0 .. 12.0 % | - |" in text
