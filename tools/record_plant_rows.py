"""Record the quasi-static, electric and power-split plants' rows as a regression fixture (issue 26).

    tools/env.sh python tools/record_plant_rows.py --commit REV   # writes tests/data/plant_rows_v1.npz

With `--commit REV` the script exports REV's ros2_ws/src and maps/ (git archive) to a temporary
directory and runs itself there (each package ahead on PYTHONPATH, HHBUS_MAPS_DIR its maps/): the
rows of that commit's plants whatever the working tree holds. Without it, the working tree's.

For each CASE (a variant, the plant it runs on, a cycle) it runs the in-process closed loop
(`compare.run_variant`, keep_run) on the cycle's first SECONDS at 100 Hz, keeps every step's
commands in step_kernel.COMMAND_NAMES order (accelerator, brake, x_m_cmd, x_p_cmd, valve_mode,
enabled, road_grade; float64), puts a few bad commands into them (NaN, out of range, an unknown
valve mode: BAD_COMMANDS, so the checks and the held values are recorded too), replays those commands
open loop into a fresh plant of the same class and stores every step's row (ROW_NAMES, float64; ints
and bools as floats) and the final `energy_balance()`. tests/test_plant_rows.py replays the same
commands into today's plants and requires the same rows (1e-12 relative, NaN where NaN).

The file says the commit it was made from (`commit`; `dirty`: uncommitted changes of the plant
package, maps/ or signals.py, which the rows depend on; the closed loop only chose the commands):
recorded on the Python classes before their steps were compiled (issue 26 part 1b).
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FIXTURE = ROOT / "tests" / "data" / "plant_rows_v1.npz"
SECONDS = 30.0
DT = 0.01
ROW_EVERY = 10  # the rows kept: every ROW_EVERY-th step, each step of KEPT_STEPS and the last
KEPT_STEPS = range(690, 720)
# the closed-loop cases: (case name, variant, plant model of an HST variant, coast policy, cycle)
LOOP_CASES = (
    ("qs_fuzzy_sort1", "fuzzy", "quasi_static", None, "sort1"),
    ("qs_fuzzy_bogota", "fuzzy", "quasi_static", None, "bogota_urban"),
    ("qs_fixed_sort1", "fixed", "quasi_static", None, "sort1"),
    ("qs_regen_sort1", "fuzzy+regen", "quasi_static", None, "sort1"),
    ("qs_regen_bogota", "fuzzy+regen", "quasi_static", None, "bogota_urban"),
    ("qs_freewheel_sort1", "fuzzy", "quasi_static", "freewheel", "sort1"),
    ("electric_sort1", "electric", None, None, "sort1"),
    ("electric_bogota", "electric", None, None, "bogota_urban"),
    ("power_split_sort1", "power_split", None, None, "sort1"),
    ("power_split_bogota", "power_split", None, None, "bogota_urban"),
    ("power_split_regen_sort1", "power_split+regen", None, None, "sort1"),
)
# the open-loop cases that reach the limits: (case name, transmission, commands, initial speed m/s)
STRESS_CASES = tuple((f"{t}_{kind}", t, kind, v0) for t in ("hst", "electric", "power_split")
                     for kind, v0 in (("stress", 0.0), ("overspeed", 22.0))) + (
    # the pedal's scale doubled (KernelPlant.pedal_scale; before it, a subclass doubling
    # max_tractive_torque): the motor's rated torque binds, unit B's in the split
    ("hst_overdriven", "hst", "overdriven", 0.0), ("power_split_overdriven", "power_split", "overdriven", 0.0))
OVERDRIVEN_SCALE = 2.0
CASES = tuple(c[0] for c in LOOP_CASES + STRESS_CASES)
# (step, command column, value): bad commands put into every case
BAD_COMMANDS = ((700, 0, math.nan), (701, 1, 1.5), (702, 2, math.inf), (703, 3, -0.2), (704, 4, 7.0),
                (705, 6, 0.5), (706, 0, -0.1), (707, 6, math.nan))


def stress_commands(kind: str) -> np.ndarray:
    """Open-loop commands (COMMAND_NAMES columns) that take a plant to its limits: `stress` a full-pedal
    launch at a pump displacement ramped up (the e-motor's torque, the pressure), at a small pump
    displacement (pump and e-motor speed), braking in REGENERATION, driving in DISCHARGE, the
    inverter off and on again, braking to a stop; `overspeed` full pedal above top speed, then braking;
    `overdriven` full pedal at full displacements from rest (at OVERDRIVEN_SCALE), then braking."""
    if kind in ("overspeed", "overdriven"):
        rows = [(1.0, 0.0, 1.0, 1.0, 0, 1.0, 0.0)] * 300 + [(0.0, 1.0, 1.0, 1.0, 0, 1.0, 0.0)] * 200
        return np.array(rows, dtype=float)
    rows = []
    for k in range(4000):
        if k < 1500:
            rows.append((1.0, 0.0, 1.0, 0.1 + 0.9 * k / 1500, 0, 1.0, 0.0))
        elif k < 2000:
            rows.append((1.0, 0.0, 1.0, 0.15, 0, 1.0, 0.02))
        elif k < 2500:
            rows.append((0.0, 0.6, 1.0, 1.0, 1, 1.0, 0.0))
        elif k < 3000:
            rows.append((0.6, 0.0, 0.8, 1.0, 2, 1.0, -0.01))
        elif k < 3300:
            rows.append((0.0, 0.0, 0.3, 1.0, 0, 0.0, 0.0))
        elif k < 3600:
            rows.append((0.8, 0.0, 0.7, 0.9, 0, 1.0, 0.0))
        else:
            rows.append((0.0, 1.0, 1.0, 1.0, 0, 1.0, 0.0))
    return np.array(rows, dtype=float)


def case_plant(case: str, params, dt: float = DT):
    """A fresh plant of the case's class (the parameters of maps/ at the case's plant model; the
    stress cases' HST plant is the quasi-static one) at the case's initial speed."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.variants import variant
    from hhbus_plant.electric_drive import ElectricDrivePlant
    from hhbus_plant.plant import Plant
    from hhbus_plant.power_split_plant import PowerSplitPlant

    loop = {c[0]: c for c in LOOP_CASES}
    if case in loop:
        transmission, initial_speed = variant(loop[case][1]).transmission, 0.0
    else:
        _, transmission, _, initial_speed = next(c for c in STRESS_CASES if c[0] == case)
    params = with_plant_model(params, "quasi_static")
    cls = {"hst": Plant, "electric": ElectricDrivePlant, "power_split": PowerSplitPlant}[transmission]
    if not case.endswith("_overdriven"):
        return cls(params, dt, initial_speed=initial_speed)
    if hasattr(cls, "pedal_scale"):
        plant = cls(params, dt, initial_speed=initial_speed)
        plant.pedal_scale = OVERDRIVEN_SCALE
        return plant

    class Overdriven(cls):   # the classes before pedal_scale: their step called this method
        def max_tractive_torque(self, speed):
            return OVERDRIVEN_SCALE * super().max_tractive_torque(speed)
    return Overdriven(params, dt, initial_speed=initial_speed)


def kept_steps(count: int) -> np.ndarray:
    """The row indices kept of `count` + 1 rows (row 0 the initial state, row k after step k)."""
    keep = {k for k in range(0, count + 1, ROW_EVERY)} | {k for k in KEPT_STEPS if k <= count} | {count}
    return np.array(sorted(keep))


def row_of(state) -> np.ndarray:
    """A PlantStateSample as a float64 row in ROW_NAMES order."""
    from hhbus_plant.components.step_kernel import ROW_NAMES

    return np.array([float(getattr(state, name)) for name in ROW_NAMES])


def replay_rows(plant, commands: np.ndarray) -> np.ndarray:
    """The commands stepped one by one through `plant.step` (the samples the loop gets), as rows:
    row 0 the initial state, row k the state after step k."""
    from hhbus_common.signals import DriverCommandSample, HstCommandSample

    rows = np.empty((len(commands) + 1, len(row_of(plant.initial_state()))))
    rows[0] = row_of(plant.initial_state())
    for k, (acc, brk, x_m, x_p, mode, enabled, grade) in enumerate(commands.tolist()):
        state = plant.step(DriverCommandSample(k, acc, brk, acc - brk),
                           HstCommandSample(k, x_m, x_p, math.nan, int(mode), bool(enabled)), grade)
        rows[k + 1] = row_of(state)
    return rows


def case_commands(case: str) -> np.ndarray:
    """The case's commands (COMMAND_NAMES columns) with BAD_COMMANDS put in: a closed-loop case's
    from the in-process loop, a stress case's from `stress_commands`."""
    from hhbus_analysis.compare import run_variant

    loop = {c[0]: c for c in LOOP_CASES}
    if case in loop:
        _, variant, plant_model, coast_policy, cycle = loop[case]
        run = run_variant(variant, cycle, DT, plant_model=plant_model, coast_policy=coast_policy,
                          duration_s=SECONDS, keep_run=True).run
        commands = np.array([[d.accelerator_pedal, d.brake_pedal, h.motor_displacement_fraction,
                              h.pump_displacement_fraction, h.valve_mode, 1.0 if h.emotor_enabled else 0.0,
                              r.road_grade] for d, h, r in zip(run.driver_commands, run.hst_commands, run.references)])
    else:
        commands = stress_commands(next(c for c in STRESS_CASES if c[0] == case)[2])
    for step, column, value in BAD_COMMANDS:
        if step < len(commands):
            commands[step, column] = value
    return commands.astype(np.float32)  # stored so (a small file); replayed as these values exactly


def exported_run(revision: str) -> int:
    """This script run on `revision`'s sources exported to a temporary directory (module docstring)."""
    import os
    import tempfile

    commit = subprocess.run(["git", "rev-parse", "--verify", revision + "^{commit}"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="hhbus_rows_") as tmp:
        archive = subprocess.run(["git", "archive", commit, "ros2_ws/src", "maps"], cwd=ROOT, capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        src = Path(tmp) / "ros2_ws" / "src"
        packages = [str(d) for d in sorted(src.iterdir()) if (d / d.name / "__init__.py").is_file()]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(packages + [os.environ.get("PYTHONPATH", "")]),
                   HHBUS_MAPS_DIR=str(Path(tmp) / "maps"), HHBUS_ROWS_COMMIT=commit)
        return subprocess.run([sys.executable, __file__], env=env).returncode


def main() -> int:
    import os

    if sys.argv[1:2] == ["--commit"] and len(sys.argv) == 3:
        return exported_run(sys.argv[2])
    import hhbus_plant
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    commit = os.environ.get("HHBUS_ROWS_COMMIT")
    if commit:  # an exported tree: the commit's sources exactly
        dirty = ""
    else:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "ros2_ws/src/hhbus_plant", "maps",
                                "ros2_ws/src/hhbus_common/hhbus_common/signals.py"], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
    print(f"hhbus_plant from {Path(hhbus_plant.__file__).parent}", file=sys.stderr)
    out = {"commit": np.array(commit), "dirty": np.array(dirty), "dt": np.array(DT), "cases": np.array(CASES)}
    for case in CASES:
        commands = case_commands(case)
        plant = case_plant(case, params)
        keep = kept_steps(len(commands))
        out[f"{case}/commands"] = commands
        out[f"{case}/row_index"] = keep
        out[f"{case}/rows"] = replay_rows(plant, commands.astype(float))[keep]
        balance = plant.energy_balance()
        out[f"{case}/balance_names"] = np.array(sorted(balance))
        out[f"{case}/balance"] = np.array([balance[k] for k in sorted(balance)])
        print(f"{case}: {len(commands)} steps, {type(plant).__name__}", file=sys.stderr)
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    tmp = FIXTURE.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **out)
    tmp.replace(FIXTURE)
    print(f"{FIXTURE.relative_to(ROOT)}: commit {commit}{' (dirty: ' + dirty + ')' if dirty else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
