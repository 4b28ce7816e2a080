"""Control quality of a run as figures (issue 24): ripple in steady cruise, tracking apart from the
ripple, actuator travel, launches, pedal flips, the relief valve. One definition for the in-process
loop and for a bag (summary.json, compare.json, the results table); docs/controller.md, "Control
quality", says the same in words.

Inputs are plain per-step arrays on a uniform step dt (s): step k's plant state with the reference
and the commands of that step (hhbus_analysis.metrics.summarize pairs them). Definitions:

- **steady cruise** (`cruise_mask`): sample k is cruise when the reference speed stays within
  CRUISE_BAND (0.05 m/s) of its value at k over +-CRUISE_HALF_WINDOW (5 s), the whole window inside
  the run, and is above CRUISE_MIN_SPEED (3 m/s).
- **moving mean** (`moving_mean`): the centred mean over MEAN_WINDOW (2 s; 2 round(1 s/dt) + 1
  samples), over the samples that exist at the run's ends.
- **ripple** of x (`ripple_pct`, e-motor speed, electric power, line pressure): over the cruise
  samples C, 100 sqrt(mean_C (x - m)^2) / |mean_C m|, m the moving mean of x: the RMS about the
  2 s mean, relative to the mean, aggregated over every cruise sample of the run (%). A sine of
  amplitude A about M, its period dividing 2 s, gives 100 A / (sqrt 2 M); a constant gives 0.
- **e-motor speed tracking error apart from the ripple** (`tracking_error_pct`): today's e-motor
  speed error (hhbus_analysis.metrics.emotor_speed_error_pct: 100 mean|w - w_opt| / mean w_opt over
  the driving samples) with the 2 s moving means of w and of the map's optimum w_opt in place of
  w and w_opt: what is left when the ripple (and the optimum's own step-to-step jumps) is averaged
  out.
- **actuator travel per km** (`travel_per_km`): sum |D(k+1) - D(k)| over the run / distance (km),
  for the motor and the pump displacement fraction (full strokes per km, 1/km).
- **launches** (`launches`): a launch starts where the vehicle leaves standstill (speed crosses
  STANDSTILL_SPEED, 0.1 m/s, upwards) with the accelerator pressed (> PEDAL_ON, 0.01); its pedal
  history begins at the press (the last sample at or below PEDAL_ON before). It ends at the release
  (accelerator <= PEDAL_ON or brake > PEDAL_ON) or LAUNCH_MAX_S (20 s) after the start. Its
  **plateau** is the first PLATEAU_S (1 s) window after the start in which the accelerator spans
  at most 2 REVERSAL_HYSTERESIS; the plateau value is that window's mean. Per launch:
  **reversals**, the accelerator's direction changes by more than REVERSAL_HYSTERESIS (0.02; a
  zig-zag count that starts rising at the press) from the press to the plateau (to the end when
  there is none); **overshoot**, the largest accelerator before the plateau minus the plateau value
  (NaN without a plateau); **pressure peak-to-peak**, max - min of the line pressure over the first
  LAUNCH_PRESSURE_WINDOW_S (2.5 s) from the start. Reported as worst and median over the launches.
- **pedal flips** (`pedal_flips`): a pedal is pressed above PEDAL_ON; a flip is a change from the
  brake alone to the accelerator alone, or back, with less than FLIP_DWELL_S (0.3 s) between them
  (samples with neither pedal pressed, or both). A count per run.
- **valve-mode change jerk** (`mode_change_jerk`): the largest |a(k) - a(k-1)| / dt of the vehicle's
  acceleration (PlantState.vehicle_acceleration; m/s^3) at the samples within MODE_CHANGE_WINDOW_S
  (0.3 s) of the last change of the plant's valve mode (PlantState.valve_mode, the sample where it
  changed included), the worst over the run (NaN without a change), and the number of changes. The
  handovers between the accumulator and the e-motor (docs/controller.md) show here; the run's other
  steps (a launch, a stop at standstill) do not.
- **relief valve**: the energy dissipated in it over the run (PlantState.energy_relief, J; the
  dynamic plant's line integrates int p Q_relief dt, the quasi-static plant clamps the pressure and
  reports 0), the seconds with flow through it, and the run's highest pressure as a share of its
  cracking pressure (transmission.relief_pressure_bar).
"""
from __future__ import annotations

