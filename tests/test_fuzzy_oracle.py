"""The shipped fuzzy systems (maps/: driver.fis, driver_thesis.fis, hst_controller.fis,
hst_controller_thesis.fis) on hypothesis-drawn inputs: the kernels every loop runs
(hhbus_fuzzy.kernels) against the reference path (inference/defuzzify, a different algorithm:
numpy polylines over the whole universe, 1e-12) and against scikit-fuzzy's ControlSystem (1e-9),
the whole-system kernel against its parts (bit for bit), and the clipping of the inputs."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import test_fuzzy_engine as te
from hhbus_fuzzy.fis import read_fis

# skfuzzy 0.5.0 calls np.maximum with three positional arguments (its own deprecation)
pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["driver.fis", "driver_thesis.fis", "hst_controller.fis", "hst_controller_thesis.fis"]
GRID_POINTS = 401
SETTINGS = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
SCALE = float(os.environ.get("HHBUS_FUZZ_SCALE", "1"))   # more examples: HHBUS_FUZZ_SCALE=10


def _grids(system):
    """Per input, GRID_POINTS over its range and every term parameter inside it: the points
    skfuzzy's antecedent universes hold, so that its interpolated fuzzification is exact there."""
    grids = []
    for v in system.inputs:
        params = [p for t in v.terms for p in t.params if v.lo <= p <= v.hi]
        grids.append(np.union1d(np.linspace(v.lo, v.hi, GRID_POINTS), params))
    return grids


@pytest.fixture(scope="module")
def shipped():
    """{name: (system, per-input grids, skfuzzy simulation on those grids)}."""
    out = {}
    for name in SHIPPED:
        system = read_fis(ROOT / "maps" / name)
        grids = _grids(system)
        width = max(len(g) for g in grids)
        points = np.column_stack([np.resize(g, width) for g in grids])
        out[name] = system, grids, te._sk_system(system, points)
    return out


@settings(max_examples=max(1, int(60 * SCALE)), **SETTINGS)
@given(data=st.data())
def test_kernels_equal_reference_and_skfuzzy(shipped, data):
    name = data.draw(st.sampled_from(SHIPPED), label="system")
    system, grids, sim = shipped[name]
    x = np.array([data.draw(st.sampled_from(g.tolist()), label=v.name)
                  for g, v in zip(grids, system.inputs)])
    kernels = system.evaluate(x)
    assert system.compiled is not None                  # the whole-system kernel ran
    reference = system.evaluate(x, path="reference")
    np.testing.assert_allclose(kernels, reference, atol=1e-12, rtol=0)
    expected = te._oracle(system, sim, x)
    for o, value in enumerate(expected):
        if np.isnan(value):                             # nothing fired: skfuzzy has no output
            assert kernels[o] == reference[o] == system.default_of(o)
        else:
            assert abs(kernels[o] - value) <= 1e-9, (name, x, kernels, value)


def _finite_inputs(system):
    """Any finite floats, weighted towards the ranges, their ends and the terms' breakpoints."""
    def one(v):
        params = sorted({float(p) for t in v.terms for p in t.params})
        return st.one_of(st.floats(v.lo, v.hi), st.sampled_from(params + [v.lo, v.hi]),
                         st.floats(allow_nan=False, allow_infinity=False))
    return st.tuples(*[one(v) for v in system.inputs])


@settings(max_examples=max(1, int(300 * SCALE)), **SETTINGS)
@given(data=st.data())
def test_kernels_whole_equal_parts_and_clip_the_inputs(shipped, data):
    name = data.draw(st.sampled_from(SHIPPED), label="system")
    system = shipped[name][0]
    x = np.array(data.draw(_finite_inputs(system), label="x"))
    whole = system.evaluate(x, path="compiled")
    np.testing.assert_array_equal(system.evaluate(x, path="fast"), whole)     # the kernels in parts
    np.testing.assert_array_equal(system.evaluate(list(x)), whole)
    clipped = np.clip(x, [v.lo for v in system.inputs], [v.hi for v in system.inputs])
    np.testing.assert_array_equal(system.evaluate(clipped), whole)
    np.testing.assert_allclose(system.evaluate(x, path="reference"), whole, atol=1e-12, rtol=0)
    universe = system.output_universe(0)
    assert universe[0] <= whole[0] <= universe[-1]
