"""Regression oracle (issue 13): with every issue-13 effect switched off
(`BusParameters.without_issue13_effects`), today's plant reproduces, bit for bit, the plant from
before those effects existed, driven by the same commands (tests/make_plant_oracle.py recorded
tests/data/plant_oracle_v1.npz with the code of commit ac283b0: SORT 1's first 60 s, the commands
of fixed, fuzzy and fuzzy+regen, replayed open loop). Only the plant is under test: the driver and
the strategies may change without moving it. Fields PlantState gained since are not in the file;
every one that is must match: integers and flags exactly, floats within 1e-12 of the field's largest
magnitude (issue 25's one Wilson loss function, components/wilson.py, groups the loss sums differently
from the hand-written copies the oracle was recorded with: 1-4 ulp per step, carried by the state;
the worst field, the energy balance's residual, 6.2e-13 of its largest value).
"""
import numpy as np
import pytest

from make_plant_oracle import ORACLE_PATH, ORACLE_VARIANTS, replay
from hhbus_plant.params import load_parameters


@pytest.fixture(scope="module")
def oracle():
    with np.load(ORACLE_PATH) as data:
        return {k: data[k] for k in data.files}


def _states(arrays):
    return [k for k in arrays if "/command/" not in k and k != "grade"]


def test_everything_off_reproduces_the_oracle_bit_for_bit(oracle):
    replayed = replay(load_parameters().without_issue13_effects(), oracle)
    recorded = _states(oracle)
    assert len(recorded) > 150 and all(any(k.startswith(v + "/") for k in recorded) for v, _ in ORACLE_VARIANTS)
    for key in recorded:
        assert key in replayed, f"{key} is no longer produced"
        expected, got = np.asarray(oracle[key]), np.asarray(replayed[key])
        if np.issubdtype(expected.dtype, np.floating):
            assert got.shape == expected.shape, key
            finite = np.isfinite(expected)
            np.testing.assert_array_equal(got[~finite], expected[~finite], err_msg=key)  # NaN, inf where they were
            scale = float(np.max(np.abs(expected[finite]))) if finite.any() else 0.0
            np.testing.assert_allclose(got[finite], expected[finite], rtol=0.0, atol=1e-12 * scale, err_msg=key)
        else:
            np.testing.assert_array_equal(got, expected, err_msg=key)
    # the regeneration run did use the accumulator, so its path is covered too
    assert np.max(oracle["fuzzy+regen/valve_mode"]) >= 1 and oracle["fuzzy+regen/balance/accumulator_in"] > 0


def test_the_effects_on_move_the_numbers(oracle):
    """The oracle can fail: the default parameters (effects on) give other states."""
    now = replay(load_parameters(), oracle)
    assert not np.array_equal(now["fixed/energy_electric"], oracle["fixed/energy_electric"])
    assert now["fixed/balance/charge_pump"] > 0 and now["fixed/balance/idle_coast"] > 0