import math

import numpy as np

BAR = 1e5
CRUISE_BAND = 0.05  # m/s
CRUISE_HALF_WINDOW = 5.0  # s
CRUISE_MIN_SPEED = 3.0  # m/s
MEAN_WINDOW = 2.0  # s, centred
STANDSTILL_SPEED = 0.1  # m/s
PEDAL_ON = 0.01  # pedal fraction above which a pedal counts as pressed
REVERSAL_HYSTERESIS = 0.02  # pedal fraction
PLATEAU_S = 1.0  # s
LAUNCH_MAX_S = 20.0  # s
LAUNCH_PRESSURE_WINDOW_S = 2.5  # s
FLIP_DWELL_S = 0.3  # s
MODE_CHANGE_WINDOW_S = 0.3  # s after a change of the valve mode that its jerk counts
DRIVING_SPEED = 0.5  # m/s, as hhbus_analysis.metrics: the e-motor speed error counts above it
# the PlantState fields control_quality reads beyond the run metrics' (summarize's `control`)
STATE_COLUMNS = ("emotor_electric_power", "motor_displacement_fraction", "pump_displacement_fraction",
                 "accelerator_pedal", "brake_pedal", "energy_relief", "relief_flow", "vehicle_acceleration")


def step_of(time) -> float:
    """The run's step dt (s): the median spacing of `time` (NaN with fewer than two samples)."""
    t = np.asarray(time, dtype=float)
    return float(np.median(np.diff(t))) if t.size > 1 else math.nan


def _half(seconds: float, dt: float) -> int:
    return max(0, int(round(seconds / dt)))


def _running_max(x: np.ndarray, half: int) -> np.ndarray:
    """max of x over [k - half, k + half], the edges extended by their values (scipy.ndimage's
    maximum_filter1d, mode "nearest"), in O(n) by van Herk / Gil-Werman: each window of 2 half + 1
    samples spans two blocks of that length, so it is the max of one block's suffix maximum and the
    next one's prefix maximum. Exact (a max rounds nothing); no scipy.ndimage import (0.2 s)."""
    size = 2 * half + 1
    y = np.concatenate((np.full(half, x[0]), x, np.full(half, x[-1]), np.full((-(x.size + 2 * half)) % size, -np.inf)))
    blocks = y.reshape(-1, size)
    prefix = np.maximum.accumulate(blocks, axis=1).ravel()
    suffix = np.maximum.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
    return np.maximum(suffix[:x.size], prefix[size - 1:size - 1 + x.size])


