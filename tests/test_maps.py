"""Optimisation maps (hhbus_plant.maps): optimum, limits, kernel vs evaluate_hst, file format, provenance,
lookup; the studies over them (hhbus_analysis.map_studies)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hhbus_analysis import map_studies
from hhbus_plant import hst, maps
from hhbus_common.errors import ArgumentError, MapError
from hhbus_plant.params import load_parameters

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small_map(params):
    return maps.build_optimal_map(params, 12, 10, 9, 7, chunk_bytes=20_000)


def _kernel_and_reference(params, t, v, xm, xp):
    """evaluate_hst at the candidates, and the search kernel's P_e, T_EM, P_mech, pump speed
    numerator and feasibility there (hst.candidate_search_terms x pump_basis)."""
    ref = hst.evaluate_hst(params, t, v, xm, xp)
    terms = hst.candidate_search_terms(params, t, v, xm)
    basis = hst.pump_basis(xp)
    pe = np.einsum("ij,ji->i", terms.electric_power_coefficients, basis)
    te = np.einsum("ij,ji->i", terms.emotor_torque_coefficients, basis)
    pm = np.einsum("ij,ji->i", terms.mechanical_power_coefficients, basis)
    ok = terms.motor_feasible & hst.candidate_pump_limits(params, terms.pump_speed_numerator, te, pm, xp)
    return ref, pe, te, pm, terms.pump_speed_numerator, ok


def test_kernel_equals_evaluate_hst(params):
    rng = np.random.default_rng(1)
    n = 5000
    t = rng.uniform(1, 6000, n)
    v = rng.uniform(0.0, 22, n)
    xm = rng.uniform(0.1, 1, n)
    xp = rng.uniform(0.1, 1, n)
    ref, pe, te, pm, numerator, ok = _kernel_and_reference(params, t, v, xm, xp)
    np.testing.assert_allclose(pe, ref.electric_power, rtol=1e-11)
    np.testing.assert_allclose(te, ref.emotor_torque, rtol=1e-11)
    np.testing.assert_allclose(pm, ref.emotor_mechanical_power, rtol=1e-11)
    np.testing.assert_allclose(numerator / xp, ref.pump_speed, rtol=1e-11)
    assert 0.05 < ref.feasible.mean() < 0.95  # the sample exercises both sides of the limits
    np.testing.assert_array_equal(ok, ref.feasible)


def _brute_force(params, omap, i, j):
    """The thesis' method at one mesh point: every (Dm, Dp) through evaluate_hst."""
    best = (None, -np.inf)
    for a, dm in enumerate(omap.motor_fractions):
        for b, dp in enumerate(omap.pump_fractions):
            op = hst.evaluate_hst(params, omap.torque[i], omap.speed[j], dm, dp)
            if bool(op.feasible) and float(op.total_efficiency) > best[1]:
                best = ((a, b), float(op.total_efficiency))
    return best


def test_optimum_never_worse_than_any_feasible_candidate(params, small_map):
    rng = np.random.default_rng(2)
    checked_feasible = 0
    points = [(int(rng.integers(12)), int(rng.integers(10))) for _ in range(10)] + [(11, 9), (0, 0), (11, 0)]
    for i, j in points:
        pair, eta = _brute_force(params, small_map, i, j)
        if pair is None:
            assert not small_map.feasible[i, j]
            assert np.isnan(small_map.fields["total_efficiency"][i, j])
            continue
        checked_feasible += 1
        assert small_map.feasible[i, j]
        assert small_map.fields["total_efficiency"][i, j] >= eta * (1 - 1e-12)
        assert small_map.fields["total_efficiency"][i, j] == pytest.approx(eta, rel=1e-12)
    assert checked_feasible >= 5


