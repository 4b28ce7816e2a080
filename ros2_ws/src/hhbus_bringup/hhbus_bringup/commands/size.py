"""``hhbus size``: component sizing against a driving cycle (thesis section 6, figs 6.3-6.6).

Prints the requirement envelope of the cycle against each component's limits as a pass/fail
table and writes the figures as PNG; ``--json PATH`` also writes the cycle's energy at the
wheels (positive, negative and its parts) and the peak tractive force, torque and power.
Exit status 0 when every component passes, 1 when one does not.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_common.errors import ArgumentError

NAME = "size"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="component sizing against a driving cycle",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--cycle", default="bogota_urban", help="built-in cycle name or CSV path (default bogota_urban)")
    p.add_argument("--dt", type=float, default=0.1, help="solver step, s (default 0.1)")
    p.add_argument("--pump-fractions", default="1.0,0.9",
                   help="pump displacement fractions to check, comma separated (default 1.0,0.9)")
    p.add_argument("--air-density", type=float, default=None,
                   help="override the site's air density, kg/m^3 (e.g. 1.2 at sea level)")
    add_maps_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/size"), help="directory for the PNG figures")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the report as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    # deferred (./hhbus --help imports every command module): numpy, numba, PyYAML, matplotlib
    from hhbus_driver.cycles import load_cycle
    from hhbus_common.files import atomic_write
    from hhbus_plant.params import load_parameters
    from hhbus_analysis.sizing import plot_sizing, size_components

    params = load_parameters(data_directory(args))
    if args.air_density is not None:
        if not 0.5 <= args.air_density <= 1.4:
            raise ArgumentError(f"--air-density {args.air_density:g} kg/m^3 is outside [0.5, 1.4]")
        params = params.with_vehicle(air_density=args.air_density)
    try:
        fractions = tuple(float(x) for x in args.pump_fractions.split(","))
    except ValueError:
        raise ArgumentError(f"--pump-fractions {args.pump_fractions!r}: expected numbers separated by commas") from None
    low = params.pump.min_displacement_fraction
    if not fractions or any(not low <= x <= 1.0 for x in fractions):
        raise ArgumentError(f"--pump-fractions {args.pump_fractions!r}: each must be in [{low:g}, 1]")
    cycle = load_cycle(args.cycle, dt=args.dt)
    report = size_components(cycle, params, fractions)

    print(f"Sizing against cycle '{cycle.name}' ({cycle.duration:.0f} s, {cycle.distance / 1e3:.2f} km), "
          f"air density {params.vehicle.air_density:g} kg/m^3")
    print(f"{'component':<10} {'quantity':<18} {'case':<16} {'required':>10} {'limit':>10}  result")
    for r in report.requirements:
        print(f"{r.component:<10} {r.quantity:<18} {r.case:<16} {r.required:>10.1f} {r.limit:>10.1f}  "
              f"{'pass' if r.passed else 'FAIL'}")
    e = report.energy
    print(f"wheel energy: +{e['positive']:.3f} kWh, {e['negative']:.3f} kWh; net {e['net']:.3f} = rolling "
          f"{e['rolling']:.3f} + aero {e['aerodynamic']:.3f} + grade {e['grade']:.3f} + inertia {e['inertia']:.3f}")
    pk = report.peaks
    print(f"peaks: tractive force {pk['tractive_force_n']:.0f} N, torque {pk['tractive_torque_nm']:.0f} N m, "
          f"power {pk['tractive_power_kw']:.1f} kW")
    print(f"lowest constant pump displacement with Dm = 1 within the pump speed limit: "
          f"{pk['lowest_pump_fraction_at_full_motor_displacement']:.3f}")
    for path in plot_sizing(report, params, args.out):
        print(f"wrote {path}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(args.json, json.dumps(report.as_dict(), indent=2))
        print(f"wrote {args.json}")
    print("all components pass" if report.passed else "FAILS: " + ", ".join(r.name for r in report.requirements if not r.passed))
    return 0 if report.passed else 1
