"""Run metrics, one definition for the in-process loop and the recorded graph (summary.json).

Inputs are per-step arrays (as read from a bag or collected in-process); step k's plant state
is paired with the reference and the commands of the same step.
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_analysis.control_quality import control_quality

J_PER_KWH = 3.6e6
BAR = 1e5
DRIVING_SPEED = 0.5  # m/s: the e-motor speed error counts only while driving above this speed


def speed_error_pct(vehicle_speed, reference_speed) -> float:
    """100 x mean|v - v_ref| / mean v_ref over the cycle (issue 6); steps without a reference
    (NaN, e.g. the state after the last step) are left out."""
    v = np.asarray(vehicle_speed, dtype=float)
    ref = np.asarray(reference_speed, dtype=float)
    paired = np.isfinite(ref) & np.isfinite(v)
    v, ref = v[paired], ref[paired]
    mean_ref = float(np.mean(ref)) if ref.size else 0.0
    return 100.0 * float(np.mean(np.abs(v - ref))) / mean_ref if mean_ref > 0 else math.nan


def emotor_speed_error_pct(emotor_speed, optimal_emotor_speed, tractive_torque, vehicle_speed,
                           valve_mode=None) -> float:
    """100 x mean|w_EM - w_EM_opt| / mean w_EM_opt while driving (tractive torque > 0, moving,
    the e-motor driving the HST (valve mode DRIVE), and the map has an optimum)."""
    w = np.asarray(emotor_speed, dtype=float)
    w_opt = np.asarray(optimal_emotor_speed, dtype=float)
    driving = (np.asarray(tractive_torque) > 0) & (np.asarray(vehicle_speed) > DRIVING_SPEED) & np.isfinite(w_opt)
    if valve_mode is not None:
        driving &= np.asarray(valve_mode) == 0
    if not np.any(driving):
        return math.nan
    return 100.0 * float(np.mean(np.abs(w[driving] - w_opt[driving]))) / float(np.mean(w_opt[driving]))


def summarize(*, cycle: str, strategy: str, mode: str, rate_hz: float, time, vehicle_speed, reference_speed,
              distance, energy_electric, energy_wheel_positive, emotor_speed, optimal_emotor_speed,
              tractive_torque, pressure, limit_violations, valve_mode=None, limit_motor_speed=None,
              energy_idle_coast_loss=None, control=None, **extra) -> dict:
    """The summary.json keys of issue 6 from per-step arrays (SI in, the units in the key names out).

    Issue 13, when the arrays are given: `top_speed_limited_steps` (steps on which the bus was above
    its top speed, the governor cutting the drive: a cycle faster than the bus is followed, flagged)
    and `idle_coast_loss_kwh` (the losses of the spinning units while the HST carried no drive torque).
    Issue 24, `control`: the further arrays of hhbus_analysis.control_quality.control_quality
    (electric power, displacements, pedals, relief energy and flow, and the scalar relief_pressure);
    its keys (ripple in cruise, tracking apart from the ripple, travel, launches, pedal flips, relief)."""
    time = np.asarray(time, dtype=float)
    distance_m = float(np.asarray(distance)[-1]) if len(distance) else 0.0
    e_el = float(np.asarray(energy_electric)[-1]) / J_PER_KWH if len(energy_electric) else 0.0
    e_wh = float(np.asarray(energy_wheel_positive)[-1]) / J_PER_KWH if len(energy_wheel_positive) else 0.0
    summary = {
        "cycle": cycle, "strategy": strategy, "mode": mode, "rate_hz": float(rate_hz),
        "duration_s": float(time[-1] - time[0]) if time.size else 0.0,
        "distance_km": distance_m / 1e3,
        "energy_electric_kwh": e_el,
        "energy_wheel_kwh": e_wh,
        "kwh_per_km": e_el / (distance_m / 1e3) if distance_m > 0 else math.nan,
        "speed_error_pct": speed_error_pct(vehicle_speed, reference_speed),
        "em_speed_error_pct": emotor_speed_error_pct(emotor_speed, optimal_emotor_speed, tractive_torque, vehicle_speed, valve_mode),
        "max_pressure_bar": float(np.max(pressure)) / BAR if len(pressure) else 0.0,
        "limit_violations": int(np.asarray(limit_violations)[-1]) if len(limit_violations) else 0,
    }
    if limit_motor_speed is not None:
        summary["top_speed_limited_steps"] = int(np.count_nonzero(limit_motor_speed))
    if energy_idle_coast_loss is not None:
        summary["idle_coast_loss_kwh"] = float(np.asarray(energy_idle_coast_loss)[-1]) / J_PER_KWH if len(energy_idle_coast_loss) else 0.0
    if control is not None:
        summary.update(control_quality(time=time, reference_speed=reference_speed, vehicle_speed=vehicle_speed,
                                       emotor_speed=emotor_speed, optimal_emotor_speed=optimal_emotor_speed,
                                       distance=distance, tractive_torque=tractive_torque, pressure=pressure,
                                       valve_mode=valve_mode, **control))
    summary.update(extra)
    return summary
