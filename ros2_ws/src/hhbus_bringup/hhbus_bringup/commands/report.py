"""``hhbus report BAG``: every figure of a recorded run from its bag alone (figs 8.1-8.10).

BAG is a rosbag2 directory (or a run directory holding bag/), from `hhbus run` or from a
recording of `hhbus replay`. Writes the PNG figures, report_series.npz (the plotted arrays)
and report_summary.json (the run metrics recomputed from the bag) into --out (default BAG/../report).
"""
from __future__ import annotations

import argparse
from pathlib import Path

NAME = "report"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="summary and plots of a recorded run",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("bag", type=Path, help="rosbag2 directory or run directory")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: report/ beside the bag)")
    return p


def _run_maps_dir(bag: Path) -> str:
    """The data directory of the run the bag belongs to (its summary.json's config.maps_dir; "" the
    default when there is none): where its relief setting comes from."""
    import json
    try:
        return str(json.loads((bag.parent / "summary.json").read_text())["config"].get("maps_dir") or "")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return ""


def run(args: argparse.Namespace) -> int:
    from hhbus_bringup.bag import bag_dir
    from hhbus_bringup.report import write_report
    from hhbus_bringup.run_summary import relief_pressure_of

    bag = bag_dir(args.bag)
    out = args.out or bag.parent / "report"
    relief = relief_pressure_of(_run_maps_dir(bag))
    result = write_report(bag, out, title=bag.parent.name if bag.name == "bag" else bag.name, relief_pressure=relief)
    s = result["summary"]
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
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
          f"relief valve {fmt(s.get('relief_energy_j'), '.0f')} J")
    for path in result["figures"]:
        print(f"wrote {path}")
    return 0
