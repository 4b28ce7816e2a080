"""Strategy plugins (issue 27): the registry, the example package pip-installed and ranked end to end
(in-process and on the graph), the file-spec route, the contract's guard and the safe state.

The example (examples/my_controller) is pip-installed into a throwaway target directory put on
PYTHONPATH (the venv stays as it was); importlib.metadata finds its entry point there.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hhbus_analysis.conformance import check_strategy
from hhbus_analysis.variants import VARIANTS, variant
from hhbus_common.plugins import PluginError
from hhbus_common.signals import measured, replace
from hhbus_hst_ctrl.contract import GuardedStrategy, StrategyContractError, sensor_view
from hhbus_hst_ctrl.registry import strategies
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.dynamic_plant import make_plant
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "my_controller"
HHBUS = str(ROOT / "hhbus")

BAD = '''
import math
from hhbus_hst_ctrl.strategies import Strategy


class NanAfter(Strategy):
    """Dm NaN from step 150 on."""
    def _displacements(self, state, optimum):
        return (math.nan if state.step >= 150 else 1.0), 1.0

    def command(self, state):
        cmd = super().command(state)
        if state.step >= 150:
            from dataclasses import replace
            cmd = replace(cmd, motor_displacement_fraction=math.nan)
        return cmd


class RaisesAt(Strategy):
    def _displacements(self, state, optimum):
        if state.step == 120:
            raise RuntimeError("my bug")
        return 1.0, 1.0


class OutOfRange(Strategy):
    def _displacements(self, state, optimum):
        return 1.0, 1.0

    def command(self, state):
        from dataclasses import replace
        return replace(super().command(state), pump_displacement_fraction=1.5)


class Slow(Strategy):
    def _displacements(self, state, optimum):
        end = __import__("time").process_time() + 0.008
        while __import__("time").process_time() < end:
            pass
        return 1.0, 1.0


class WarmsUp(Strategy):
    """Spends 0.9 s CPU in its first call (a kernel compiled on a cold cache), then nothing."""
    warm = False

    def _displacements(self, state, optimum):
        if not WarmsUp.warm:
            WarmsUp.warm = True
            end = __import__("time").process_time() + 0.9
            while __import__("time").process_time() < end:
                pass
        return 1.0, 1.0


class Peeks(Strategy):
    """Records what it was given: the contract hides the plant's unmeasurable quantities."""
    seen = []

    def _displacements(self, state, optimum):
        Peeks.seen.append(state)
        return 1.0, 1.0
