"""The `destroke` re-engagement (issue 26, the issue-24 leftover), four ways, on the compiled loop.

Under `destroke` a braking destrokes the motor (Dm 0.1); a released brake strokes it back
(hhbus_hst_ctrl.kernels.strategy_command, ready_motor_fraction) so that the accelerator pressed
next meets a stroked motor. The strategy's `reengage_power` (W at the wheels) says how far:
- `none`  (0): no re-engagement, the motor stays at its minimum (before a4ab80b: the pressure
  spike to 331-348 bar when the accelerator follows a braking);
- `full`  (inf): to 1, the policy of 476290b (the spike gone, but a brake released in cruise spins
  the e-motor up ~10-fold with no drive demand: w ~ Dm / Dp, eq. 5.12, 5.19);
- `ready` (REENGAGE_POWER, the default): to the Dm that carries REENGAGE_POWER at the pressure
  margin, which keeps the e-motor at 140-195 rad/s from 18 to 72 km/h (40 kW) whatever Dm it left;
- `476290b`: `full` with the valve-mode selector of then as well (no pedal deadband, regeneration
  from any brake pedal, a full accumulator charged again at once): the version before this one.
The first three keep today's selector (only fuzzy+regen has one).
For each cycle and variant: the summary's energy, pressure and control-quality figures, whole
cycles, and the brake releases' transient: every release (the pedal back to 0) above
DESTROKE_MIN_SPEED with no drive demand, until the next demand, the next braking or 2 s: the
e-motor's peak electric power (kW), the e-motor speed's largest rise over its speed at the release
(rad/s) and the electric energy drawn (kJ, the sum over the releases).

    tools/env.sh python bench/reengagement.py [--cycles bogota_urban,sort3,vecto_urban_9m]
        [--variants fuzzy,ideal,pi,fuzzy+regen] [--policies 476290b,none,full,ready] [--figure DIR]

Last line: the figures as one JSON object. `--figure DIR`: DIR/reengagement_bogota_urban.png, fuzzy's
e-motor speed, its optimum and Dm about the brake release at 797 s, 476290b against ready.
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_analysis.variants import variant
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.constants import DESTROKE_MIN_SPEED, REENGAGE_POWER, REGENERATION_MAX_STATE_OF_CHARGE
from hhbus_plant.params import load_parameters

DT = 0.01
WINDOW = 2.0   # s after a brake release at most
POLICIES = {"none": 0.0, "full": math.inf, "ready": REENGAGE_POWER, "476290b": math.inf}   # reengage_power, W
KEYS = ("kwh_per_km", "max_pressure_bar", "speed_error_pct", "em_speed_error_pct", "em_speed_ripple_pct",
        "power_ripple_pct", "motor_displacement_travel_per_km", "launch_pressure_p2p_bar_max", "relief_energy_j")
RELEASE_KEYS = ("releases", "release_emotor_peak_kw", "release_emotor_rise_rad_s", "release_emotor_kj")


def release_transients(run, dt: float = DT) -> dict:
    """The brake releases' e-motor transient of a compiled run (see the module docstring)."""
    speed, brake = run.series("vehicle_speed"), run.series("brake_pedal")
    demand, power, w = run.series("tractive_torque_demand"), run.series("emotor_electric_power"), run.series("emotor_speed")
    window = int(round(WINDOW / dt))
    peak_kw = rise = energy_j = 0.0
    count = 0
    pressed = brake > 0.0   # as strategy_command reads the pedal
    for k in np.flatnonzero(pressed[:-1] & ~pressed[1:]) + 1:   # the first step released
        if not (speed[k] > DESTROKE_MIN_SPEED and not demand[k] > 0.0):
            continue
        end = k
        while end < min(k + window, len(speed) - 1) and not demand[end] > 0.0 and not pressed[end]:
            end += 1
        count += 1
        peak_kw = max(peak_kw, float(power[k:end + 1].max()) / 1e3)
        rise = max(rise, float(w[k:end + 1].max() - w[k]))
        energy_j += float(np.clip(power[k:end], 0.0, None).sum()) * dt
    return {"releases": count, "release_emotor_peak_kw": peak_kw, "release_emotor_rise_rad_s": rise,
            "release_emotor_kj": energy_j / 1e3}