def test_every_recorded_optimum_satisfies_every_limit(params, small_map):
    f = small_map.fields
    ok = small_map.feasible
    tt, vv = np.meshgrid(small_map.torque, small_map.speed, indexing="ij")
    op = hst.evaluate_hst(params, tt[ok], vv[ok], f["motor_displacement_fraction"][ok],
                          f["pump_displacement_fraction"][ok])
    assert op.feasible.all()
    assert np.all(op.pressure <= params.max_pressure * (1 + 1e-9))
    assert np.all(op.pump_speed <= params.pump.max_speed * (1 + 1e-9))
    assert np.all(op.motor_speed <= params.motor.max_speed * (1 + 1e-9))
    assert np.all(op.emotor_speed <= params.emotor.max_speed * (1 + 1e-9))
    assert np.all(op.emotor_torque <= params.emotor.max_torque * (1 + 1e-9))
    assert np.all(op.emotor_mechanical_power <= params.emotor.max_power * (1 + 1e-9))
    for name in maps.FIELDS:
        np.testing.assert_allclose(f[name][ok], np.asarray(getattr(op, name), float)
                                   if hasattr(op, name) else f[name][ok], rtol=1e-12)


def test_infeasible_points_are_nan_and_masked(small_map):
    assert 0 < small_map.feasible.mean() < 1  # high torque at high speed is beyond the e-motor power
    for name, arr in small_map.fields.items():
        assert np.all(np.isnan(arr[~small_map.feasible])), name
        assert np.all(np.isfinite(arr[small_map.feasible])), name
    wheel_power = small_map.torque[:, None] * small_map.speed[None, :] / load_parameters().vehicle.wheel_radius
    infeasible_by_power = wheel_power > load_parameters().emotor.max_power
    assert not small_map.feasible[infeasible_by_power].any()


def test_chunking_does_not_change_the_result(params, small_map):
    other = maps.build_optimal_map(params, 12, 10, 9, 7, chunk_bytes=10**9, tables=False)
    for name in ("motor_displacement_fraction", "pump_displacement_fraction", "electric_power"):
        np.testing.assert_array_equal(other.fields[name], small_map.fields[name])


def test_progress_is_reported(params):
    calls = []
    maps.build_optimal_map(params, 6, 5, 4, 4, chunk_bytes=2000, progress=lambda d, t: calls.append((d, t)),
                           tables=False)
    assert len(calls) > 1
    assert calls[-1] == (30, 30)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_bad_arguments_raise(params):
    with pytest.raises(ArgumentError, match="torque_points"):
        maps.build_optimal_map(params, 201, 10)
    with pytest.raises(ArgumentError, match="pump_fractions"):
        maps.build_optimal_map(params, 5, 5, 5, 102)
    with pytest.raises(ArgumentError, match="motor_fractions"):
        maps.build_optimal_map(params, 5, 5, [0.5, 0.4], 5)
    with pytest.raises(ArgumentError, match="chunk_bytes"):
        maps.build_optimal_map(params, 5, 5, 5, 5, chunk_bytes=0)


def test_save_load_round_trip(params, small_map, tmp_path):
    npz, js = maps.save_map(small_map, tmp_path / "m.npz")
    assert npz.is_file() and js.is_file()
    meta = json.loads(js.read_text())
    assert meta["parameter_hash"] == params.source_hash
    assert set(meta["code"]["modules"]) == set(maps.CODE_MODULES)
    loaded = maps.load_map(tmp_path / "m.npz", params)
    np.testing.assert_array_equal(loaded.torque, small_map.torque)
    np.testing.assert_array_equal(loaded.feasible, small_map.feasible)
    for name in maps.FIELDS:
        np.testing.assert_array_equal(loaded.fields[name], small_map.fields[name])
    np.testing.assert_array_equal(loaded.tables["sol_P_HM"], small_map.tables["sol_P_HM"])
    assert not list(tmp_path.glob(".*tmp"))  # no temp files left behind


