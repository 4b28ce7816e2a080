"""The quasi-static, electric and power-split plants against their recorded rows (issue 26 part 1b).

tests/data/plant_rows_v1.npz holds, per case, the commands and the rows of the Python classes as
they were before their steps were compiled (tools/record_plant_rows.py, the commit it names): the
closed-loop cases' first 30 s of sort1 and bogota_urban, and open-loop cases that reach every limit
(pressure relief, pump, motor and e-motor speeds, the e-motor's torque and power) and the accumulator's
valve modes, with bad commands (NaN, inf, out of range, an unknown valve mode) put in. Today's plants,
stepped through `step` (the samples the loop gets), must give the same rows: equal, or within 1e-12
relative, NaN where NaN; and the same final energy balance.
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from hhbus_plant.components.step_kernel import ROW_NAMES


ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("record_plant_rows", ROOT / "tools" / "record_plant_rows.py")
record = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(record)
FIXTURE = np.load(record.FIXTURE)
RTOL = 1e-12


def assert_rows_equal(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Equal, or within RTOL relative of the larger magnitude; NaN where NaN (the first difference named)."""
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    close = np.abs(actual - expected) <= RTOL * np.maximum(np.abs(actual), np.abs(expected))
    bad = ~(same | close)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise AssertionError(f"{what}: {int(bad.sum())} values differ; first at row {k} ({ROW_NAMES[j]}): "
                             f"{actual[k, j]!r} != {expected[k, j]!r}")


def test_fixture_names_its_commit():
    assert len(str(FIXTURE["commit"])) == 40 and str(FIXTURE["dirty"]) == ""
    assert tuple(FIXTURE["cases"]) == record.CASES


@pytest.mark.parametrize("case", record.CASES)
def test_rows_as_recorded(case, params):
    commands = FIXTURE[f"{case}/commands"].astype(float)
    plant = record.case_plant(case, params)
    rows = record.replay_rows(plant, commands)[FIXTURE[f"{case}/row_index"]]
    assert_rows_equal(rows, FIXTURE[f"{case}/rows"], case)
    balance = plant.energy_balance()
    names = [str(n) for n in FIXTURE[f"{case}/balance_names"]]
    assert sorted(balance) == names
    actual = np.array([balance[n] for n in names])[None, :]
    expected = FIXTURE[f"{case}/balance"][None, :]
    same = (actual == expected) | (np.abs(actual - expected) <= RTOL * np.maximum(np.abs(actual), np.abs(expected)))
    # the residual is a difference of large sums: within 1e-12 of the largest term
    scale = np.max(np.abs(expected))
    residual = names.index("residual")
    assert math.isclose(actual[0, residual], expected[0, residual], rel_tol=0.0, abs_tol=RTOL * scale)
    same[0, residual] = True
    assert same.all(), [n for n, ok in zip(names, same[0]) if not ok]