'''


def _cycle_csv(path: Path) -> Path:
    """30 s: 0 -> 40 km/h in 10 s, 8 s cruise, braking to rest in 8 s, 4 s standing."""
    rows = ["time_s,speed_kmh"] + [f"{t},{s}" for t, s in ((0, 0), (10, 40), (18, 40), (26, 0), (30, 0))]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """examples/my_controller pip-installed (a copy: the build leaves the repository untouched)."""
    work = tmp_path_factory.mktemp("plugin")
    source = work / "my_controller"
    shutil.copytree(EXAMPLE, source)
    target = work / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target), str(source)], check=True)
    assert (target / "my_controller.py").is_file()
    return target


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bad") / "bad_plugins.py"
    path.write_text(BAD)
    return path


@pytest.fixture
def on_path(site, monkeypatch):
    monkeypatch.syspath_prepend(str(site))
    strategies._cache.clear()
    yield site
    strategies._cache.clear()


def _env(site: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(site) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _hhbus(*args, env=None, cwd=None):
    return subprocess.run([HHBUS, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=600)


def test_the_entry_point_is_found_by_name(on_path):
    assert "my_controller" in strategies.names()
    plugin = strategies.get("my_controller")
    assert not plugin.builtin and "hhbus-my-controller" in plugin.origin
    assert variant("my_controller+regen").regeneration and variant("my_controller").driver == "ours"
    assert "my_controller" not in VARIANTS  # the named variants stay the bench's own


def test_unknown_and_broken_names_are_one_clear_error(tmp_path):
    with pytest.raises(PluginError, match="unknown strategy 'nope'.*fixed, ideal"):
        strategies.get("nope")
    with pytest.raises(PluginError, match="no such file"):
        strategies.get(str(tmp_path / "missing.py") + ":X")
    (tmp_path / "broken.py").write_text("raise ImportError('half written')\n")
    with pytest.raises(PluginError, match="broken.py.*ImportError: half written"):
        strategies.get(str(tmp_path / "broken.py") + ":X")
    (tmp_path / "empty.py").write_text("")
    with pytest.raises(PluginError, match="defines no 'Missing'"):
        strategies.get(str(tmp_path / "empty.py") + ":Missing")


def test_a_plugin_sees_the_sensor_channels_only(bad):
    params = load_parameters()
    name = f"{bad}:Peeks"
    strategy = make_strategy(name, params, 0.01)
    assert isinstance(strategy, GuardedStrategy)
    state = replace(make_plant(params, 0.01).initial_state(), step=3, time=0.03, vehicle_speed=5.0,
                    accelerator_pedal=0.4, tractive_force=1e3, tractive_torque=400.0, tractive_torque_demand=500.0,
                    road_load_force=100.0, motor_speed=50.0, sensed_vehicle_speed=5.1, sensed_emotor_speed=300.0)
    strategy.command(state)
    seen = strategies.get(name).obj.seen[-1]
    assert math.isnan(seen.tractive_torque) and math.isnan(seen.tractive_force) and math.isnan(seen.road_load_force)
    assert seen.vehicle_speed == 5.1 == measured(state, "vehicle_speed")  # the encoder, not the truth
    assert seen.tractive_torque_demand == 500.0 and seen.accelerator_pedal == 0.4 and seen.step == 3
    assert sensor_view(state).motor_speed == state.sensed_motor_speed != state.motor_speed  # the pickup


@pytest.mark.parametrize("cls, what", [("NanAfter", "motor_displacement_fraction = nan is not a finite number"),
                                       ("RaisesAt", "command\\(\\) raised RuntimeError: my bug"),
                                       ("OutOfRange", "pump_displacement_fraction = 1.5 is outside"),
                                       ("Slow", "too slow for realtime")])
def test_the_guard_names_the_plugin_and_what_broke(bad, cls, what):
    with pytest.raises(StrategyContractError, match=f"strategy plugin '{bad}:{cls}' broke its contract at step \\d+: {what}"):
        check_strategy(f"{bad}:{cls}", duration_s=3.0, coast_policies=("hold",))


def test_the_safe_command_holds_the_displacements_and_cuts_the_torque(bad):
    params = load_parameters()
    guard = make_strategy(f"{bad}:RaisesAt", params, 0.01)
    state = make_plant(params, 0.01).initial_state()
    ok = guard.command(state)
    safe = guard.safe_command(state)
    assert (safe.motor_displacement_fraction, safe.pump_displacement_fraction) == (ok.motor_displacement_fraction,
                                                                                   ok.pump_displacement_fraction)
    assert safe.emotor_enabled is False and safe.valve_mode == 0 and math.isnan(safe.reference_emotor_speed)


def test_the_warm_up_is_not_judged(bad):
    """A first call that compiles (0.9 s, 9 ms per call over the first window: the CI failure of
    stop 35 on a cold numba cache) is the warm-up; the windows after it are judged."""
    figures = check_strategy(f"{bad}:WarmsUp", duration_s=3.0, coast_policies=("hold",))["coast_policies"]["hold"]
    assert figures["warmup_cpu_us_per_call"] > 5000 > figures["cpu_us_per_call"] > 0


@pytest.mark.parametrize("name", [n for n in strategies.builtin_names() if n != "power_split"] + ["my_controller"])
def test_conformance(name, on_path):
    """The contract's conformance test on every registered HST strategy (power_split drives its own
    transmission: tests/test_power_split.py) and on the example plugin."""
    figures = check_strategy(name, duration_s=20.0)
    assert set(figures["coast_policies"]) == {"hold", "destroke", "freewheel"}
    assert all(f["cpu_us_per_call"] > 0 for f in figures["coast_policies"].values())


def test_the_example_package_is_ranked_against_fuzzy(site, tmp_path):
    """The pip-installed example by its entry point, and the same class by its file spec: one energy."""
    cycle = _cycle_csv(tmp_path / "short.csv")
    spec = f"{EXAMPLE / 'my_controller.py'}:MyController"
    r = _hhbus("compare", "--cycle", str(cycle), "--variants", "fixed,fuzzy,my_controller", "--strategy", spec,
               "--no-bound", "--workers", "1", "--out", str(tmp_path / "inproc"), env=_env(site))
    assert r.returncode == 0, r.stderr
    assert "my_controller" in r.stdout
    inproc = json.loads((tmp_path / "inproc" / "compare.json").read_text())["variants"]
    mine = inproc["my_controller"]["energy_electric_kwh"]
    assert mine == inproc[spec]["energy_electric_kwh"]
    assert 0.5 * inproc["fuzzy"]["energy_electric_kwh"] < mine < 1.5 * inproc["fixed"]["energy_electric_kwh"]


def _doc_block(text: str, marker: str) -> str:
    block = text.split(f"<!-- {marker}:begin -->", 1)[1].split(f"<!-- {marker}:end -->", 1)[0]
    return block.split("```", 2)[1].split("\n", 1)[1]


def test_the_steps_of_docs_plugins_md(tmp_path):
    """docs/plugins.md as a new user follows it: the file outside the repository, compare, the
    conformance test, run and compare on the graph (which equals the in-process table), the package
    installed (into a target directory here) and ranked by its entry-point name."""
    doc = (ROOT / "docs" / "plugins.md").read_text()
    home = tmp_path / "my_ctrl"
    home.mkdir()
    (home / "mine.py").write_text(_doc_block(doc, "plugin-file"))
    (home / "pyproject.toml").write_text(_doc_block(doc, "plugin-pyproject"))
    cycle = str(_cycle_csv(tmp_path / "short.csv"))
    site = tmp_path / "site"
    env = _env(site)
    lines = [ln for marker in ("plugin-steps", "plugin-install") for ln in _doc_block(doc, marker).splitlines() if ln.strip()]
    assert len(lines) == 6
    for line in lines:
        line = line.replace("~/my_ctrl", str(home)).replace("--cycle sort1", f"--cycle {cycle}")
        line = line.replace("pip install --no-build-isolation", f"pip install -q --no-build-isolation --no-deps --no-index --target {site}")
        r = subprocess.run(["bash", "-c", line], capture_output=True, text=True, cwd=ROOT, env=env, timeout=900)
        assert r.returncode == 0, f"{line}\n{r.stdout}\n{r.stderr}"
        if "conformance" in line:
            assert "conforms to docs/strategy_contract.md" in r.stdout
    spec = f"{home}/mine.py:Mine"
    inproc = json.loads((home / "compare" / "compare.json").read_text())["variants"]
    graph = json.loads((home / "graph" / "compare.json").read_text())["variants"]
    installed = json.loads((home / "compare-installed" / "compare.json").read_text())["variants"]
    assert inproc[spec]["energy_electric_kwh"] < inproc["fixed"]["energy_electric_kwh"]
    assert graph[spec]["energy_electric_kwh"] == pytest.approx(inproc[spec]["energy_electric_kwh"], rel=1e-9)
    assert graph["fuzzy"]["energy_electric_kwh"] == pytest.approx(inproc["fuzzy"]["energy_electric_kwh"], rel=1e-9)
    assert installed["mine"]["energy_electric_kwh"] == inproc[spec]["energy_electric_kwh"]
    assert (home / "run" / "bag" / "metadata.yaml").is_file()
    assert json.loads((home / "run" / "summary.json").read_text())["strategy"] == spec


def test_a_plugin_that_breaks_the_contract_ends_the_run_in_the_safe_state(bad, tmp_path):
    cycle = _cycle_csv(tmp_path / "short.csv")
    r = _hhbus("compare", "--cycle", str(cycle), "--variants", f"fixed,{bad}:RaisesAt", "--no-bound", "--workers", "1",
               "--out", str(tmp_path / "cmp"))
    assert r.returncode == 2 and not (tmp_path / "cmp").exists()
    assert f"hhbus: error: strategy plugin '{bad}:RaisesAt' broke its contract at step 120" in r.stderr
    out = tmp_path / "run"
    r = _hhbus("run", "--cycle", str(cycle), "--strategy", f"{bad}:RaisesAt", "--out", str(out), "--no-plots", "--quiet")
    assert r.returncode == 1, r.stderr
    assert "RaisesAt" in r.stderr and "broke its contract at step 120" in r.stderr
    assert (out / "bag" / "metadata.yaml").is_file() and (out / "summary.json").is_file()  # the bag closed
    from hhbus_bringup.report import load_bag_series
    hst = load_bag_series(out / "bag")["hst"]
    assert int(hst["step"][-1]) == 120 and not bool(hst["emotor_enabled"][-1])  # the safe command, recorded
    assert bool(hst["emotor_enabled"][:-1].all())


def test_sweep_batch_and_mismatch_take_a_plugin(tmp_path):
    """A file spec through the sweep's spec check, the batch (the one way sweeps and mismatch studies
    run) and a mismatch scenario: the batch's energy is the in-process compare's."""
    from hhbus_analysis import batch, mismatch, sweep
    from hhbus_analysis.compare import run_variant

    spec = f"{EXAMPLE / 'my_controller.py'}:MyController"
    assert sweep.check_value("strategy", spec, kernel="closed_loop") == spec
    assert sweep.check_value("strategy", spec + "+regen", kernel="closed_loop") == spec + "+regen"
    with pytest.raises(sweep.SweepSpecError, match="strategy.*'nope' is not one of fixed"):
        sweep.check_value("strategy", "nope", kernel="closed_loop")
    cycle = str(_cycle_csv(tmp_path / "short.csv"))
    row = batch.run_batch([batch.scenario(cycle, spec, plant_model="dynamic")], workers=1)[0]
    assert row["energy_electric_kwh"] == run_variant(spec, cycle, plant_model="dynamic").summary["energy_electric_kwh"]
    draw = mismatch.draw_plants(1, 0)[0]
    assert mismatch.scenarios(cycle, [draw], [spec], 0.01)[0]["changes"]["strategy"] == spec
