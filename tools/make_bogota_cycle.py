#!/usr/bin/env python3
"""Generate ros2_ws/src/hhbus_driver/hhbus_driver/data/bogota_urban.csv (deterministic, no randomness).

The thesis' Transmilenio urban cycle (fig 6.2) is not available, so hhbus ships a
Bogota-like SITP zonal (feeder, mixed-traffic) bus cycle of its own, built from a route
table: stop-to-stop legs with their spacing, cruise speeds (with traffic slow-downs and one
red light), dwell times and the acceleration/deceleration used, and a road-grade profile
along the route. Every ramp is a jerk-limited S-curve (`hhbus_driver.cycles.SpeedProfile`),
sampled at 0.1 s.

Where the numbers come from (typical SITP zonal service figures):
- average commercial speed of SITP zonal buses in mixed traffic ~15-20 km/h (TransMilenio
  S.A. / Secretaria Distrital de Movilidad reports quote ~15-20 km/h for zonal services);
- stops every ~300-500 m (2-3 stops/km) on feeder/zonal routes; dwell 10-25 s;
- cruise 20-45 km/h in mixed traffic, short 50-60 km/h stretches on arterials
  (the urban speed limit in Bogota is 50 km/h, 60 km/h on some arterials);
- city-bus launch accelerations up to ~1.0-1.2 m/s^2 and service decelerations
  ~1.0-1.5 m/s^2 (passenger comfort; SORT cycles use ~1.0-1.1 m/s^2), jerk <= 1 m/s^3;
- Bogota streets have short grades; here +3 % / -2.5 % / +2 % / -3.5 % stretches, modest on purpose.

Run:  .venv/bin/python tools/make_bogota_cycle.py [--check]
(--check regenerates in memory and fails if the committed CSV differs.)
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / "hhbus_driver"))
sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / "hhbus_plant"))

from hhbus_driver.cycles import KMH, DATA_DIR, DrivingCycle, SpeedProfile, write_cycle_csv  # noqa: E402

DT = 0.1  # s
JERK = 0.9  # m/s^3
LEAD_IDLE_S = 10.0  # s at the first stop before departure
TAIL_IDLE_S = 15.0  # s at the terminal stop


@dataclass(frozen=True)
class Leg:
    """One stop-to-stop leg: spacing (m), cruise phases (km/h, m of ramp+cruise; None = rest), dwell at its end."""

    spacing_m: float
    phases: tuple[tuple[float, float | None], ...]
    dwell_s: float
    accel: float = 1.1  # m/s^2
    decel: float = 1.2  # m/s^2
    note: str = ""


# The route: 11 legs, 4.41 km. One red light (leg 6: its 30 s "dwell" is a traffic signal).
ROUTE = (
    Leg(380, ((32, None),), 18, note="residential street"),
    Leg(450, ((40, 200), (12, 120), (35, None)), 22, note="crawl behind traffic"),
    Leg(320, ((30, None),), 18, accel=1.0, decel=1.1, note="narrow street"),
    Leg(500, ((42, None),), 25, accel=1.0, decel=1.2, note="uphill 3 %"),
    Leg(480, ((55, None),), 24, accel=1.0, decel=1.3, note="arterial stretch"),
    Leg(260, ((30, None),), 30, decel=1.4, note="red light (traffic signal, not a bus stop)"),
    Leg(350, ((25, 80), (12, 100), (35, None)), 12, note="congested then free"),
    Leg(420, ((40, None),), 25, decel=1.3, note="downhill -2.5 %, busy stop"),
    Leg(520, ((58, None),), 22, accel=0.9, decel=1.3, note="arterial stretch (Av. Boyaca-like)"),
    Leg(400, ((45, 150), (12, 100), (35, None)), 18, note="uphill 2 %, crawl"),
    Leg(330, ((30, None),), 0, decel=1.2, note="downhill -3.5 %, terminal"),
)

# Road grade along the route: (start m, end m, grade %), 25 m linear transitions.
# Legs start at 0, 380, 830, 1150, 1650, 2130, 2390, 2740, 3160, 3680, 4080 m (end 4410 m).
GRADES = (
    (1250.0, 1600.0, 3.0),  # leg 4
    (2780.0, 3120.0, -2.5),  # leg 8
    (3720.0, 4000.0, 2.0),  # leg 10
    (4120.0, 4380.0, -3.5),  # leg 11
)
TRANSITION_M = 25.0


def build_profile() -> tuple[SpeedProfile, list[float]]:
    """Speed profile of the whole route and the distance at which each stop is reached."""
    profile = SpeedProfile().hold(LEAD_IDLE_S)
    stops = []
    for leg in ROUTE:
        start = profile.x
        phases = list(leg.phases)
        for index, (kmh, length) in enumerate(phases):
            v = kmh * KMH
            a = leg.accel if v > profile.v else leg.decel
            before = profile.x
            ramp = SpeedProfile.ramp_distance(profile.v, v, a, JERK)
            if length is None:
                if index != len(phases) - 1:
                    raise ValueError("only the last phase may fill the rest of the leg")
                brake = SpeedProfile.ramp_distance(v, 0.0, leg.decel, JERK)
                length = leg.spacing_m - (before - start) - brake
            if length < ramp - 1e-9:
                raise ValueError(f"leg {leg}: phase {kmh} km/h is shorter than its ramp ({ramp:.1f} m)")
            profile.ramp(v, a, JERK).hold_distance(length - ramp)
        profile.ramp(0.0, leg.decel, JERK)
        stops.append(profile.x)
        if abs((profile.x - start) - leg.spacing_m) > 1e-6:
            raise AssertionError(f"leg spacing {profile.x - start:.3f} m != {leg.spacing_m} m")
        profile.hold(leg.dwell_s)
    profile.hold(TAIL_IDLE_S)
    return profile, stops


def grade_at(position: np.ndarray) -> np.ndarray:
    """Grade (fraction) at each position (m) along the route."""
    grade = np.zeros_like(position)
    for start, end, pct in GRADES:
        knots = [start, start + TRANSITION_M, end - TRANSITION_M, end]
        grade += np.interp(position, knots, [0.0, pct, pct, 0.0]) / 100.0
    return grade


def build_cycle() -> DrivingCycle:
    """The bogota_urban cycle at DT, rounded as it is stored (speed 1e-4 km/h, grade 1e-3 %)."""
    profile, _stops = build_profile()
    _time, position, speed = profile.sample(DT)
    speed = np.round(speed / KMH, 4) * KMH
    grade = np.arctan(np.round(grade_at(position) * 100.0, 3) / 100.0)
    return DrivingCycle.from_speed("bogota_urban", "generated by tools/make_bogota_cycle.py", speed, DT, grade)


HEADER = """\
Bogota-like SITP urban (zonal feeder, mixed traffic) bus cycle of hhbus, 0.1 s, jerk-limited ramps.
Generated by tools/make_bogota_cycle.py (deterministic; edit the route table there, not this file).
Not measured data: the thesis' Transmilenio cycle (fig 6.2) is not available.
Figures it follows (typical SITP zonal service): average commercial speed ~15-20 km/h,
~2-3 stops/km (stops every 300-520 m, one red light), dwell 12-25 s, a 30 s red light, cruise 25-45 km/h, 12-20 km/h crawls in traffic, two
55-58 km/h arterial stretches (urban limit 50-60 km/h), launch 0.9-1.1 m/s^2, braking 1.1-1.4 m/s^2,
jerk <= 0.9 m/s^3, grades +3 %, -2.5 %, +2 %, -3.5 % (Bogota streets; modest on purpose).
Stats: {duration:.1f} s, {distance:.3f} km, max {vmax:.1f} km/h, mean {vmean:.1f} km/h, {stops} stops.
Licence: Apache-2.0 (hhbus project)."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=DATA_DIR / "bogota_urban.csv")
    parser.add_argument("--check", action="store_true", help="fail if the committed CSV differs")
    args = parser.parse_args(argv)
    cycle = build_cycle()
    stats = cycle.describe()
    comment = HEADER.format(duration=stats["duration_s"], distance=stats["distance_km"],
                            vmax=stats["max_speed_kmh"], vmean=stats["mean_speed_kmh"], stops=stats["stops"])
    if args.check:
        tmp = args.output.with_name(".check_" + args.output.name)
        try:
            write_cycle_csv(cycle, tmp, comment=comment, speed_unit="kmh", grade_unit="pct", decimals=4)
            same = tmp.read_bytes() == args.output.read_bytes()
        finally:
            tmp.unlink(missing_ok=True)
        print("up to date" if same else f"{args.output} differs from the generator")
        return 0 if same else 1
    write_cycle_csv(cycle, args.output, comment=comment, speed_unit="kmh", grade_unit="pct", decimals=4)
    for key, value in stats.items():
        print(f"{key:24s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
