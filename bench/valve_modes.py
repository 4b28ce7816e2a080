"""The control transients of fuzzy+regen and pi (the leftovers of issue 26's stroke-back work), before
and after, on the compiled loop (equal to the in-process loop and the lockstep graph bit for bit).

`before` is the selector and the PI as they were, set through the strategy's attributes (read by
hhbus_hst_ctrl.kernels.strategy_constants): a discharge begun at any speed below the launch-assist
speed (`assist_start_speed` = LAUNCH_ASSIST_SPEED), begun again at once after it ended
(`assist_reentry_hold` 0), the PI's torque floor at PRESSURE_MARGIN (`floor_pressure_margin`) and `destroke`'s
re-engagement at a brake pedal of exactly 0 (`reengage_brake_released` 0), a discharge begun at
standstill (`assist_min_speed` -inf), a refused one requested on to the end of its dwell
(`refused_ends_request` False) and valve A opened at once, at the drive loop's Dm, for a DISCHARGE
or a REGENERATION (`prestroke_tolerance` inf), a DISCHARGE's valve opened whatever the line's pressure
(`equalised_pressure_ratio` 0; alone: `unequalised`). `after` is the defaults.

For each cycle and variant: energy (kWh/km), the highest line pressure, the requested valve-mode
changes (all, those within MODE_CHATTER s of the one before, and the plant's own: it falls back to
DRIVE where it cannot run the mode requested), the discharges begun above
ASSIST_START_SPEED, and the e-motor's electric power about each change of the plant's valve mode:
its largest step over one 10 ms step within STEP_WINDOW s of the change (kW), and the largest
excursion from its value before the change (kW), both the worst over the run. And the vehicle's
jerk: the median over the REGENERATIONs' ends of the largest |da| / dt within 0.3 s of the end,
and the run's 99th percentile.

    tools/env.sh python bench/valve_modes.py [--cycles bogota_urban,sort3,vecto_urban_9m]
        [--variants fuzzy,pi,fuzzy+regen] [--policies before,after] [--start-speeds 6,8,10] [--json FILE]

--start-speeds adds one policy per speed (m/s): the defaults with `assist_start_speed` at that speed
(`start=8`), the sweep behind ASSIST_START_SPEED. `--figure DIR`: DIR/valve_modes.png, fuzzy+regen's
e-motor power and valve mode on bogota_urban 240-290 s, pi's line pressure on vecto_urban_9m
1776-1784 s, before and after, fuzzy+regen's tractive torque on bogota_urban 707-722 s with valve A
opened at once and after the pre-stroke, and at the launch of 681.3-683 s opened at any line pressure
and after the line reached the accumulator's.

Last line: the figures as one JSON object.
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_analysis.control_quality import MODE_CHANGE_WINDOW_S
from hhbus_analysis.variants import variant
from hhbus_common.files import atomic_write
from hhbus_common.signals import VALVE_MODE_DISCHARGE, VALVE_MODE_REGENERATION
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.constants import ASSIST_START_SPEED, LAUNCH_ASSIST_SPEED, PRESSURE_MARGIN
from hhbus_plant.params import load_parameters

DT = 0.01
MODE_CHATTER = 2.0   # s: a requested change this soon after the one before counts as chatter
STEP_WINDOW = 0.5    # s after a change of the plant's valve mode
BEFORE = {"assist_start_speed": LAUNCH_ASSIST_SPEED, "assist_min_speed": -math.inf, "assist_reentry_hold": 0.0,
          "refused_ends_request": False, "floor_pressure_margin": PRESSURE_MARGIN, "reengage_brake_released": 0.0,
          "prestroke_tolerance": math.inf, "equalised_pressure_ratio": 0.0}
POLICIES = {"before": BEFORE, "after": {}, "unequalised": {"equalised_pressure_ratio": 0.0}}
KEYS = ("kwh_per_km", "max_pressure_bar", "em_speed_error_pct", "em_speed_ripple_pct", "power_ripple_pct",
        "mode_change_jerk_max_m_s3")


def mode_figures(run, dt: float = DT) -> dict:
    """The valve-mode figures of a compiled run (see the module docstring)."""
    requested = run.hst_commands[:, 4]
    changes = np.flatnonzero(np.diff(requested) != 0) + 1        # step k's request differs from k-1's
    gaps = np.diff(changes) * dt
    speed = run.series("vehicle_speed")[:-1]                      # the state the request was made on
    begun = changes[requested[changes] == VALVE_MODE_DISCHARGE]
    power, mode = run.series("emotor_electric_power"), run.series("valve_mode")
    window = int(round(STEP_WINDOW / dt))
    step_kw = excursion_kw = 0.0
    for k in np.flatnonzero(np.diff(mode) != 0) + 1:             # the first state in the new mode
        span = power[k - 1:min(k + window, len(power))]
        step_kw = max(step_kw, float(np.abs(np.diff(span)).max()) / 1e3)
        excursion_kw = max(excursion_kw, float(np.abs(span - span[0]).max()) / 1e3)
    plant_changes = int((np.diff(mode) != 0).sum())
    # the jerk after each REGENERATION's end (the largest |da| / dt over the 0.3 s from its last step, as
    # control_quality's window) against the run's own: its 99th percentile (docs/controller.md, "Left")
    jerk = np.abs(np.diff(run.series("vehicle_acceleration"))) / dt
    span = int(round(MODE_CHANGE_WINDOW_S / dt))
    ends = np.flatnonzero((np.diff(mode) != 0) & (mode[:-1] == VALVE_MODE_REGENERATION))   # jerk[i]: i -> i + 1
    after_ends = [float(jerk[i:i + span + 1].max()) for i in ends]
    return {"regeneration_end_jerk_median_m_s3": float(np.median(after_ends)) if after_ends else math.nan,
            "jerk_p99_m_s3": float(np.percentile(jerk, 99)),
            "mode_changes": int(len(changes)), "plant_mode_changes": plant_changes, "mode_changes_within_chatter": int((gaps < MODE_CHATTER).sum()),
            "discharges": int(len(begun)), "discharges_above_start_speed": int((speed[begun] >= ASSIST_START_SPEED).sum()),
            "mode_change_power_step_kw": step_kw, "mode_change_power_excursion_kw": excursion_kw}


def measure(cycle, params, name: str, policy: str) -> dict:
    """The figures of one variant on one cycle under `policy` (POLICIES)."""
    v = variant(name)
    loop = build_loop(cycle, params, DT, variant=v)
    for attribute, value in POLICIES[policy].items():
        setattr(loop[2], attribute, value)
    run = run_compiled(cycle, params, DT, variant=v, loop=loop)
    summary = run.closed_loop().summary()
    return {**{key: float(summary[key]) for key in KEYS}, **mode_figures(run),
            "accumulator_kwh": float(run.series("energy_accumulator")[-1]) / 3.6e6}


def figure(params, directory) -> None:
    """DIR/valve_modes.png: the cruise discharge's end (bogota_urban) and pi's press after a fade (VECTO)."""
    from hhbus_common.figures import FigureWriter, pyplot  # deferred: matplotlib, only with --figure

    plt = pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(9, 13.5))
    cases = (("bogota_urban", "fuzzy+regen", 240.0, 290.0), ("vecto_urban_9m", "pi", 1776.0, 1784.0),
             ("bogota_urban", "fuzzy+regen", 707.0, 722.0), ("bogota_urban", "fuzzy+regen", 681.3, 683.0))
    for (cycle_name, name, start, end), rows in zip(cases, ((axes[0], axes[1]), (axes[2],), (axes[3],), (axes[4],))):
        cycle = load_cycle(cycle_name, dt=DT).head(end)
        # the pre-stroke's panel: the defaults with valve A opened at once against the defaults; the launch's
        # panel: the defaults with valve A opened whatever the line's pressure against the defaults
        if 680.0 < start < 707.0:
            labels = (("opened at any line pressure", POLICIES["unequalised"], "C3"), ("after", {}, "C0"))
        elif name == "pi" or start < 700.0:
            labels = (("before", BEFORE, "C3"), ("after", {}, "C0"))
        else:
            labels = (("valve opened at once", {"prestroke_tolerance": math.inf, "equalised_pressure_ratio": 0.0}, "C3"),
                      ("after", {}, "C0"))
        for label, policy, style in labels:
            v = variant(name)
            loop = build_loop(cycle, params, DT, variant=v)
            for attribute, value in policy.items():
                setattr(loop[2], attribute, value)
            run = run_compiled(cycle, params, DT, variant=v, loop=loop)
            t = run.series("time")
            window = t >= start
            if name == "pi":
                rows[0].plot(t[window], run.series("pressure")[window] / 1e5, style, lw=1.0, label=label)
                continue
            if start > 680.0:   # the pre-stroke, the launch: the tractive torque against the demand as valve A opens
                rows[0].plot(t[window], run.series("tractive_torque")[window] / 1e3, style, lw=1.0, label=label)
                rows[0].plot(t[window], run.series("tractive_torque_demand")[window] / 1e3, style, lw=0.8, ls=":",
                             label=f"{label}: demand")
                continue
            rows[0].plot(t[window], run.series("emotor_electric_power")[window] / 1e3, style, lw=1.0, label=label)
            rows[1].step(t[window], run.series("valve_mode")[window], style, lw=1.0, where="post", label=label)
    axes[0].set(title="fuzzy+regen, bogota_urban: e-motor electric power", ylabel="kW")
    axes[1].set(title="valve mode (0 drive, 1 regeneration, 2 discharge)", ylabel="mode", yticks=(0, 1, 2))
    axes[2].axhline(0.9 * params.max_pressure / 1e5, color="0.5", ls="--", lw=0.8, label="0.9 x limit")
    axes[2].set(title="pi, vecto_urban_9m: line pressure after the fade at 1778.9 s", ylabel="bar")
    axes[3].set(title="fuzzy+regen, bogota_urban: tractive torque as discharges begin (creep at 3.3 m/s)",
                ylabel="kN m")
    axes[4].set(title="fuzzy+regen, bogota_urban: tractive torque as a launch's discharge begins (682 s)",
                ylabel="kN m")
    for ax in axes:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    FigureWriter(directory).save(fig, "valve_modes.png")
    print(f"wrote {directory}/valve_modes.png", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", default="bogota_urban,sort3,vecto_urban_9m")
    parser.add_argument("--variants", default="fuzzy,pi,fuzzy+regen")
    parser.add_argument("--policies", default="before,after")
    parser.add_argument("--start-speeds", default="", metavar="LIST",
                        help="comma-separated m/s: a policy `start=V` for each (the defaults, assist_start_speed V)")
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    parser.add_argument("--figure", metavar="DIR", help="also draw DIR/valve_modes.png")
    args = parser.parse_args()
    policies = [p for p in args.policies.split(",") if p]
    for text in (t for t in args.start_speeds.split(",") if t):
        try:
            speed = float(text)
        except ValueError:
            parser.error(f"--start-speeds: {text!r} is not a speed in m/s")
        if not 0.0 < speed <= LAUNCH_ASSIST_SPEED:
            parser.error(f"--start-speeds: {speed:g} m/s is outside (0, {LAUNCH_ASSIST_SPEED:.2f}] (LAUNCH_ASSIST_SPEED)")
        POLICIES[f"start={speed:g}"] = {"assist_start_speed": speed}
        policies.append(f"start={speed:g}")
    unknown = [p for p in policies if p not in POLICIES]
    if unknown or not policies:
        parser.error(f"--policies: unknown {', '.join(unknown) or '(none given)'} (choose from {', '.join(POLICIES)})")
    params = load_parameters()
    if args.figure:
        figure(params, args.figure)
    out = {}
    for cycle_name in args.cycles.split(","):
        cycle = load_cycle(cycle_name, dt=DT)
        for name in args.variants.split(","):
            figures = {label: measure(cycle, params, name, label) for label in policies}
            out[f"{cycle_name}:{name}"] = figures
            keys = list(figures[policies[0]])
            print(f"{cycle_name:14s} {name:12s} " + "  ".join(
                f"{key}=" + "->".join(f"{figures[label][key]:.4g}" for label in policies) for key in keys), flush=True)
    finite = {run: {label: {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in f.items()}
                    for label, f in figures.items()} for run, figures in out.items()}   # NaN (no change): null
    text = json.dumps({"policies": {label: {k: (v if math.isfinite(v) else "inf") for k, v in POLICIES[label].items()}
                                    for label in policies}, "figures": finite}, allow_nan=False)
    if args.json:
        atomic_write(args.json, text + "\n")
    print(text)


if __name__ == "__main__":
    main()
