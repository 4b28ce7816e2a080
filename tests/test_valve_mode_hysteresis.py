"""The valve-mode selector's hysteresis (the fuzzy+regen chatter, a leftover of issue 24): the
brake pedal begins REGENERATION past REGENERATION_BRAKE_ON and ends it at BRAKE_PEDAL_DEADBAND; a
full accumulator (REGENERATION_MAX_STATE_OF_CHARGE) is charged again only below
REGENERATION_RESUME_STATE_OF_CHARGE (hhbus_hst_ctrl.kernels.wanted_mode, the one implementation).

Before it, bogota_urban's fuzzy+regen requested 250 valve-mode changes: a full accumulator in a
braking flipped REGENERATION/DRIVE every 0.1-0.25 s (358-362 s, 652-655 s: 98 changes), and the
driver's brake pedal, resting at ~1e-18 rather than 0 in cruise or holding speed at 0.1-2 %, asked
for REGENERATION every 0.06-1.4 s at 547-575 s. On the compiled loop (equal to the in-process loop
bit for bit: tests/test_compiled_loop.py). No ROS.
"""
from __future__ import annotations

import numpy as np
import pytest

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_common.signals import VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl import kernels
from hhbus_hst_ctrl.constants import (BRAKE_PEDAL_DEADBAND, REGENERATION_BRAKE_ON, REGENERATION_MAX_STATE_OF_CHARGE,
                                      REGENERATION_RESUME_STATE_OF_CHARGE)
from hhbus_hst_ctrl.strategies import make_strategy


DT = 0.01
DRIVE, REGENERATION = VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION


@pytest.fixture(scope="module")
def k(params):
    return make_strategy("fuzzy", params, DT, regeneration=True).modes._constants


def _wanted(k, requested, brake, soc=0.5, speed=8.0):
    return kernels.wanted_mode(k, requested, brake, 0.0, soc, speed, 0.0, 200e5)


@pytest.mark.parametrize("requested, brake, expected", [
    (DRIVE, 1e-18, DRIVE),                                   # the pedal at rest in cruise
    (DRIVE, 0.5 * (BRAKE_PEDAL_DEADBAND + REGENERATION_BRAKE_ON), DRIVE),   # speed-holding brake
    (DRIVE, 2.0 * REGENERATION_BRAKE_ON, REGENERATION),     # a braking begins it
    (REGENERATION, 0.5 * (BRAKE_PEDAL_DEADBAND + REGENERATION_BRAKE_ON), REGENERATION),   # easing off keeps it
    (REGENERATION, 0.5 * BRAKE_PEDAL_DEADBAND, DRIVE),      # released: ends it
])
def test_the_brake_pedal_has_hysteresis(k, requested, brake, expected):
    assert _wanted(k, requested, brake) == expected


def test_a_full_accumulator_is_charged_again_only_below_the_resume_level(k):
    between = 0.5 * (REGENERATION_RESUME_STATE_OF_CHARGE + REGENERATION_MAX_STATE_OF_CHARGE)
    assert _wanted(k, REGENERATION, 0.2, soc=between) == REGENERATION       # charging goes on to full
    assert _wanted(k, REGENERATION, 0.2, soc=REGENERATION_MAX_STATE_OF_CHARGE) == DRIVE
    assert _wanted(k, DRIVE, 0.2, soc=between) == DRIVE                     # not again just below full
    assert _wanted(k, DRIVE, 0.2, soc=REGENERATION_RESUME_STATE_OF_CHARGE - 1e-3) == REGENERATION


def _mode_changes(params, hysteresis=True):
    """The times (s) of fuzzy+regen's requested valve-mode changes over bogota_urban's first 660 s,
    compiled; without `hysteresis` the selector as before it (no deadband, regeneration from any
    brake pedal, charging to full again at once, valve A opened without a pre-stroke)."""
    cycle = load_cycle("bogota_urban", dt=DT).head(660.0)
    loop = build_loop(cycle, params, DT, variant="fuzzy+regen")
    if not hysteresis:
        strategy = loop[2]
        strategy.brake_deadband = strategy.regeneration_brake_on = 0.0
        strategy.regeneration_resume_soc = REGENERATION_MAX_STATE_OF_CHARGE
        strategy.prestroke_tolerance = np.inf   # and valve A opened at once, as then (no pre-stroke)
    run = run_compiled(cycle, params, DT, variant="fuzzy+regen", loop=loop)
    requested = run.hst_commands[:, 4]
    assert (requested == REGENERATION).any()                   # it regenerates
    return np.flatnonzero(np.diff(requested) != 0) * DT


def _within(changes, t0, t1):
    return int(((changes >= t0) & (changes < t1)).sum())


def test_fuzzy_regen_no_longer_chatters_on_bogota_urban(params):
    before, after = _mode_changes(params, hysteresis=False), _mode_changes(params)
    windows = ((357.0, 363.0), (650.0, 660.0), (547.0, 576.0))   # full twice; the pedal at rest, speed-holding
    assert len(before) > 150 and all(_within(before, *w) > 20 for w in windows), \
        (len(before), [_within(before, *w) for w in windows])    # 218: 49, 49, 40 (the chatter)
    assert len(after) < 100 and all(_within(after, *w) <= 6 for w in windows), \
        (len(after), [_within(after, *w) for w in windows])      # 74: 1, 1, 5
