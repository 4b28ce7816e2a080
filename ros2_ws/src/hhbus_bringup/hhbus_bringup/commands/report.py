"""``hhbus report BAG [BAG ...]``: every figure of a recorded run from its bag alone (figs 8.1-8.10).

BAG is a rosbag2 directory (or a run directory holding bag/), from `hhbus run` or from a
recording of `hhbus replay`. Writes the figures (--format png, svg or pdf), among them the
operating points over the pump, motor and e-motor efficiency maps (report_operating_points) and
the energy and loss breakdown per component (report_energy), report_series.npz (the plotted arrays)
and report_summary.json (the run metrics recomputed from the bag) into --out (default BAG/../report).
With several BAGs: each run's report beside its bag as above, and the runs overlaid
(report_overlay: speed, e-motor speed, Dm, power, pressure, energy; report_energy of every run) into
--out (default runs/report-overlay). Each bag is read in one pass in bounded memory, whatever the
run's length (a bag with steps recorded twice or out of order is read whole).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from hhbus_common.figures import FORMATS  # no matplotlib: figures imports pyplot where it draws

NAME = "report"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="summary and plots of a recorded run",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("bag", type=Path, nargs="+", help="rosbag2 directory or run directory (several: overlaid)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: report/ beside the bag; several bags: runs/report-overlay)")
    p.add_argument("--format", default="png", choices=FORMATS, help="the figures' file format (default png)")
    return p


def _run_maps_dir(bag: Path) -> str:
    """The data directory of the run the bag belongs to (its summary.json's config.maps_dir; "" the
    default when there is none): where its relief setting comes from."""
    import json
    try:
        return str(json.loads((bag.parent / "summary.json").read_text())["config"].get("maps_dir") or "")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return ""


def _label(bag: Path) -> str:
    return bag.parent.name if bag.name == "bag" else bag.name


def _run_figures(states, bag: Path, writer, energy=None) -> None:
    """The run's operating points on the efficiency maps and its energy breakdown (issue 27);
    `states`: the run's state series or its streamed run_plots.OperatingPoints, `energy` its
    energy breakdown when streamed."""
    # deferred (./hhbus --help imports every command module): numpy, matplotlib, the plant's models
    from hhbus_analysis.run_plots import plot_energy_breakdown, plot_operating_points
    from hhbus_common.data_directory import DataDirectory
    from hhbus_plant.params import load_parameters

    params = load_parameters(DataDirectory.resolve(_run_maps_dir(bag) or None))
    writer.save(plot_operating_points(states, params, label=_label(bag)), "report_operating_points.png")
    writer.save(plot_energy_breakdown({_label(bag): energy if energy is not None else states}), "report_energy.png")


def _overlay(bags: list, runs_of: list, out: Path, fmt: str) -> list:
    """report_overlay and report_energy of several runs into `out`; `runs_of`: per bag, (overlay
    series, energy breakdown or the state series)."""
    # deferred (./hhbus --help): numpy, matplotlib, the plant's models
    from hhbus_analysis.run_plots import plot_energy_breakdown, plot_overlay
    from hhbus_common.figures import FigureWriter

    runs, energies = {}, {}
    for bag, (series, energy) in zip(bags, runs_of):
        label = _label(bag)
        while label in runs:
            label += "'"
        runs[label], energies[label] = series, energy
    writer = FigureWriter(out, fmt=fmt)
    writer.save(plot_overlay(runs), "report_overlay.png")
    writer.save(plot_energy_breakdown(energies), "report_energy.png")
    return writer.paths


def run(args: argparse.Namespace) -> int:
    """Each bag in one pass in bounded memory (hhbus_bringup.report_stream, issue 30); a bag that
    cannot be streamed (steps twice or out of order) is read whole."""
    from hhbus_bringup.bag import bag_dir  # deferred (./hhbus --help): rosbags, mcap, numpy

    bags = [bag_dir(b) for b in args.bag]  # every bag checked before anything is drawn
    runs_of = []
    for bag in bags:
        runs_of.append(_report_one(bag, args.out if len(bags) == 1 else None, args.format, overlay=len(bags) > 1))
    if len(bags) > 1:
        for path in _overlay(bags, runs_of, args.out or Path("runs") / "report-overlay", args.format):
            print(f"wrote {path}")
    return 0


def _report_one(bag: Path, out: Path | None, fmt: str, overlay: bool = False):
    """The report of one bag; returns what the overlay needs of it (its series, its energy)."""
    # deferred (./hhbus --help): rosbags, mcap, numpy, the analysis and the plant's models
    from hhbus_bringup.report import load_bag_series, streamed_digest, write_report
    from hhbus_bringup.run_summary import relief_pressure_of
    from hhbus_common.figures import FigureWriter

    out = out or bag.parent / "report"
    relief = relief_pressure_of(_run_maps_dir(bag))
    digest = streamed_digest(bag, out, summary={"relief_pressure": relief}, overlay=overlay)
    data = None if digest is not None else load_bag_series(bag)
    result = write_report(bag, out, title=_label(bag), data=data, relief_pressure=relief, fmt=fmt, digest=digest)
    writer = FigureWriter(out, fmt=fmt)
    if digest is not None:
        _run_figures(digest.points, bag, writer, energy=digest.energy)
        over = {"time": None, **digest.overlay}
        kept = (over, digest.energy)
    else:
        _run_figures(data["state"], bag, writer)
        kept = (data["state"], data["state"])
    result["figures"] = list(result["figures"]) + writer.paths
    s = result["summary"]
    fmt = lambda v, f: "-" if v is None or v != v else format(v, f)  # noqa: E731 (None, NaN: "-")
    print(f"{bag}: {fmt(s['duration_s'], '.1f')} s, {fmt(s['distance_km'], '.3f')} km, "
          f"{fmt(s['energy_electric_kwh'], '.4f')} kWh ({fmt(s['kwh_per_km'], '.3f')} kWh/km), "
          f"speed error {fmt(s['speed_error_pct'], '.2f')} %, e-motor speed error {fmt(s['em_speed_error_pct'], '.2f')} %, "
          f"max pressure {fmt(s['max_pressure_bar'], '.0f')} bar, {s['limit_violations']} limit steps")
    print(f"control quality: in {fmt(s.get('cruise_s'), '.0f')} s of steady cruise e-motor speed ripple "
          f"{fmt(s.get('em_speed_ripple_pct'), '.2f')} %, power ripple {fmt(s.get('power_ripple_pct'), '.2f')} %, "
          f"pressure ripple {fmt(s.get('pressure_ripple_pct'), '.2f')} %; e-motor speed tracking error "
          f"{fmt(s.get('em_speed_tracking_error_pct'), '.2f')} %; {s.get('launches', 0)} launches, "
          f"at worst {fmt(s.get('launch_accelerator_reversals_max'), '.0f')} accelerator reversals and "
          f"{fmt(s.get('launch_pressure_p2p_bar_max'), '.0f')} bar peak-to-peak; {s.get('pedal_flips', 0)} pedal flips; "
          f"{s.get('valve_mode_changes', 0)} valve-mode changes, at worst "
          f"{fmt(s.get('mode_change_jerk_max_m_s3'), '.0f')} m/s^3 of jerk after one; "
          f"relief valve {fmt(s.get('relief_energy_j'), '.0f')} J")
    for path in result["figures"]:
        print(f"wrote {path}")
    return kept
