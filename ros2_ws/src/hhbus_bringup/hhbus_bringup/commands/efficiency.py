"""``hhbus efficiency``: the units' and the e-motor's efficiency maps as PNG, with the calibration figures.

Writes efficiency_pump.png, efficiency_motor.png (total efficiency over pressure x displacement
at half and full speed; the thesis' efficiency_HP.m / efficiency_HM.m) and efficiency_emotor.png
(EM_eff.m), and prints the peak efficiencies against the calibration targets of DESIGN section 3.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "efficiency"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="efficiency maps of pump, motor and e-motor (PNG)",
                              description=__doc__.split("\n\n")[1])
    add_maps_argument(p)
    p.add_argument("--out", type=Path, default=Path("docs/figures"), help="output directory (default docs/figures)")
    return p


def run(args: argparse.Namespace) -> int:
    # deferred (./hhbus --help): matplotlib, numpy
    from hhbus_analysis.efficiency_plots import calibration_figures, plot_efficiency_maps
    from hhbus_plant.params import load_parameters

    params = load_parameters(data_directory(args))
    figures = calibration_figures(params)
    targets = {"pump_peak_efficiency": (0.88, 0.92), "motor_peak_efficiency": (0.88, 0.92),
               "emotor_peak_efficiency": (0.95, 0.96)}
    status = 0
    for name, value in figures.items():
        low, high = targets[name]
        ok = low <= value <= high
        status |= 0 if ok else 1
        print(f"{name:<24} {100 * value:6.2f} %   target {100 * low:.0f}-{100 * high:.0f} %   {'ok' if ok else 'OFF TARGET'}")
    for path in plot_efficiency_maps(params, args.out):
        print(f"wrote {path}")
    return status
