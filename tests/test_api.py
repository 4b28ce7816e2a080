"""The Python API (issue 27): `import hhbus` from plain python, simulate / load_run / compare, the plots
(Figures, the backend left alone), the new report figures and formats, the pdoc reference and the
example notebook, executed.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hhbus
from hhbus_analysis.compare import run_variant
from hhbus_analysis.run_plots import PARTS, energy_breakdown

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / ".venv" / "bin" / "python"


def _plain_env() -> dict:
    """The environment of a shell that never sourced tools/env.sh."""
    drop = ("PYTHONPATH", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH", "HHBUS_ROOT", "VIRTUAL_ENV",
            "MPLBACKEND")
    return {k: v for k, v in os.environ.items() if k not in drop}


@pytest.fixture(scope="module")
def run():
    return hhbus.simulate("sort1", "fuzzy", duration_s=30.0)


def test_import_hhbus_from_plain_python_without_env_sh(tmp_path):
    """tools/setup.sh's .pth: the venv's interpreter finds the packages; the library leaves the
    backend alone (matplotlib's own choice here, the caller's when set)."""
    code = ("import matplotlib; matplotlib.use('svg'); import hhbus; "
            "r = hhbus.simulate('sort1', 'fixed', duration_s=2.0); hhbus.plot_runs(r); "
            "print(hhbus.__file__, matplotlib.get_backend(), r.summary['energy_electric_kwh'])")
    out = subprocess.run([str(VENV_PYTHON), "-c", code], capture_output=True, text=True, env=_plain_env(), cwd=tmp_path,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    path, backend, energy = out.stdout.split()
    assert "ros2_ws" in path and backend == "svg" and float(energy) > 0


def test_simulate_is_the_compare_run(run):
    again = run_variant("fuzzy", "sort1", duration_s=30.0)
    assert run.summary["energy_electric_kwh"] == again.summary["energy_electric_kwh"]
    n = len(run.commands["step"])  # 30 s at 100 Hz: 3,001 samples of the cycle, states 0..3,001
    assert n == 3001 and len(run.states["step"]) == n + 1 == run.table().num_rows
    assert run.commands["motor_displacement_fraction"].shape == (n,) and run.driver["accelerator_pedal"].shape == (n,)
    assert run.to_pandas()["vehicle_speed"].iloc[-1] == run.states["vehicle_speed"][-1]


def test_simulate_names_a_bad_strategy():
    with pytest.raises(ValueError, match="unknown variant 'nope'"):
        hhbus.simulate("sort1", "nope")


def test_the_breakdown_adds_up_and_matches_the_plant_balance(run):
    """The parts are the cells' energy; each integral agrees with the plant's own energy balance."""
    b = energy_breakdown(run.states)
    assert sum(b[p] for p in PARTS) == pytest.approx(b["battery cells"], rel=1e-12)
    kwh = {k: v / 3.6e6 for k, v in run.balance.items()}
    assert b["battery cells"] == pytest.approx(kwh["battery_internal"], rel=1e-9)
    assert b["friction brake"] == pytest.approx(kwh["brake"], rel=1e-9)
    assert b["e-motor loss"] == pytest.approx(kwh["emotor_loss"], rel=0.02)
    assert b["motor loss"] == pytest.approx(kwh["motor_loss"], rel=0.02)
    assert b["pump loss"] >= kwh["pump_loss"]  # the pump's integral includes its leakage
    assert b["other drivetrain"] >= 0.0


def test_a_bag_loads_as_the_run_it_recorded(run, tmp_path):
    loaded = hhbus.load_run(run.save_bag(tmp_path / "bag"))
    for name in ("energy_electric", "vehicle_speed", "pressure", "valve_mode", "limit_violations"):
        assert np.array_equal(loaded.states[name], run.states[name])
    assert np.array_equal(loaded.commands["motor_displacement_fraction"], run.commands["motor_displacement_fraction"])


def test_compare_and_the_plots_return_figures(run):
    from matplotlib.figure import Figure

    comparison = hhbus.compare("sort1", ["fixed", "fuzzy"], duration_s=30.0, workers=1)
    by = {r.variant: r.summary for r in comparison.results}
    assert by["fixed"]["saving_pct"] == 0.0 and by["fuzzy"]["saving_pct"] > 0.0
    assert comparison.table().column("variant").to_pylist() == ["fixed", "fuzzy"]
    assert "fuzzy" in comparison._repr_markdown_()
    fixed = hhbus.simulate("sort1", "fixed", duration_s=30.0)
    for fig in (hhbus.plot_operating_points(run), hhbus.plot_energy_breakdown(run, fixed),
                hhbus.plot_runs(run, fixed), hhbus.plot_comparison(comparison)):
        assert isinstance(fig, Figure) and fig.axes


def test_report_of_two_runs_overlays_them_in_the_format_asked(run, tmp_path):
    a, b = run.save_bag(tmp_path / "a" / "bag"), hhbus.simulate("sort1", "fixed", duration_s=30.0).save_bag(tmp_path / "b" / "bag")
    out = subprocess.run([str(ROOT / "hhbus"), "report", str(a), str(b), "--format", "svg", "--out", str(tmp_path / "ov")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    for name in ("report_overlay.svg", "report_energy.svg"):
        assert (tmp_path / "ov" / name).read_text().lstrip().startswith("<?xml")
    for run_dir in (tmp_path / "a", tmp_path / "b"):
        assert (run_dir / "report" / "report_operating_points.svg").is_file()
        assert not list((run_dir / "report").glob("*.png"))  # every figure in the format asked
    bad = subprocess.run([str(ROOT / "hhbus"), "report", str(a), str(tmp_path / "none")], capture_output=True, text=True,
                         cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.startswith("hhbus: error:") and not (tmp_path / "runs").exists()


def test_the_api_reference_builds(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pdoc", "-o", str(tmp_path), "hhbus", "hhbus_analysis.variants",
                          "hhbus_analysis.run_plots", "hhbus_analysis.conformance", "hhbus_hst_ctrl.contract",
                          "hhbus_hst_ctrl.registry", "hhbus_common.plugins"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    page = (tmp_path / "hhbus.html").read_text()
    assert "def simulate" in page or "simulate" in page
    assert "load_run" in page and "Comparison" in page and (tmp_path / "hhbus_hst_ctrl" / "contract.html").is_file()


def test_the_quickstart_notebook_runs(tmp_path):
    """docs/examples/quickstart.ipynb, executed cell by cell on the venv's kernel (nbclient)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "docs" / "examples" / "quickstart.ipynb", as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    assert sum(1 for o in outputs if "image/png" in o.get("data", {})) >= 4  # the figures, inline
    assert any("HalfWay" in json.dumps(o.get("data", {})) for o in outputs)  # the plugin ranked in the table
