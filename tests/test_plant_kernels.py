"""The quasi-static plants' compiled steps (issue 26 part 1b; docs/plant_kernels.md): the kernel against
its own Python source (`compiled=False`: `py_func`; NUMBA_DISABLE_JIT=1 for every callee too), `replay`
against `step_row` and `step`, the kernel's signature the dynamic plant's. The rows against the classes
as they were before they were compiled: tests/test_plant_rows.py.
"""
from __future__ import annotations

import importlib.util
import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hhbus_plant.components.step_kernel import N_ROW, plant_step_kernel
from hhbus_plant.kernel_plant import sample_from_row
from hhbus_plant.params import load_parameters
from hhbus_plant.plant_kernels import N_STATE, PLANT_CODES

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("record_plant_rows", ROOT / "tools" / "record_plant_rows.py")
record = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(record)
FIXTURE = np.load(record.FIXTURE)
# the compiled plants' stress cases (every limit, every valve mode, bad commands) and their first steps
COMPILED_CASES = ("electric_stress", "hst_stress", "power_split_stress")
STEPS = 2600


def _rows_close(actual, expected, rtol=1e-12):
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    return bool((same | (np.abs(actual - expected) <= rtol * np.maximum(np.abs(actual), np.abs(expected)))).all())


def _plant(case, params, **kwargs):
    plant = record.case_plant(case, params)
    if kwargs:
        plant = type(plant)(plant.params, plant.dt, initial_speed=plant._speed, **kwargs)
    return plant


@pytest.mark.parametrize("case", COMPILED_CASES)
def test_kernel_signature_is_the_dynamic_plants(case, params):
    kernel = type(_plant(case, params))._step_kernel
    assert list(inspect.signature(kernel.py_func).parameters) == list(inspect.signature(plant_step_kernel.py_func).parameters)
    assert PLANT_CODES[{"electric_stress": "electric", "hst_stress": "quasi_static", "power_split_stress": "power_split"}[case]] == type(_plant(case, params)).plant_code


@pytest.mark.parametrize("case", COMPILED_CASES)
def test_replay_equals_step_row_and_step(case, params):
    commands = FIXTURE[f"{case}/commands"].astype(float)[:STEPS]
    replayed = _plant(case, params).replay(commands)
    one_by_one = _plant(case, params)
    rows = np.array([one_by_one.step_row(*c[:4], int(c[4]), c[5] != 0.0, c[6]).copy() for c in commands])
    assert replayed.shape == (STEPS, N_ROW)
    np.testing.assert_array_equal(replayed, rows)
    stepped = record.replay_rows(_plant(case, params), commands)[1:]
    np.testing.assert_array_equal(stepped, rows)
    np.testing.assert_array_equal(record.row_of(one_by_one.state), rows[-1])
    np.testing.assert_array_equal(record.row_of(sample_from_row(rows[-1])), rows[-1])
    assert one_by_one.state_vector().shape == (N_STATE,)


@pytest.mark.parametrize("case", COMPILED_CASES)
def test_kernel_inputs_step_the_plant(case, params):
    """A loop of its own stepping the plant through kernel_inputs() (what a compiled loop does) gives
    replay's rows, and leaves the plant's state where replay leaves it."""
    commands = FIXTURE[f"{case}/commands"].astype(float)[:STEPS]
    plant = _plant(case, params)
    k = plant.kernel_inputs()
    assert k.plant_code == type(plant).plant_code and k.state is plant._vector
    unused, row, rows = np.zeros((1, 1)), np.empty(N_ROW), []
    for c in commands.tolist():
        k.step_kernel(k.constants, 0, unused, k.battery_table, unused, k.state, row, k.scratch, c[0], c[1], c[2], c[3],
                      int(c[4]), c[5] != 0.0, c[6])
        rows.append(row.copy())
    other = _plant(case, params)
    np.testing.assert_array_equal(np.array(rows), other.replay(commands))
    np.testing.assert_array_equal(plant.state_vector(), other.state_vector())
    assert plant.energy_balance() == other.energy_balance()


@pytest.mark.parametrize("case", COMPILED_CASES)
def test_kernel_equals_its_python_source(case, params):
    """compiled=False: the step kernel's source with every callee uncompiled, within 1e-12 (numba's pow)."""
    commands = FIXTURE[f"{case}/commands"].astype(float)[:STEPS]
    compiled = _plant(case, params).replay(commands)
    python = _plant(case, params, compiled=False).replay(commands)
    assert _rows_close(python, compiled)


def test_kernels_uncompiled_throughout(params, tmp_path):
    """NUMBA_DISABLE_JIT=1: every function of the kernels in Python, the same rows within 1e-12."""
    script = tmp_path / "uncompiled.py"
    script.write_text(
        "import importlib.util, json, sys\n"
        "import numpy as np\n"
        f"spec = importlib.util.spec_from_file_location('r', {str(ROOT / 'tools' / 'record_plant_rows.py')!r})\n"
        "r = importlib.util.module_from_spec(spec); spec.loader.exec_module(r)\n"
        "from hhbus_plant.params import load_parameters\n"
        "F = np.load(r.FIXTURE); out = {}\n"
        f"for case in {list(COMPILED_CASES)!r}:\n"
        f"    out[case] = r.case_plant(case, load_parameters()).replay(F[case + '/commands'].astype(float)[:{STEPS}]).tolist()\n"
        "json.dump(out, sys.stdout)\n")
    result = subprocess.run([sys.executable, str(script)], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    uncompiled = json.loads(result.stdout)
    for case in COMPILED_CASES:
        expected = _plant(case, params).replay(FIXTURE[f"{case}/commands"].astype(float)[:STEPS])
        actual = np.array(uncompiled[case], dtype=float)
        assert _rows_close(actual, expected), case


@pytest.mark.parametrize("case", COMPILED_CASES)
def test_pedal_scale(case, params):
    """The accelerator's full scale: 1 by default (section 7.3's), a positive finite number or refused;
    doubled, the rows follow the classes' before with max_tractive_torque doubled (test_plant_rows'
    `*_overdriven` cases: the motor's rated torque flagged)."""
    plant = _plant(case, params)
    assert plant.pedal_scale == 1.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            plant.pedal_scale = bad
    plant.pedal_scale = 2.0
    assert plant.pedal_scale == 2.0 and plant._constants is plant.kernel_inputs().constants