def measure(cycle, params, name: str, policy: str, brake_on: float | None = None) -> dict:
    """The figures of one variant on one cycle with the strategy's `reengage_power` of `policy`
    (and `brake_on` as its `regeneration_brake_on`, if given)."""
    v = variant(name)
    loop = build_loop(cycle, params, DT, variant=v)
    strategy = loop[2]
    if brake_on is not None:
        strategy.regeneration_brake_on = brake_on
    strategy.reengage_power = POLICIES[policy]   # read by strategy_constants in run_compiled
    if policy == "476290b":   # the selector without its hysteresis (kernels.wanted_mode)
        strategy.brake_deadband = strategy.regeneration_brake_on = 0.0
        strategy.regeneration_resume_soc = REGENERATION_MAX_STATE_OF_CHARGE
    run = run_compiled(cycle, params, DT, variant=v, loop=loop)
    summary = run.closed_loop().summary()
    stored = {"accumulator_kwh": float(run.series("energy_accumulator")[-1]) / 3.6e6,   # net into it, at the end
              "friction_brake_kwh": float(run.series("energy_friction_brake")[-1]) / 3.6e6}
    return {**{key: summary[key] for key in KEYS}, **release_transients(run), **stored}


def figure(params, directory) -> None:
    """bogota_urban 785-805 s, fuzzy: e-motor speed (and the map's optimum) and Dm, 476290b and ready."""
    from hhbus_common.figures import FigureWriter, pyplot
    cycle = load_cycle("bogota_urban", dt=DT).head(805.0)
    fig, (ax_w, ax_d) = pyplot().subplots(2, 1, sharex=True, figsize=(8, 5))
    for policy, style in (("476290b", "-"), ("ready", "-")):
        loop = build_loop(cycle, params, DT, variant="fuzzy")
        loop[2].reengage_power = POLICIES[policy]
        run = run_compiled(cycle, params, DT, variant="fuzzy", loop=loop)
        t = run.series("time")
        window = t >= 785.0
        line, = ax_w.plot(t[window], run.series("emotor_speed")[window], style, label=f"{policy}: e-motor")
        ax_d.plot(t[window], run.series("motor_displacement_fraction")[window], style, color=line.get_color(),
                  label=policy)
        if policy == "ready":
            ax_w.plot(t[1:][window[1:]], run.hst_commands[:, 2][window[1:]], ":", color="k", label="optimum (map)")
            ax_d.plot(t[window], 10 * run.series("brake_pedal")[window], color="0.6", label="brake pedal x 10")
    ax_w.set_ylabel("e-motor speed (rad/s)")
    ax_d.set_ylabel("Dm fraction")
    ax_d.set_xlabel("time (s)")
    ax_w.set_title("bogota_urban, fuzzy: a brake released in cruise (797 s)")
    for ax in (ax_w, ax_d):
        ax.legend(fontsize=8, loc="upper left")
    print("wrote", FigureWriter(directory).save(fig, "reengagement_bogota_urban"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", default="bogota_urban,sort3,vecto_urban_9m")
    parser.add_argument("--variants", default="fuzzy,ideal,pi,fuzzy+regen")
    parser.add_argument("--policies", default="476290b,none,full,ready",
                        help="of none (0 W), full (inf), ready (REENGAGE_POWER), 476290b (full, the selector of then)")
    parser.add_argument("--figure", metavar="DIR", help="also draw the 797 s release into DIR")
    parser.add_argument("--brake-on", type=float, help="the selector's REGENERATION_BRAKE_ON (pedal fraction) instead")
    args = parser.parse_args()
    policies = args.policies.split(",")
    params = load_parameters()
    if args.figure:
        figure(params, args.figure)
    out = {}
    for cycle_name in args.cycles.split(","):
        cycle = load_cycle(cycle_name, dt=DT)
        for name in args.variants.split(","):
            figures = {label: measure(cycle, params, name, label, args.brake_on) for label in policies}
            out[f"{cycle_name}:{name}"] = figures
            print(f"{cycle_name:14s} {name:12s} " + "  ".join(
                f"{key}=" + "->".join(f"{figures[label][key]:.4g}" for label in policies)
                for key in KEYS + RELEASE_KEYS + ("accumulator_kwh", "friction_brake_kwh")), flush=True)
    print(json.dumps({"reengage_power_w": {label: POLICIES[label] if math.isfinite(POLICIES[label]) else "inf"
                                          for label in policies}, "figures": out}))


if __name__ == "__main__":
    main()
