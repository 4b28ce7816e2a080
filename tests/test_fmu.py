"""The plant as an FMI 2.0 co-simulation FMU (issue 28, docs/fmu.md): pythonfmu builds it, fmpy (a tool
we did not write) validates and simulates it with the in-process loop's commands, and the states equal
the plant's own within 1e-9; a bad FMU is refused before any step, naming what is wrong."""
from __future__ import annotations

import math
import re
import subprocess
import sys
import zipfile
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from graph_support import graph_env, unique_domain_id

DT = 0.01
MODELS = ("dynamic", "quasi_static")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """Both plant models exported once for the module."""
    from hhbus_plant.fmu.export import export_fmu
    out = tmp_path_factory.mktemp("fmu")
    return {m: export_fmu(out / f"plant_{m}.fmu", m, dt=DT) for m in MODELS}


@pytest.fixture(scope="module")
def loops():
    """The in-process closed loop on each plant model, 4 s of sort1: the commands and the states."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.params import load_parameters
    params = load_parameters()
    cycle = truncate_cycle(load_cycle("sort1", dt=DT), 4.0)
    return {m: run_closed_loop(cycle, "fuzzy", params, DT, plant=make_plant(params, DT, m)) for m in MODELS}


def state_names():
    from hhbus_common.signals import PlantStateSample
    return [f.name for f in fields(PlantStateSample)]


def as_array(rows) -> np.ndarray:
    names = state_names()
    return np.array([[float(getattr(s, n)) for n in names] for s in rows])


def assert_within(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> None:
    """Every value of `a` within `tol` of `b` (relative to |b| above 1), NaN where `b` is NaN."""
    assert a.shape == b.shape
    nan = np.isnan(b)
    assert (np.isnan(a) == nan).all(), [state_names()[j] for j in np.where((np.isnan(a) != nan).any(axis=0))[0]]
    err = np.where(nan, 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(b)))
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= tol, (err.max(), "step", worst[0], state_names()[worst[1]])


def command_signals(loop) -> np.ndarray:
    """The loop's commands as fmpy's input signal (one row per step k at t_k)."""
    from hhbus_plant.fmu.fmu_plant import input_signals
    return input_signals(loop.driver_commands, loop.hst_commands, loop.references, DT)


# ---------------------------------------------------------------- export + fmpy's checks
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validates_the_export(fmus, model):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmus[model])) == []
    md = read_model_description(str(fmus[model]))
    assert md.fmiVersion == "2.0" and md.modelExchange is None
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False
    assert md.defaultExperiment.stepSize == DT
    v = {x.name: x for x in md.modelVariables}
    # the contract's inputs and outputs, with units
    assert (v["driver.accelerator_pedal"].causality, v["driver.accelerator_pedal"].unit) == ("input", "1")
    assert (v["hst.reference_emotor_speed"].causality, v["hst.reference_emotor_speed"].unit) == ("input", "rad/s")
    assert (v["hst.valve_mode"].type, v["hst.emotor_enabled"].type) == ("Integer", "Boolean")
    assert (v["state.vehicle_speed"].causality, v["state.vehicle_speed"].unit) == ("output", "m/s")
    assert (v["state.pressure"].unit, v["state.energy_electric"].unit, v["state.motor_flow"].unit) == ("Pa", "J", "m3/s")
    assert {n.split(".", 1)[1] for n in v if n.startswith("state.")} == set(state_names())
    # parameters: fixed, with their start values and ranges
    mass = v["vehicle.mass"]
    assert (mass.causality, mass.variability, float(mass.start), mass.unit) == ("parameter", "fixed", 5600.0, "kg")
    assert float(mass.min) <= 5600.0 <= float(mass.max)
    assert (v["step_size"].causality, float(v["step_size"].start)) == ("parameter", DT)
    units = {u.name for u in md.unitDefinitions}
    assert {"m/s", "Pa", "kg", "s"} <= units


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_simulation_with_the_loops_commands_equals_the_plant(fmus, loops, model):
    """fmpy's own co-simulation master, fed the in-process loop's commands, reproduces its states."""
    from fmpy import simulate_fmu
    loop = loops[model]
    signals = command_signals(loop)
    n = len(signals)
    out = simulate_fmu(str(fmus[model]), stop_time=n * DT, step_size=DT, output_interval=DT, input=signals,
                       output=[f"state.{x}" for x in state_names()])
    assert len(out) == n + 1
    fmu_states = np.array([[float(out[f"state.{x}"][i]) for x in state_names()] for i in range(n + 1)])
    assert_within(fmu_states, as_array(loop.states))
    assert fmu_states[-1, state_names().index("distance")] > 1.0  # the bus moved: not a trivial run


@pytest.mark.flaky(reruns=1)   # the kernels' compile under a loaded suite
def test_a_python_without_hhbus_runs_the_bundled_sources(fmus, loops, tmp_path):
    """The FMU carries the plant: a Python that has no hhbus of its own (only the venv's numpy, PyYAML,
    numba, fmpy on its path) runs it from resources/python and resources/maps, and fmpy's
    states equal the host's plant. Its kernels compile there from the bundled sources (25 s alone, up
    to 120 s in the loaded suite): run uncompiled (NUMBA_DISABLE_JIT=1) the foreign Python ended in
    glibc's "corrupted double-linked list" at exit in two full suites of two (the JSON already
    printed; never alone), so the test keeps the configuration a user runs."""
    import os
    from hhbus_plant.fmu.fmu_plant import input_signals
    loop = loops["quasi_static"]
    signals = input_signals(loop.driver_commands[:150], loop.hst_commands[:150], loop.references[:150], DT)
    np.save(tmp_path / "signals.npy", signals)
    code = ("import sys, json, numpy as np\n"
            "from fmpy import simulate_fmu\n"
            f"s = np.load({str(tmp_path / 'signals.npy')!r})\n"
            f"out = simulate_fmu({str(fmus['quasi_static'])!r}, stop_time=len(s) * {DT}, step_size={DT}, "
            f"output_interval={DT}, input=s, output=['state.vehicle_speed', 'state.energy_electric'])\n"
            "print(json.dumps({'origin': sys.modules['hhbus_plant'].__file__, 'v': list(out['state.vehicle_speed']), "
            "'e': list(out['state.energy_electric'])}))\n")
    # -S: no site processing, so none of the venv's .pth files (hhbus.pth, the ROS install's paths); its
    # site-packages alone on the path (numpy, PyYAML, numba, fmpy), no ROS environment
    import sysconfig
    env = {k: os.environ[k] for k in ("PATH", "HOME", "LANG", "TMPDIR") if k in os.environ}
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    proc = subprocess.run([sys.executable, "-S", "-c", code], env=env, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "/resources/python/hhbus_plant/" in got["origin"]
    assert got["v"] == [s.vehicle_speed for s in loop.states[:151]]
    assert got["e"] == [s.energy_electric for s in loop.states[:151]]


def test_fmu_plant_steps_equal_the_plant(fmus, loops):
    """FmuPlant (what the graph's FMU plant node steps) gives the plant's states too."""
    from hhbus_plant.fmu.fmu_plant import FmuPlant
    loop = loops["dynamic"]
    plant = FmuPlant(fmus["dynamic"], DT)
    try:
        states = [plant.initial_state()]
        for d, h, r in zip(loop.driver_commands, loop.hst_commands, loop.references):
            states.append(plant.step(d, h, r.road_grade))
    finally:
        plant.close()
    assert_within(as_array(states), as_array(loop.states))
    assert type(states[-1].step) is int and type(states[-1].limit_motor_speed) is bool


def test_parameters_change_the_plant(fmus, loops):
    """vehicle.mass set before the first step is the plant built with that mass."""
    from fmpy import simulate_fmu
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.params import load_parameters
    loop = loops["quasi_static"]
    signals = command_signals(loop)
    out = simulate_fmu(str(fmus["quasi_static"]), stop_time=len(signals) * DT, step_size=DT, output_interval=DT,
                       input=signals, start_values={"vehicle.mass": 8000.0}, output=["state.vehicle_speed"])
    plant = make_plant(load_parameters().with_vehicle(mass=8000.0), DT, "quasi_static")
    speeds = [plant.initial_state().vehicle_speed]
    for d, h, r in zip(loop.driver_commands, loop.hst_commands, loop.references):
        speeds.append(plant.step(d, h, r.road_grade).vehicle_speed)
    assert np.abs(np.array(out["state.vehicle_speed"]) - speeds).max() <= 1e-9
    assert abs(speeds[-1] - loop.states[-1].vehicle_speed) > 1e-3  # the heavier bus is slower


def test_another_communication_step_is_refused(fmus):
    from fmpy.fmi2 import FMICallException
    from hhbus_common.signals import DriverCommandSample, HstCommandSample
    from hhbus_plant.fmu.fmu_plant import FmuPlant
    plant = FmuPlant(fmus["quasi_static"], DT)
    try:
        with pytest.raises(FMICallException, match=r"fmi2DoStep failed with status 2 \(discard\)"):
            plant.fmu.doStep(0.0, 2 * DT)
        assert plant.fmu.getInteger([plant.interface.description.modelVariables[
            [v.name for v in plant.interface.description.modelVariables].index("state.step")].valueReference]) == [0]
        # the instance stays usable: the right step goes on
        drive = DriverCommandSample(step=0, accelerator_pedal=0.5, brake_pedal=0.0, pedal_compression=0.5)
        hst = HstCommandSample(step=0, motor_displacement_fraction=1.0, pump_displacement_fraction=0.5,
                               reference_emotor_speed=math.nan)
        assert plant.step(drive, hst, 0.0).step == 1
    finally:
        plant.close()


def test_step_size_parameter_follows_the_run(fmus):
    """A run at 50 Hz sets step_size 0.02 s: the FMU's plant steps 0.02 s."""
    from hhbus_common.signals import DriverCommandSample, HstCommandSample
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.fmu.fmu_plant import FmuPlant
    from hhbus_plant.params import load_parameters
    fmu, ref = FmuPlant(fmus["quasi_static"], 0.02), make_plant(load_parameters(), 0.02, "quasi_static")
    try:
        drive = DriverCommandSample(step=0, accelerator_pedal=0.6, brake_pedal=0.0, pedal_compression=0.6)
        hst = HstCommandSample(step=0, motor_displacement_fraction=1.0, pump_displacement_fraction=0.6,
                               reference_emotor_speed=math.nan)
        for _ in range(50):
            a, b = fmu.step(drive, hst, 0.0), ref.step(drive, hst, 0.0)
        assert (a.time, a.vehicle_speed) == (b.time, b.vehicle_speed) and a.time == pytest.approx(1.0)
    finally:
        fmu.close()


# ---------------------------------------------------------------- a foreign FMU through a map
def rewrite_description(src: Path, dst: Path, edit) -> Path:
    """A copy of the FMU `src` whose modelDescription.xml is `edit(text)`."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def test_map_names_the_contracts_variables(fmus, loops, tmp_path):
    """An FMU whose variables have other names runs through a map; a field mapped to null is NaN."""
    from hhbus_plant.fmu.fmu_plant import FmuPlant
    renamed = rewrite_description(fmus["quasi_static"], tmp_path / "renamed.fmu",
                                  lambda t: t.replace('"driver.accelerator_pedal"', '"Driver.accel"')
                                             .replace('"state.vehicle_speed"', '"Vehicle.v"'))
    fmu_map = tmp_path / "map.yaml"
    fmu_map.write_text("variables:\n  driver.accelerator_pedal: Driver.accel\n  state.vehicle_speed: Vehicle.v\n"
                       "  state.sensed_pressure: null\nparameters:\n  vehicle.mass: 5600.0\n")
    loop = loops["quasi_static"]
    plant = FmuPlant(renamed, DT, fmu_map)
    try:
        states = [plant.initial_state()]
        for d, h, r in zip(loop.driver_commands[:200], loop.hst_commands, loop.references):
            states.append(plant.step(d, h, r.road_grade))
    finally:
        plant.close()
    assert [s.vehicle_speed for s in states] == [s.vehicle_speed for s in loop.states[:201]]
    assert all(math.isnan(s.sensed_pressure) for s in states)


# ---------------------------------------------------------------- bad FMUs, before any step
BAD = {
    "not FMI 2.0": (lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="3.0"'), "FMI 3.0, not FMI 2.0"),
    "model exchange only": (lambda t: re.sub(r"<CoSimulation\b", "<ModelExchange", t),
                            "model exchange only; the plant needs an FMI 2.0 co-simulation FMU"),
    "missing variable": (lambda t: t.replace('"state.pressure"', '"state.pressure_pa"'),
                         "no variable 'state.pressure'"),
    "wrong causality": (lambda t: re.sub(r'(name="hst\.valve_mode"[^>]*?)causality="input"', r'\1causality="local"', t),
                        "variable 'hst.valve_mode' has causality 'local', the contract's hst.valve_mode needs 'input'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_fmu_is_refused_naming_what_is_wrong(fmus, tmp_path, case):
    from hhbus_plant.fmu.fmu_plant import FmuError, check_fmu
    edit, expected = BAD[case]
    src = fmus["quasi_static"]
    with zipfile.ZipFile(src) as z:
        assert edit(z.read("modelDescription.xml").decode()) != z.read("modelDescription.xml").decode(), case
    bad = rewrite_description(src, tmp_path / "bad.fmu", edit)
    with pytest.raises(FmuError, match=re.escape(expected)):
        check_fmu(bad)


def test_not_a_zip_and_bad_map_are_refused(fmus, tmp_path):
    from hhbus_plant.fmu.fmu_plant import FmuError, check_fmu, load_fmu_map
    text = tmp_path / "plant.fmu"
    text.write_text("not an archive")
    with pytest.raises(FmuError, match="not a zip archive"):
        check_fmu(text)
    empty = tmp_path / "empty.fmu"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("binaries/readme.txt", "")
    with pytest.raises(FmuError, match="no modelDescription.xml"):
        check_fmu(empty)
    bad_map = tmp_path / "map.yaml"
    bad_map.write_text("variables:\n  state.speed: v\n")
    with pytest.raises(FmuError, match=r"variables.state.speed: not a contract variable"):
        load_fmu_map(bad_map)
    bad_map.write_text("variables:\n  state.vehicle_speed: Vehicle.v\n")
    with pytest.raises(FmuError, match=r"no variable 'Vehicle.v' \(the map's name for state.vehicle_speed\)"):
        check_fmu(fmus["quasi_static"], load_fmu_map(bad_map))


def test_an_fmu_without_a_step_parameter_must_have_the_runs_step(fmus, tmp_path):
    """With `step_size: null` the FMU's DefaultExperiment step must be the run's dt, else refused."""
    from hhbus_plant.fmu.fmu_plant import FmuError, FmuPlant
    fmu_map = tmp_path / "map.yaml"
    fmu_map.write_text("step_size: null\n")
    with pytest.raises(FmuError, match=r"its step is 0.01 s, the run's 0.02 s \(and it has no step_size parameter\)"):
        FmuPlant(fmus["quasi_static"], 0.02, fmu_map)
    plant = FmuPlant(fmus["quasi_static"], DT, fmu_map)  # the FMU's own step: runs
    plant.close()


def test_run_refuses_a_bad_fmu_before_any_node_starts(fmus, tmp_path):
    """`./hhbus run --plant fmu:...` with a bad FMU: one error line, exit 2, no run directory."""
    bad = rewrite_description(fmus["quasi_static"], tmp_path / "bad.fmu", BAD["missing variable"][0])
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--plant", f"fmu:{bad}",
                           "--out", str(out), "--duration", "1"], capture_output=True, text=True, timeout=120,
                          env=graph_env(unique_domain_id()), cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"hhbus: error: FMU {bad}: no variable 'state.pressure'"
    assert not out.exists()


def test_cli_exports_and_checks(tmp_path, capsys):
    """`./hhbus fmu export` and `./hhbus fmu check` (the command module with its own parser; the CLI's
    error line is the run test's above): a 50 Hz export, fmpy's validation, a bad file refused."""
    import argparse

    from fmpy import read_model_description

    from hhbus_bringup.commands import fmu as command
    from hhbus_common.errors import HhbusError
    from hhbus_plant.fmu.fmu_plant import FmuError
    parser = argparse.ArgumentParser()
    command.add_parser(parser.add_subparsers())

    def cli(*argv):
        return command.run(parser.parse_args(["fmu", *argv]))

    out = tmp_path / "qs50.fmu"
    assert cli("export", "--plant-model", "quasi_static", "--out", str(out), "--rate", "50") == 0
    assert cli("check", str(out)) == 0
    assert "69 of 69 state outputs mapped; fmpy validation passed" in capsys.readouterr().out
    md = read_model_description(str(out))
    assert md.defaultExperiment.stepSize == 0.02
    assert float(next(v for v in md.modelVariables if v.name == "step_size").start) == 0.02
    not_fmu = tmp_path / "x.fmu"
    not_fmu.write_text("text")
    with pytest.raises(FmuError, match="not a zip archive"):
        cli("check", str(not_fmu))
    with pytest.raises(HhbusError, match="does not end in .fmu"):
        cli("export", "--out", str(tmp_path / "plant.zip"))
    assert not (tmp_path / "plant.zip").exists()