def test_stale_map_is_refused_and_rebuilt(params, small_map, tmp_path):
    pdir = tmp_path / "params"
    pdir.mkdir()
    for path in (REPO / "maps").glob("*.yaml"):  # every parameter file, whatever their set
        shutil.copy(path, pdir / path.name)
    maps.save_map(small_map, tmp_path / "m.npz")
    text = (pdir / "vehicle.yaml").read_text().replace("air_density: 0.91", "air_density: 1.2")
    assert "air_density: 1.2" in text
    (pdir / "vehicle.yaml").write_text(text)
    changed = load_parameters(pdir)
    with pytest.raises(MapError, match=r"parameter files changed.*\./hhbus maps build"):
        maps.load_map(tmp_path / "m.npz", changed)
    rebuilt = maps.load_map(tmp_path / "m.npz", changed, rebuild=True)
    assert rebuilt.metadata["parameter_hash"] == changed.source_hash
    assert rebuilt.fields["total_efficiency"].shape == (12, 10)
    assert maps.load_map(tmp_path / "m.npz", changed).metadata["parameter_hash"] == changed.source_hash


def test_code_change_is_detected(params, small_map, tmp_path):
    maps.save_map(small_map, tmp_path / "m.npz")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["code"]["modules"]["hhbus_plant.hst"] = "0" * 64
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(MapError, match=r"model code changed: hhbus_plant\.hst\."):
        maps.load_map(tmp_path / "m.npz", params)