def _window_extremes(x: np.ndarray, half: int):
    """Running max and min of x over [k - half, k + half] (edges: the samples that exist)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return x.copy(), x.copy()
    return _running_max(x, half), -_running_max(-x, half)


def cruise_mask(reference_speed, dt: float) -> np.ndarray:
    """Steady cruise: |v_ref(k + j) - v_ref(k)| <= CRUISE_BAND for |j dt| <= CRUISE_HALF_WINDOW, the
    window inside the run, and v_ref(k) > CRUISE_MIN_SPEED. NaN references are never cruise."""
    ref = np.asarray(reference_speed, dtype=float)
    n = ref.size
    half = _half(CRUISE_HALF_WINDOW, dt)
    if n < 2 * half + 1:
        return np.zeros(n, dtype=bool)
    finite = np.isfinite(ref)
    filled = np.where(finite, ref, -1e9)  # a NaN in the window breaks the cruise around it
    high, low = _window_extremes(filled, half)
    mask = finite & (ref > CRUISE_MIN_SPEED) & (high - ref <= CRUISE_BAND) & (ref - low <= CRUISE_BAND)
    _, low_finite = _window_extremes(finite.astype(float), half)
    mask &= low_finite > 0.5
    mask[:half] = False
    mask[n - half:] = False
    return mask


def moving_mean(x, dt: float, window: float = MEAN_WINDOW) -> np.ndarray:
    """Centred mean of x over `window` s (2 round(window / 2 dt) + 1 samples; fewer at the ends),
    of the finite samples in the window (NaN where there is none)."""
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    half = _half(window / 2.0, dt)
    c = np.concatenate(([0.0], np.cumsum(np.where(finite, x, 0.0))))
    count = np.concatenate(([0], np.cumsum(finite)))
    k = np.arange(x.size)
    lo, hi = np.maximum(k - half, 0), np.minimum(k + half + 1, x.size)
    n = count[hi] - count[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), math.nan)


def ripple_pct(x, mask, dt: float) -> float:
    """100 sqrt(mean_C (x - m)^2) / |mean_C m| over the samples C of `mask`, m = moving_mean(x);
    NaN without cruise samples or with a zero mean."""
    x = np.asarray(x, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if not np.any(mask):
        return math.nan
    m = moving_mean(x, dt)
    mean = abs(float(np.mean(m[mask])))
    if not mean > 0.0:
        return math.nan
    return 100.0 * math.sqrt(float(np.mean((x[mask] - m[mask]) ** 2))) / mean


def driving_mask(optimal_emotor_speed, tractive_torque, vehicle_speed, valve_mode=None) -> np.ndarray:
    """The samples the e-motor speed error counts (hhbus_analysis.metrics.emotor_speed_error_pct):
    tractive torque > 0, speed > DRIVING_SPEED, the map has an optimum, valve mode DRIVE."""
    driving = ((np.asarray(tractive_torque) > 0) & (np.asarray(vehicle_speed) > DRIVING_SPEED)
               & np.isfinite(np.asarray(optimal_emotor_speed, dtype=float)))
    if valve_mode is not None:
        driving &= np.asarray(valve_mode) == 0
    return driving


def tracking_error_pct(emotor_speed, optimal_emotor_speed, driving, dt: float) -> float:
    """100 mean|m(w) - m(w_opt)| / mean w_opt over `driving`, m the 2 s moving mean (of the finite
    samples: the optimum is NaN off the map): the e-motor speed error without its ripple."""
    driving = np.asarray(driving, dtype=bool)
    if not np.any(driving):
        return math.nan
    w_opt = np.asarray(optimal_emotor_speed, dtype=float)
    error = np.abs(moving_mean(emotor_speed, dt) - moving_mean(w_opt, dt))[driving]
    return 100.0 * float(np.mean(error)) / float(np.mean(w_opt[driving]))


def travel_per_km(displacement, distance_m: float) -> float:
    """sum |D(k+1) - D(k)| / (distance / 1 km): full strokes per km (1/km); NaN without distance."""
    d = np.asarray(displacement, dtype=float)
    if not distance_m > 0 or d.size < 2:
        return math.nan
    return float(np.sum(np.abs(np.diff(d)))) / (distance_m / 1e3)


def reversals(x, hysteresis: float = REVERSAL_HYSTERESIS, rising: bool = True) -> int:
    """Direction changes of x larger than `hysteresis` (a zig-zag count starting in the direction
    `rising` says: a rise to a plateau is 0, a rise, an overshoot and the way back is 1)."""
    return reversal_state(x, (1 if rising else -1, None, 0), hysteresis)[2]


def reversal_state(x, state=(1, None, 0), hysteresis: float = REVERSAL_HYSTERESIS):
    """The zig-zag count of `reversals` resumed: (direction, extreme, count) after the values of x,
    starting from `state` (a count over x1 then x2 is the count over x1 + x2, for the streamed report)."""
    direction, extreme, count = state
    for value in np.asarray(x, dtype=float).tolist():
        if extreme is None:
            extreme = value
        elif direction > 0:
            if value > extreme:
                extreme = value
            elif extreme - value > hysteresis:
                count, direction, extreme = count + 1, -1, value
        else:
            if value < extreme:
                extreme = value
            elif value - extreme > hysteresis:
                count, direction, extreme = count + 1, 1, value
    return direction, extreme, count


def launches(vehicle_speed, accelerator, brake, pressure, dt: float) -> list[dict]:
    """Every launch of the run (module docstring): {'start_index', 'reversals', 'overshoot',
    'plateau' (the plateau value, NaN without one), 'pressure_p2p' (Pa)}."""
    v = np.asarray(vehicle_speed, dtype=float)
    acc = np.asarray(accelerator, dtype=float)
    brk = np.asarray(brake, dtype=float)
    p = np.asarray(pressure, dtype=float)
    n = v.size
    if n < 2:
        return []
    starts = np.flatnonzero((v[:-1] <= STANDSTILL_SPEED) & (v[1:] > STANDSTILL_SPEED) & (acc[1:] > PEDAL_ON)) + 1
    released = (acc <= PEDAL_ON) | (brk > PEDAL_ON)
    plateau_n = max(1, _half(PLATEAU_S, dt))
    out = []
    for start in starts:
        before = np.flatnonzero(released[:start])
        press = int(before[-1]) + 1 if before.size else 0
        after = np.flatnonzero(released[start:])
        end = min(start + int(after[0]) if after.size else n, start + _half(LAUNCH_MAX_S, dt), n)
        plateau_at, plateau = None, math.nan
        if end - start > plateau_n:
            windows = np.lib.stride_tricks.sliding_window_view(acc[start:end], plateau_n + 1)
            flat = np.flatnonzero(windows.max(axis=1) - windows.min(axis=1) <= 2 * REVERSAL_HYSTERESIS)
            if flat.size:
                plateau_at = start + int(flat[0])
                plateau = float(np.mean(acc[plateau_at:plateau_at + plateau_n + 1]))
        stop = plateau_at if plateau_at is not None else end
        history = acc[press:max(stop, press + 1)]
        overshoot = max(0.0, float(np.max(history)) - plateau) if plateau_at is not None else math.nan
        window = p[start:min(start + _half(LAUNCH_PRESSURE_WINDOW_S, dt) + 1, n)]
        out.append({"start_index": int(start), "reversals": reversals(history), "overshoot": overshoot,
                    "plateau": plateau, "pressure_p2p": float(np.max(window) - np.min(window))})
    return out


def pedal_flips(accelerator, brake, dt: float) -> int:
    """Changes from the brake alone to the accelerator alone (or back) with less than FLIP_DWELL_S
    between them (s in which neither pedal, or both, is pressed)."""
    acc = np.asarray(accelerator, dtype=float) > PEDAL_ON
    brk = np.asarray(brake, dtype=float) > PEDAL_ON
    alone = np.flatnonzero(acc ^ brk)  # one pedal pressed, the other not
    if alone.size < 2:
        return 0
    which = acc[alone]  # True: the accelerator, False: the brake
    change = np.flatnonzero(which[1:] != which[:-1])
    gap = (alone[change + 1] - alone[change] - 1) * dt  # s between them with neither (or both) pressed
    return int(np.count_nonzero(gap < FLIP_DWELL_S - 1e-9))


def mode_change_steps(time, valve_mode, vehicle_acceleration, last_change=-math.inf):
    """`mode_change_jerk`'s part of samples 1.. of the arrays against the sample before each (sample 0
    only as that; a caller that streams gives its last row again first, and `last_change` from its
    previous call): (the number of changes, the largest |a(k) - a(k-1)| within MODE_CHANGE_WINDOW_S of
    the last change, -inf without one, the time of the last change)."""
    t = np.asarray(time, dtype=float)
    m = np.asarray(valve_mode, dtype=float)
    a = np.asarray(vehicle_acceleration, dtype=float)
    if t.size < 2:
        return 0, -math.inf, last_change
    changed = m[1:] != m[:-1]
    last = np.maximum.accumulate(np.r_[last_change, np.where(changed, t[1:], -math.inf)])[1:]
    inside = t[1:] - last <= MODE_CHANGE_WINDOW_S
    step = np.abs(a[1:] - a[:-1])[inside]
    return int(np.count_nonzero(changed)), float(np.max(step)) if step.size else -math.inf, float(last[-1])


def _worst_median(values, prefix: str, scale: float = 1.0) -> dict:
    finite = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if not finite.size:
        return {f"{prefix}_max": math.nan, f"{prefix}_median": math.nan}
    return {f"{prefix}_max": float(np.max(finite)) / scale, f"{prefix}_median": float(np.median(finite)) / scale}


def control_quality(*, time, reference_speed, vehicle_speed, emotor_speed, optimal_emotor_speed,
                    emotor_electric_power, pressure, motor_displacement_fraction, pump_displacement_fraction,
                    accelerator_pedal, brake_pedal, distance, tractive_torque, valve_mode=None,
                    energy_relief=None, relief_flow=None, relief_pressure=None, vehicle_acceleration=None) -> dict:
    """The control-quality keys of summary.json (SI in, the units in the key names out)."""
    time = np.asarray(time, dtype=float)
    dt = step_of(time)
    n = time.size
    if n < 2 or not dt > 0:
        return {}
    cruise = cruise_mask(reference_speed, dt)
    driving = driving_mask(optimal_emotor_speed, tractive_torque, vehicle_speed, valve_mode)
    distance_m = float(np.asarray(distance, dtype=float)[-1])
    pressure = np.asarray(pressure, dtype=float)
    runs = launches(vehicle_speed, accelerator_pedal, brake_pedal, pressure, dt)
    out = {
        "cruise_s": float(np.count_nonzero(cruise)) * dt,
        "em_speed_ripple_pct": ripple_pct(emotor_speed, cruise, dt),
        "power_ripple_pct": ripple_pct(emotor_electric_power, cruise, dt),
        "pressure_ripple_pct": ripple_pct(pressure, cruise, dt),
        "em_speed_tracking_error_pct": tracking_error_pct(emotor_speed, optimal_emotor_speed, driving, dt),
        "motor_displacement_travel_per_km": travel_per_km(motor_displacement_fraction, distance_m),
        "pump_displacement_travel_per_km": travel_per_km(pump_displacement_fraction, distance_m),
        "launches": len(runs),
        **_worst_median([r["reversals"] for r in runs], "launch_accelerator_reversals"),
        **_worst_median([r["overshoot"] for r in runs], "launch_accelerator_overshoot"),
        **_worst_median([r["pressure_p2p"] for r in runs], "launch_pressure_p2p_bar", BAR),
        "pedal_flips": pedal_flips(accelerator_pedal, brake_pedal, dt),
    }
    if valve_mode is not None and vehicle_acceleration is not None:
        changes, largest, _ = mode_change_steps(time, valve_mode, vehicle_acceleration)
        out["valve_mode_changes"] = changes
        out["mode_change_jerk_max_m_s3"] = largest / dt if changes else math.nan
    if energy_relief is not None:
        out["relief_energy_j"] = float(np.asarray(energy_relief, dtype=float)[-1])
    if relief_flow is not None:
        out["relief_open_s"] = float(np.count_nonzero(np.asarray(relief_flow, dtype=float) > 0.0)) * dt
    if relief_pressure is not None and relief_pressure > 0:
        out["relief_pressure_bar"] = float(relief_pressure) / BAR
        out["max_pressure_of_relief_pct"] = 100.0 * float(np.max(pressure)) / float(relief_pressure)
    return out


def longest_cruise(reference_speed, dt: float) -> tuple[int, int] | None:
    """(first, last + 1) sample indices of the longest run of steady cruise; None without cruise."""
    mask = cruise_mask(reference_speed, dt)
    if not np.any(mask):
        return None
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    i = int(np.argmax(ends - starts))
    return int(starts[i]), int(ends[i])


ZOOM_S = 10.0  # s, the cruise zooms' window (report_cruise_zoom.png, compare_cruise_zoom.png)


def cruise_window(time, reference_speed, seconds: float = ZOOM_S) -> slice | None:
    """`seconds` in the middle of the run's longest steady cruise (all of it when it is shorter), as
    a slice of the samples; None when the run has no cruise."""
    dt = step_of(time)
    if not dt > 0:
        return None
    span = longest_cruise(reference_speed, dt)
    if span is None:
        return None
    first, end = span
    n = min(end - first, int(round(seconds / dt)) + 1)
    start = first + (end - first - n) // 2
    return slice(start, start + n)
