"""Which branches a test window takes (tests/test_compiled_loop.py's cycles, issue 26's test time).

For every case of test_compiled_loop (each variant and coast policy on the dynamic plant, each on
the kernel plants) the compiled loop runs sort1's and bogota_urban's first 60 s, and this prints
what each window's run does that the other's does not: its "branch signature", the set of the
valve modes commanded and applied, the inverter's on/off, the pedal combinations, each limit flag's
values, the signs of the e-motor and motor torques, the displacements at 0, 1 or between, which
energies rise and which fall, standstill. The test keeps bogota_urban for the cases where it adds
something (and a few representatives). Usage: tools/env.sh python bench/branch_signatures.py [SECONDS]
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hhbus_analysis.compiled_loop import DRIVER_COMMAND_NAMES, HST_COMMAND_NAMES, run_compiled  # noqa: E402
from hhbus_analysis.variants import variant  # noqa: E402
from hhbus_driver.cycles import load_cycle  # noqa: E402
from hhbus_driver.cycles.cycle import DrivingCycle  # noqa: E402
from hhbus_plant.params import load_parameters  # noqa: E402
from test_compiled_loop import BOGOTA_CASES, BOGOTA_QUASI_STATIC_CASES, CASES, QUASI_STATIC_CASES  # noqa: E402

LIMITS = ("limit_pressure_relief", "limit_motor_speed", "limit_pump_speed", "limit_emotor_torque",
          "limit_emotor_power", "limit_emotor_speed", "limit_motor_torque")
RISING = ("limit_violations", "rejected_commands", "energy_friction_brake", "energy_accumulator",
          "energy_idle_coast_loss", "energy_relief", "accumulator_state_of_charge")


def head(name: str, seconds: float) -> DrivingCycle:
    full = load_cycle(name)
    n = int(round(seconds / full.dt)) + 1
    return DrivingCycle.from_speed(f"{name}_{seconds:g}s", f"first {seconds:g} s of {name}", full.speed[:n], full.dt)


def _band(v: np.ndarray) -> set:
    return set(np.where(np.isnan(v), "nan", np.where(v <= 0, "0", np.where(v >= 1, "1", "mid"))).tolist())


def signature(run) -> set:
    """The set of branch markers of one compiled run (see the module docstring)."""
    s = {n: run.states[:, i] for i, n in enumerate(run.state_names)}
    h = {n: run.hst_commands[:, i] for i, n in enumerate(HST_COMMAND_NAMES)}
    d = {n: run.driver_commands[:, i] for i, n in enumerate(DRIVER_COMMAND_NAMES)}
    out = {("valve_mode commanded", float(x)) for x in np.unique(h["valve_mode"])}
    out |= {("valve_mode applied", float(x)) for x in np.unique(s["valve_mode"])}
    out |= {("emotor_enabled", float(x)) for x in np.unique(h["emotor_enabled"])}
    out |= {("reference_emotor_speed nan", bool(x)) for x in np.unique(np.isnan(h["reference_emotor_speed"]))}
    for k in ("motor_displacement_fraction", "pump_displacement_fraction"):
        out |= {(k + " commanded", c) for c in _band(h[k])} | {(k, c) for c in _band(s[k])}
    out |= {("pedals", bool(a > 0), bool(b > 0)) for a, b in zip(d["accelerator_pedal"], d["brake_pedal"])}
    for k in LIMITS:
        out |= {(k, float(x)) for x in np.unique(s[k])}
    for k in RISING:
        dv = np.diff(s[k])
        out |= ({(k, "rises")} if (dv > 0).any() else set()) | ({(k, "falls")} if (dv < 0).any() else set())
    out |= {("at rest", bool(x)) for x in np.unique(s["vehicle_speed"] <= 0)}
    for k in ("emotor_torque", "motor_torque"):
        out |= {(k + " sign", float(x)) for x in np.unique(np.sign(s[k]))}
    return out


def main() -> int:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    params = load_parameters()
    quasi_static = replace(params, plant=replace(params.plant, model="quasi_static"))
    for plant, cases, kept, p in (("dynamic", CASES, BOGOTA_CASES, params),
                                  ("kernel plants", QUASI_STATIC_CASES, BOGOTA_QUASI_STATIC_CASES, quasi_static)):
        for name, coast in cases:
            v = variant(name).with_coast_policy(coast)
            sort1 = signature(run_compiled(head("sort1", seconds), p, 0.01, variant=v))
            bogota = signature(run_compiled(head("bogota_urban", seconds), p, 0.01, variant=v))
            tested = "both" if (name, coast) in kept else "sort1 only"
            print(f"{plant:13s} {name + '-' + (coast or 'own'):22s} ({tested:10s}) markers {len(sort1 | bogota):2d}; "
                  f"bogota_urban only: {sorted(bogota - sort1) or '-'}; sort1 only: {len(sort1 - bogota)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