def test_missing_and_corrupt_files(params, small_map, tmp_path):
    with pytest.raises(MapError, match="nothere.npz: optimal map file not found"):
        maps.load_map(tmp_path / "nothere.npz", params)
    maps.save_map(small_map, tmp_path / "m.npz")
    data = bytearray((tmp_path / "m.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "m.npz").write_bytes(bytes(data))
    with pytest.raises(MapError, match="m.npz: contents do not match"):
        maps.load_map(tmp_path / "m.npz", params)
    maps.save_map(small_map, tmp_path / "m.npz")
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(MapError, match="m.json: map metadata is not valid JSON"):
        maps.load_map(tmp_path / "m.npz", params)
    maps.save_map(small_map, tmp_path / "m.npz")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["build"]["mesh"] = [13, 10]
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(MapError, match="build.mesh"):
        maps.load_map(tmp_path / "m.npz", params)


def test_committed_default_map_is_current():
    omap = maps.load_map()  # refuses if the parameters or the model code changed since it was built
    assert omap.fields["total_efficiency"].shape[0] >= 60 and omap.fields["total_efficiency"].shape[1] >= 60
    assert len(omap.motor_fractions) >= 51 and len(omap.pump_fractions) >= 51
    assert (REPO / "maps" / "optimal_map.npz").stat().st_size < 5e6


def test_lookup_equals_scipy_interpolator(small_map):
    from scipy.interpolate import RegularGridInterpolator

    rng = np.random.default_rng(3)
    t = rng.uniform(small_map.torque[0], small_map.torque[-1], 300)
    v = rng.uniform(small_map.speed[0], small_map.speed[-1], 300)
    res = small_map.lookup(t, v)
    for name in maps.LOOKUP_FIELDS:
        ref = RegularGridInterpolator((small_map.torque, small_map.speed), small_map.fields[name],
                                      bounds_error=False, fill_value=np.nan)(np.stack([t, v], -1))
        np.testing.assert_allclose(getattr(res, name), ref, rtol=1e-12, equal_nan=True)
        for k in range(0, 300, 7):  # the scalar fast path gives the same numbers
            s = small_map.lookup(float(t[k]), float(v[k]))
            assert isinstance(s.feasible, bool)
            np.testing.assert_allclose(getattr(s, name), ref[k], rtol=1e-12, atol=1e-12, equal_nan=True)
    assert res.feasible.any() and (~res.feasible).any()
    np.testing.assert_array_equal(res.feasible, np.isfinite(res.motor_displacement_fraction))


@settings(max_examples=60, deadline=None)
@given(st.floats(-100, 7000, allow_nan=False), st.floats(-1, 25, allow_nan=False))
def test_scalar_lookup_matches_array_lookup(t, v):
    omap = _hyp_map()
    a = omap.lookup(np.array([t]), np.array([v]))
    s = omap.lookup(t, v)
    assert bool(a.feasible[0]) == s.feasible
    for name in maps.LOOKUP_FIELDS:
        np.testing.assert_allclose(getattr(s, name), getattr(a, name)[0], rtol=1e-12, atol=1e-12, equal_nan=True)
    n = omap.lookup_nearest_feasible(t, v)
    assert np.isfinite(n.motor_displacement_fraction) and n.feasible == s.feasible


_HYP = {}


def _hyp_map():
    if "m" not in _HYP:
        _HYP["m"] = maps.build_optimal_map(load_parameters(), 8, 8, 5, 5, tables=False)
    return _HYP["m"]


def test_outside_envelope_and_nearest_feasible(small_map):
    out = small_map.lookup(np.array([-1.0, small_map.torque[-1] * 2, small_map.torque[-1]]),
                           np.array([5.0, 5.0, small_map.speed[-1]]))
    assert not out.feasible.any()
    assert np.isnan(out.motor_displacement_fraction).all()
    near = small_map.lookup_nearest_feasible(np.array([small_map.torque[-1]]), np.array([small_map.speed[-1]]))
    assert not near.feasible[0]
    # the answer is a feasible node's optimum
    it, iv = np.nonzero(small_map.feasible)
    dm = small_map.fields["motor_displacement_fraction"][it, iv]
    assert np.any(np.isclose(dm, near.motor_displacement_fraction[0]))
    s = small_map.lookup(float("nan"), 3.0)
    assert not s.feasible and np.isnan(s.emotor_speed)


def test_appendix_tables(params, small_map):
    tb = small_map.tables
    sol = tb["sol_P_HM"]
    torque, xm, w = tb["sol_P_HM.axis0_motor_torque"], tb["sol_P_HM.axis1_motor_fraction"], tb["sol_P_HM.axis2_motor_speed"]
    assert sol.shape == (torque.size, xm.size, w.size)
    # the tabulated pressure solves eq. 5.5
    from hhbus_plant import hydraulic_units as hu
    back = hu.motor_torque(params.motor, sol, xm[None, :, None], w[None, None, :])
    np.testing.assert_allclose(back, np.broadcast_to(torque[:, None, None], sol.shape), atol=1e-6)
    # Factor_HP_Torque * M_m = M_p and Factor_HP_Vel * w_m = w_p at Dp = 1 and the reference speed
    p, xf = tb["Factor_HP.axis1_pressure"], tb["Factor_HP.axis0_motor_fraction"]
    w_ref = float(tb["Factor_HP.reference_motor_speed"])
    i, j = len(xf) // 2, len(p) // 2
    m_m = hu.motor_torque(params.motor, p[j], xf[i], w_ref)
    q = hu.motor_flow(params.motor, p[j], xf[i], w_ref)
    w_p = hu.pump_speed_for_flow(params.pump, q, p[j], 1.0)
    m_p = hu.pump_torque(params.pump, p[j], 1.0, w_p)
    assert tb["Factor_HP_Torque"][i, j] * m_m == pytest.approx(m_p, rel=1e-12)
    assert tb["Factor_HP_Vel"][i, j] * w_ref == pytest.approx(w_p, rel=1e-12)


def test_ideal_saving_and_schedule(params, small_map):
    from hhbus_driver.cycles import load_cycle

    cyc = load_cycle("sort1")
    r = map_studies.ideal_saving(cyc, params, small_map)
    from hhbus_plant.solver import solve_backward

    assert r.energy_baseline == pytest.approx(solve_backward(cyc, params, 1.0, 1.0).energy_electric)
    dm, dp, _ = map_studies.displacement_schedule(cyc, params, small_map)
    assert r.energy_map == pytest.approx(solve_backward(cyc, params, dm, dp).energy_electric)
    assert r.saving_percent == pytest.approx(100 * (r.energy_baseline - r.energy_map) / r.energy_baseline)
    assert np.all((dm >= params.motor.min_displacement_fraction) & (dm <= 1))
    assert r.driving_samples > 0


def test_float64_search_is_deterministic_across_workers(params):
    a = maps.search_optimum(params, np.linspace(100, 4000, 9), np.linspace(1, 20, 8), np.linspace(0.1, 1, 11),
                            np.linspace(0.1, 1, 11), workers=1)
    b = maps.search_optimum(params, np.linspace(100, 4000, 9), np.linspace(1, 20, 8), np.linspace(0.1, 1, 11),
                            np.linspace(0.1, 1, 11), workers=3, chunk_bytes=5000)
    np.testing.assert_array_equal(a.motor_index, b.motor_index)
    np.testing.assert_array_equal(a.pump_index, b.pump_index)


# ----------------------------------------------------------------- the search on the build's own axes
# (what maps._self_check did inside every build until it became this test)

def test_search_kernel_agrees_with_evaluate_hst_on_the_default_axes(params):
    """Seeded candidates drawn from the default build's axes: P_e and every limit of the search
    kernel (hst.candidate_search_terms) equal evaluate_hst's."""
    axes = maps.map_axes(params)
    rng = np.random.default_rng(0)
    n = 2048
    t, v = rng.choice(axes.torque, n), rng.choice(axes.speed, n)
    m, p = rng.choice(axes.motor_fractions, n), rng.choice(axes.pump_fractions, n)
    ref, pe, _te, _pm, _numerator, ok = _kernel_and_reference(params, t, v, m, p)
    assert 0.05 < ref.feasible.mean() < 0.95
    np.testing.assert_array_equal(ok, ref.feasible)
    np.testing.assert_allclose(pe[ok], ref.electric_power[ok], rtol=1e-9, atol=1e-6)


def test_vectorised_search_equals_per_point_brute_force_on_seeded_mesh_points(params):
    """At seeded mesh points of the default 100 x 100 mesh, every (Dm, Dp) of the 101 x 101 grid
    through evaluate_hst (the thesis' loop, one point at a time) picks the pair search_optimum picks."""
    axes = maps.map_axes(params)
    rng = np.random.default_rng(7)
    it, iv = rng.integers(len(axes.torque), size=12), rng.integers(len(axes.speed), size=12)
    res = maps.search_optimum(params, axes.torque[it], axes.speed[iv], axes.motor_fractions, axes.pump_fractions,
                              workers=1)
    dm, dp = np.meshgrid(axes.motor_fractions, axes.pump_fractions, indexing="ij")
    feasible_points = 0
    for k in range(len(it)):
        op = hst.evaluate_hst(params, axes.torque[it[k]], axes.speed[iv[k]], dm, dp)
        pe = np.where(op.feasible, op.electric_power, np.inf)
        flat = int(np.argmin(pe))  # ties: first pair, lowest Dm then lowest Dp, as the search
        if not np.isfinite(pe.flat[flat]):
            assert res.motor_index[k, k] == -1
            continue
        feasible_points += 1
        assert (res.motor_index[k, k], res.pump_index[k, k]) == divmod(flat, len(axes.pump_fractions))
        assert res.electric_power[k, k] == pytest.approx(pe.flat[flat], rel=1e-9)
    assert feasible_points >= 6


def test_build_no_longer_runs_a_self_check(params, monkeypatch):
    """The build computes the map and nothing else: the kernel check lives in the tests above."""
    from hhbus_plant.maps import build

    assert not hasattr(build, "_self_check") and not hasattr(maps, "_self_check")


# ------------------------------------------------------------------------------------- provenance

def _patched_sources(monkeypatch, edits):
    """Make provenance read `edits[module](original source)` for the modules in edits."""
    from hhbus_plant.maps import provenance

    original = provenance._module_source

    def source(module):
        text = original(module)
        return edits[module](text) if module in edits else text

    monkeypatch.setattr(provenance, "_module_source", source)


def _current_meta(params):
    """A map's provenance as a build with the code and parameters in force now records it."""
    return {"parameter_hash": params.source_hash, "code": maps.code_provenance()}


def test_provenance_lists_the_computing_modules_only():
    assert set(maps.CODE_MODULES) == {"hhbus_plant.maps.search", "hhbus_plant.maps.tables", "hhbus_plant.hst",
                                      "hhbus_plant.hydraulic_units", "hhbus_plant.components.wilson",
                                      "hhbus_plant.emotor", "hhbus_plant.vehicle", "hhbus_plant.hst_point",
                                      "hhbus_plant.plant_kernels"}
    assert "missing" not in maps.code_hashes().values()


def test_comments_docstrings_formatting_and_moves_do_not_make_the_map_stale(params, monkeypatch):
    import ast

    def cosmetic(text):  # comments, a docstring rewritten, annotations dropped
        text = "# a new comment at the top\n" + text.replace("\n\ndef ", "\n\n\n# a comment\ndef ", 1)
        old = ('def mesh_limits(params: BusParameters) -> tuple[float, float]:\n'
               '    """(max tractive torque at low speed (N*m, `hst.max_tractive_torque`), top speed (m/s))."""\n')
        assert old in text
        return text.replace(old, "def mesh_limits(params):\n    'A new docstring.'  # and a comment\n")

    def reorder(text):  # the last top-level function moved to the front, after the imports
        head, _sep, last = text.rpartition("\n\ndef ")
        first = head.index("\n\ndef ")
        return head[:first] + "\n\ndef " + last + "\n" + head[first:] + "\n"

    def reformat(text):  # every line laid out anew, comments gone, quotes normalised
        return ast.unparse(ast.parse(text))

    before, meta = maps.code_hashes(), _current_meta(params)
    edits = {"hhbus_plant.maps.search": cosmetic, "hhbus_plant.emotor": reorder, "hhbus_plant.vehicle": reformat,
             "hhbus_plant.hydraulic_units": reformat}
    _patched_sources(monkeypatch, edits)
    from hhbus_plant.maps import provenance

    for module, edit in edits.items():
        assert provenance._module_source(module) != provenance.module_path(module).read_text()
    assert maps.code_hashes() == before
    assert maps.staleness(meta, params) == []


def test_moving_the_store_code_does_not_make_the_map_stale(params, monkeypatch):
    from hhbus_plant.maps import provenance

    meta = _current_meta(params)
    _patched_sources(monkeypatch, {"hhbus_plant.maps.store": lambda t: t + "\n\ndef moved():\n    return 1\n"})
    assert provenance._module_source("hhbus_plant.maps.store").endswith("return 1\n")
    assert maps.staleness(meta, params) == []


def test_changing_a_loss_model_makes_the_map_stale(params, monkeypatch):
    def steeper_iron_loss(text):
        assert "speed**1.5" in text
        return text.replace("speed**1.5", "speed**1.6")

    meta = _current_meta(params)
    _patched_sources(monkeypatch, {"hhbus_plant.emotor": steeper_iron_loss})
    reasons = maps.staleness(meta, params)
    assert reasons == ["the model code changed: hhbus_plant.emotor"]


def test_changing_the_search_makes_the_map_stale(params, monkeypatch):
    meta = _current_meta(params)
    _patched_sources(monkeypatch, {"hhbus_plant.maps.search": lambda t: t.replace("indexing=\"ij\"", "indexing=\"xy\"")})
    assert maps.staleness(meta, params) == ["the model code changed: hhbus_plant.maps.search"]
