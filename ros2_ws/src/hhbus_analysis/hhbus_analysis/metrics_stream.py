"""The run metrics and the control quality in one pass, in bounded memory (issue 30).

`StreamingSummary.add(batch)` takes the rows of a run in step order, a batch at a time (the arrays
hhbus_analysis.metrics.summarize takes, cut anywhere), and `result()` gives summarize's dict (with
`control`: hhbus_analysis.control_quality's keys). Memory is a window of rows around the ones being
worked on (the widest look-ahead: a launch, LAUNCH_MAX_S) and a few running figures, whatever the run's
length; beyond that only a value per launch (their median) and the histogram of the step's spacings
(its median: the step dt).

How each figure is kept, against the in-memory definitions (tests/test_report_stream.py):
- last values, first time, maxima, counts, the cruise mask (running max/min over the window),
  the 2 s moving means (the run's cumulative sums carried across batches: np.cumsum adds in order),
  launches (their window of rows; the accelerator's history since the press, the zig-zag count
  resumed: control_quality.reversal_state), pedal flips and the step dt: the same arithmetic on the
  same values, equal bit for bit;
- means over the run (speed errors, ripple, tracking, travel): a sum per batch (numpy's), the
  batches' sums added exactly (math.fsum), where the in-memory path sums the whole array at once
  (numpy's pairwise sum): equal within a relative 1e-12.
The windows' lengths come from the step dt of the first rows; when the run's dt (the median of every
spacing, known at the end) would give other lengths, `result()` raises `StreamMismatch` (the caller
then computes the summary in memory).
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from hhbus_analysis import control_quality as cq
from hhbus_analysis.metrics import BAR, J_PER_KWH
from hhbus_common.errors import HhbusError

FOLD_ROWS = 65536  # accelerator history since the press kept as values up to this, then folded


class StreamMismatch(HhbusError):
    """The streamed windows do not fit the run's step: compute the summary in memory (an HhbusError,
    so that hhbus_bringup.bag.reading hands it on as it is)."""


#: the columns summarize / control_quality read (bag_summary's names)
COLUMNS = ("time", "vehicle_speed", "reference_speed", "distance", "energy_electric", "energy_wheel_positive",
           "emotor_speed", "optimal_emotor_speed", "tractive_torque", "pressure", "limit_violations", "valve_mode",
           *cq.STATE_COLUMNS)
MEANS = ("emotor_speed", "emotor_electric_power", "pressure", "optimal_emotor_speed")  # 2 s moving means


def cruise_rows(ref: np.ndarray, base: int, avail: int, a: int, b: int, half: int, final: bool) -> np.ndarray:
    """control_quality.cruise_mask(reference_speed, dt)[a:b] from the rows [base, avail) held in `ref`
    (rows a - half .. b + half among them; `final`: avail is the run's last row): the same extremes
    over the same windows."""
    lo, hi = max(a - half, base), min(b + half, avail)
    window = ref[lo - base:hi - base]
    finite = np.isfinite(window)
    high, low = cq._window_extremes(np.where(finite, window, -1e9), half)
    _, low_finite = cq._window_extremes(finite.astype(float), half)
    k = slice(a - lo, b - lo)
    idx = np.arange(a, b)
    mask = finite[k] & (window[k] > cq.CRUISE_MIN_SPEED) & (high[k] - window[k] <= cq.CRUISE_BAND) \
        & (window[k] - low[k] <= cq.CRUISE_BAND) & (low_finite[k] > 0.5) & (idx >= half)
    if final:
        mask &= idx < avail - half
    return mask


class _Sum:
    """An exact sum of batch sums (math.fsum of numpy's per-batch sums)."""

    def __init__(self):
        self.parts: list[float] = []

    def add(self, values: np.ndarray) -> None:
        if values.size:
            self.parts.append(float(np.sum(values)))
            if len(self.parts) > 256:
                self.parts = [math.fsum(self.parts)]

    @property
    def value(self) -> float:
        return math.fsum(self.parts)


class _Spacing:
    """The median of np.diff(time) over the whole run, from a histogram of the spacings' exact values."""

    def __init__(self):
        self.counts: Counter = Counter()
        self.last = None
        self.first_rows = np.empty(0)

    def add(self, time: np.ndarray) -> None:
        if not time.size:
            return
        t = time if self.last is None else np.concatenate(([self.last], time))
        d = np.diff(t)
        if self.first_rows.size < 4096:
            self.first_rows = np.concatenate([self.first_rows, d])[:4096]
        values, counts = np.unique(d, return_counts=True)
        for v, c in zip(values.tolist(), counts.tolist()):
            self.counts[v] += c
        if len(self.counts) > 100_000:
            raise StreamMismatch("the step's spacings take too many values")
        self.last = float(time[-1])

    def estimate(self) -> float:
        return float(np.median(self.first_rows)) if self.first_rows.size else math.nan

    def median(self) -> float:
        """np.median of every spacing (the mean of the two middle ones for an even count)."""
        n = sum(self.counts.values())
        if not n:
            return math.nan
        if any(math.isnan(v) for v in self.counts):
            return math.nan
        wanted = [(n - 1) // 2, n // 2]
        out, seen = [], 0
        for v in sorted(self.counts):
            c = self.counts[v]
            while wanted and wanted[0] < seen + c:
                out.append(v)
                wanted.pop(0)
            seen += c
        return float(np.mean(np.array(out)))


class _Press:
    """The accelerator since the last release before the window (values, then folded into a zig-zag
    state and a maximum beyond FOLD_ROWS)."""

    def __init__(self):
        self.state = (1, None, 0)
        self.peak = -math.inf
        self.values: list[np.ndarray] = []
        self.held = 0

    def reset(self):
        self.__init__()

    def extend(self, acc: np.ndarray):
        if acc.size:
            self.values.append(acc)
            self.held += acc.size
            if self.held > FOLD_ROWS:
                joined = np.concatenate(self.values)
                self.state = cq.reversal_state(joined, self.state)
                self.peak = max(self.peak, float(np.max(joined)))
                self.values, self.held = [], 0

    def history(self, more: np.ndarray):
        """(zig-zag state, maximum) over the press history followed by `more`."""
        joined = np.concatenate(self.values + [more]) if self.values else more
        state = cq.reversal_state(joined, self.state)
        peak = max(self.peak, float(np.max(joined))) if joined.size else self.peak
        return state, peak


class StreamingSummary:
    """summarize(...) of hhbus_analysis.metrics over rows given batch by batch (module docstring)."""

    def __init__(self, *, cycle: str = "", strategy: str = "", mode: str = "", rate_hz: float = math.nan,
                 relief_pressure=None, control: bool = True):
        self.head = {"cycle": cycle, "strategy": strategy, "mode": mode, "rate_hz": float(rate_hz)}
        self.relief_pressure, self.control = relief_pressure, control
        self.buf = {name: np.empty(0) for name in COLUMNS}
        self.cum = {name: (np.zeros(1), np.zeros(1, dtype=np.int64)) for name in MEANS}  # c[base..avail], count
        self.base = self.avail = self.done = 0
        self.spacing = _Spacing()
        self.dt = None
        self.first_time = None
        self.last = {}
        self.max_pressure = -math.inf
        self.sums = {k: _Sum() for k in ("speed_abs", "speed_ref", "em_abs", "em_opt", "track_abs",
                                         "travel_motor", "travel_pump",
                                         *(f"ripple_m_{x}" for x in MEANS[:3]), *(f"ripple_sq_{x}" for x in MEANS[:3]))}
        self.counts = Counter()
        self.flip_gaps: Counter = Counter()
        self.alone = None  # (global index, accelerator?) of the last sample with one pedal alone
        self.press = _Press()
        self.launches: list[dict] = []
        self.mode_changes, self.mode_jerk, self.mode_last_change = 0, -math.inf, -math.inf  # mode_change_steps

    # -------------------------------------------------------------------------------- input
    def add(self, batch: dict) -> None:
        n = len(batch["time"])
        if not n:
            return
        for name in COLUMNS:
            self.buf[name] = np.concatenate([self.buf[name], np.asarray(batch[name], dtype=float)])
        for name in MEANS:
            x = np.asarray(batch[name], dtype=float)
            finite = np.isfinite(x)
            c, k = self.cum[name]
            c_new = np.cumsum(np.concatenate(([c[-1]], np.where(finite, x, 0.0))))[1:]
            k_new = np.cumsum(np.concatenate(([k[-1]], finite)))[1:]
            self.cum[name] = (np.concatenate([c, c_new]), np.concatenate([k, k_new]))
        t = np.asarray(batch["time"], dtype=float)
        if self.first_time is None:
            self.first_time = float(t[0])
        self.spacing.add(t)
        self.avail += n
        for name in ("time", "distance", "energy_electric", "energy_wheel_positive", "limit_violations", "energy_relief"):
            self.last[name] = batch[name][-1]
        self.max_pressure = max(self.max_pressure, float(np.max(batch["pressure"])))
        if self.dt is None and self.avail >= 2:
            dt = self.spacing.estimate()
            if not dt > 0:
                raise StreamMismatch(f"the first rows' step is {dt} s")
            self._set_windows(dt)
        if self.dt is not None:
            upto = self.avail - self.ahead
            if upto > self.done:
                self._process(self.done, upto, final=False)

    def _set_windows(self, dt: float) -> None:
        self.dt = dt
        self.windows = self._windows(dt)
        half_c, half_m, plateau, lmax, p2p = self.windows
        self.ahead = max(half_c, half_m, lmax + 1, p2p + 1) + 2
        self.behind = max(half_c, half_m) + 2
        self.flip_gap_max = 2 * int(math.ceil(cq.FLIP_DWELL_S / dt)) + 2

    @staticmethod
    def _windows(dt: float):
        h = cq._half
        return (h(cq.CRUISE_HALF_WINDOW, dt), h(cq.MEAN_WINDOW / 2.0, dt), max(1, h(cq.PLATEAU_S, dt)),
                h(cq.LAUNCH_MAX_S, dt), h(cq.LAUNCH_PRESSURE_WINDOW_S, dt))

    # ------------------------------------------------------------------------------ windows
    def _process(self, a: int, b: int, final: bool) -> None:
        """Every figure of rows [a, b) (global indices), the buffer holding [base, avail)."""
        driving = self._basic(a, b)
        if self.control:
            self._control_rows(a, b, final, driving)
        self.done = b
        self._drop(b - self.behind)

    def _basic(self, a: int, b: int) -> np.ndarray:
        """The run metrics' sums over rows [a, b); returns their driving mask."""
        col, sl = self.buf, slice(a - self.base, b - self.base)
        vs, rs = col["vehicle_speed"][sl], col["reference_speed"][sl]
        paired = np.isfinite(rs) & np.isfinite(vs)
        self.sums["speed_abs"].add(np.abs(vs[paired] - rs[paired]))
        self.sums["speed_ref"].add(rs[paired])
        self.counts["paired"] += int(np.count_nonzero(paired))
        w, w_opt = col["emotor_speed"][sl], col["optimal_emotor_speed"][sl]
        driving = cq.driving_mask(w_opt, col["tractive_torque"][sl], vs, col["valve_mode"][sl])
        self.sums["em_abs"].add(np.abs(w[driving] - w_opt[driving]))
        self.sums["em_opt"].add(w_opt[driving])
        self.counts["driving"] += int(np.count_nonzero(driving))
        return driving

    def _control_rows(self, a: int, b: int, final: bool, driving: np.ndarray) -> None:
        """The control-quality figures' part of rows [a, b)."""
        n_all = self.avail if final else None
        base = self.base
        col = self.buf
        # the valve-mode change jerk: rows [max(a, 1), b) against the row before each (kept: behind >= 2)
        lo = max(a, 1)
        if b > lo:
            sl_mode = slice(lo - 1 - base, b - base)
            changes, largest, self.mode_last_change = cq.mode_change_steps(
                col["time"][sl_mode], col["valve_mode"][sl_mode], col["vehicle_acceleration"][sl_mode],
                self.mode_last_change)
            self.mode_changes += changes
            self.mode_jerk = max(self.mode_jerk, largest)
        half_c, half_m, plateau_n, lmax, p2p_n = self.windows
        sl = slice(a - base, b - base)
        ref = col["reference_speed"]
        # steady cruise: the window's extremes over [k - half_c, k + half_c], inside the run
        cruise = cruise_rows(ref, base, self.avail, a, b, half_c, final)
        self.counts["cruise"] += int(np.count_nonzero(cruise))
        means = {name: self._moving_mean(name, a, b, half_m, n_all) for name in MEANS}
        for name in MEANS[:3]:
            x = col[name][sl]
            self.sums[f"ripple_m_{name}"].add(means[name][cruise])
            self.sums[f"ripple_sq_{name}"].add((x[cruise] - means[name][cruise]) ** 2)
        self.sums["track_abs"].add(np.abs(means["emotor_speed"] - means["optimal_emotor_speed"])[driving])
        # travel: |D(k+1) - D(k)| for k + 1 in [a, b)
        first = max(a, 1)
        for name, key in (("motor_displacement_fraction", "travel_motor"), ("pump_displacement_fraction", "travel_pump")):
            d = col[name][first - 1 - base:b - base]
            self.sums[key].add(np.abs(np.diff(d)))
        flow = col["relief_flow"][sl]
        self.counts["relief_open"] += int(np.count_nonzero(flow > 0.0))
        # pedal flips
        acc_all, brk_all = col["accelerator_pedal"], col["brake_pedal"]
        acc_on, brk_on = acc_all[sl] > cq.PEDAL_ON, brk_all[sl] > cq.PEDAL_ON
        alone = np.flatnonzero(acc_on ^ brk_on)
        if alone.size:
            which = acc_on[alone]
            at = alone + a
            if self.alone is not None:
                at = np.concatenate(([self.alone[0]], at))
                which = np.concatenate(([self.alone[1]], which))
            change = np.flatnonzero(which[1:] != which[:-1])
            gaps = at[change + 1] - at[change] - 1
            gaps = gaps[gaps <= self.flip_gap_max]  # (longer ones never count: no key per gap)
            for gap, c in zip(*np.unique(gaps, return_counts=True)):
                self.flip_gaps[int(gap)] += int(c)
            self.alone = (int(at[-1]), bool(which[-1]))
        self._launches(a, b, n_all, plateau_n, lmax, p2p_n)

    def _moving_mean(self, name, a, b, half, n_all):
        """moving_mean(x, dt)[a:b] from the run's cumulative sums (control_quality.moving_mean)."""
        c, count = self.cum[name]
        k = np.arange(a, b)
        lo = np.maximum(k - half, 0)
        hi = np.minimum(k + half + 1, n_all if n_all is not None else self.avail)
        lo, hi = lo - self.base, hi - self.base
        n = count[hi] - count[lo]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), math.nan)

    def _launches(self, a, b, n_all, plateau_n, lmax, p2p_n):
        base, col = self.base, self.buf
        v, acc, brk, p = col["vehicle_speed"], col["accelerator_pedal"], col["brake_pedal"], col["pressure"]
        end_all = n_all if n_all is not None else self.avail
        first = max(a, 1)
        s = slice(first - base, b - base)
        starts = np.flatnonzero((v[first - 1 - base:b - 1 - base] <= cq.STANDSTILL_SPEED) & (v[s] > cq.STANDSTILL_SPEED)
                                & (acc[s] > cq.PEDAL_ON)) + first
        if not starts.size:
            return
        released = (acc <= cq.PEDAL_ON) | (brk > cq.PEDAL_ON)
        for start in starts.tolist():
            j = start - base
            before = np.flatnonzero(released[:j])
            after = np.flatnonzero(released[j:min(start + lmax, end_all) - base])
            end = min(start + int(after[0]) if after.size else end_all, start + lmax, end_all)
            plateau_at, plateau = None, math.nan
            if end - start > plateau_n:
                windows = np.lib.stride_tricks.sliding_window_view(acc[j:end - base], plateau_n + 1)
                flat = np.flatnonzero(windows.max(axis=1) - windows.min(axis=1) <= 2 * cq.REVERSAL_HYSTERESIS)
                if flat.size:
                    plateau_at = start + int(flat[0])
                    plateau = float(np.mean(acc[plateau_at - base:plateau_at - base + plateau_n + 1]))
            stop = plateau_at if plateau_at is not None else end
            if before.size:  # the press inside the window
                press = int(before[-1]) + 1 + base
                history = acc[press - base:max(stop, press + 1) - base]
                count, peak = cq.reversals(history), float(np.max(history))
            else:  # the press before the window: its history so far, then the window's
                state, peak = self.press.history(acc[:stop - base])
                count = state[2]
            overshoot = max(0.0, peak - plateau) if plateau_at is not None else math.nan
            window = p[j:min(start + p2p_n + 1, end_all) - base]
            self.launches.append({"reversals": count, "overshoot": overshoot,
                                  "pressure_p2p": float(np.max(window) - np.min(window))})

    def _drop(self, upto: int) -> None:
        """Forget the rows before `upto` (the press history keeps what a launch may still need)."""
        if upto <= self.base:
            return
        cut = upto - self.base
        acc, brk = self.buf["accelerator_pedal"][:cut], self.buf["brake_pedal"][:cut]
        rel = np.flatnonzero((acc <= cq.PEDAL_ON) | (brk > cq.PEDAL_ON))
        if rel.size:
            self.press.reset()
            self.press.extend(acc[int(rel[-1]) + 1:].copy())
        else:
            self.press.extend(acc.copy())
        for name in COLUMNS:
            self.buf[name] = self.buf[name][cut:]
        for name in MEANS:
            c, k = self.cum[name]
            self.cum[name] = (c[cut:], k[cut:])
        self.base = upto

    # ------------------------------------------------------------------------------- output
    def result(self) -> dict:
        n = self.avail
        if self.dt is not None and n > self.done:
            self._process(self.done, n, final=True)
        elif self.dt is None and n > self.done:  # one row: no step, no control figures
            self._basic(self.done, n)
            self.done = n
        dt = self.spacing.median()
        control = {}
        if self.control and n >= 2 and dt > 0:
            if self._windows(dt) != self.windows:
                raise StreamMismatch(f"the run's step {dt} s gives other windows than the first rows' {self.dt} s")
            control = self._control(dt)
        last = self.last
        distance_m = float(last["distance"]) if n else 0.0
        e_el = float(last["energy_electric"]) / J_PER_KWH if n else 0.0
        e_wh = float(last["energy_wheel_positive"]) / J_PER_KWH if n else 0.0
        mean_ref = self.sums["speed_ref"].value / self.counts["paired"] if self.counts["paired"] else 0.0
        speed_error = (100.0 * (self.sums["speed_abs"].value / self.counts["paired"]) / mean_ref
                       if mean_ref > 0 else math.nan)
        nd = self.counts["driving"]
        em_error = (100.0 * (self.sums["em_abs"].value / nd) / (self.sums["em_opt"].value / nd)) if nd else math.nan
        out = {**self.head,
               "duration_s": float(last["time"] - self.first_time) if n else 0.0,
               "distance_km": distance_m / 1e3, "energy_electric_kwh": e_el, "energy_wheel_kwh": e_wh,
               "kwh_per_km": e_el / (distance_m / 1e3) if distance_m > 0 else math.nan,
               "speed_error_pct": speed_error, "em_speed_error_pct": em_error,
               "max_pressure_bar": self.max_pressure / BAR if n else 0.0,
               "limit_violations": int(last["limit_violations"]) if n else 0}
        out.update(control)
        return out

    def _control(self, dt: float) -> dict:
        nc = self.counts["cruise"]

        def ripple(name):
            if not nc:
                return math.nan
            mean = abs(self.sums[f"ripple_m_{name}"].value / nc)
            if not mean > 0.0:
                return math.nan
            return 100.0 * math.sqrt(self.sums[f"ripple_sq_{name}"].value / nc) / mean

        nd = self.counts["driving"]
        tracking = (100.0 * (self.sums["track_abs"].value / nd) / (self.sums["em_opt"].value / nd)) if nd else math.nan
        distance_m = float(self.last["distance"])

        def travel(key):
            return self.sums[key].value / (distance_m / 1e3) if distance_m > 0 and self.avail >= 2 else math.nan

        flips = sum(c for gap, c in self.flip_gaps.items() if gap * dt < cq.FLIP_DWELL_S - 1e-9)
        runs = self.launches
        out = {
            "cruise_s": float(nc) * dt,
            "em_speed_ripple_pct": ripple("emotor_speed"),
            "power_ripple_pct": ripple("emotor_electric_power"),
            "pressure_ripple_pct": ripple("pressure"),
            "em_speed_tracking_error_pct": tracking,
            "motor_displacement_travel_per_km": travel("travel_motor"),
            "pump_displacement_travel_per_km": travel("travel_pump"),
            "launches": len(runs),
            **cq._worst_median([r["reversals"] for r in runs], "launch_accelerator_reversals"),
            **cq._worst_median([r["overshoot"] for r in runs], "launch_accelerator_overshoot"),
            **cq._worst_median([r["pressure_p2p"] for r in runs], "launch_pressure_p2p_bar", BAR),
            "pedal_flips": int(flips),
            "valve_mode_changes": self.mode_changes,
            "mode_change_jerk_max_m_s3": self.mode_jerk / dt if self.mode_changes else math.nan,
            "relief_energy_j": float(self.last["energy_relief"]),
            "relief_open_s": float(self.counts["relief_open"]) * dt,
        }
        if self.relief_pressure is not None and self.relief_pressure > 0:
            out["relief_pressure_bar"] = float(self.relief_pressure) / BAR
            out["max_pressure_of_relief_pct"] = 100.0 * self.max_pressure / float(self.relief_pressure)
        return out


class CruiseFinder:
    """control_quality.cruise_window(time, reference_speed) over rows given batch by batch: the
    longest steady cruise's middle `seconds` (a slice of the rows), in bounded memory."""

    def __init__(self, seconds: float = cq.ZOOM_S):
        self.seconds = seconds
        self.spacing = _Spacing()
        self.ref = np.empty(0)
        self.base = self.avail = self.done = 0
        self.half = None
        self.run_start = None  # the cruise run under way (global index)
        self.best = None  # (first, end) of the longest so far (the first of equal lengths)

    def add(self, time, reference_speed) -> None:
        t = np.asarray(time, dtype=float)
        if not t.size:
            return
        self.spacing.add(t)
        self.ref = np.concatenate([self.ref, np.asarray(reference_speed, dtype=float)])
        self.avail += t.size
        if self.half is None and self.avail >= 2:
            self.dt0 = self.spacing.estimate()
            self.half = cq._half(cq.CRUISE_HALF_WINDOW, self.dt0) if self.dt0 > 0 else None
        if self.half is not None and self.avail - self.half - 1 > self.done:
            self._process(self.done, self.avail - self.half - 1, final=False)

    def _process(self, a, b, final):
        half, base = self.half, self.base
        mask = cruise_rows(self.ref, base, self.avail, a, b, half, final)
        prev = 1 if self.run_start is not None else 0
        d = np.diff(np.concatenate(([prev], mask.astype(np.int8))))
        events = sorted([(i, 1) for i in (np.flatnonzero(d == 1) + a).tolist()]
                        + [(i, -1) for i in (np.flatnonzero(d == -1) + a).tolist()])
        for i, kind in events:
            if kind == 1:
                self.run_start = i
            else:
                self._finish(self.run_start, i)
                self.run_start = None
        self.done = b
        cut = max(0, b - half - 1 - base)
        self.ref = self.ref[cut:]
        self.base += cut

    def _finish(self, first: int, end: int) -> None:
        if self.best is None or end - first > self.best[1] - self.best[0]:
            self.best = (first, end)

    def window(self) -> slice | None:
        dt = self.spacing.median()
        if not dt > 0 or self.half is None:
            return None
        if cq._half(cq.CRUISE_HALF_WINDOW, dt) != self.half:
            raise StreamMismatch("the run's step gives another cruise window than the first rows'")
        if self.avail > self.done:
            self._process(self.done, self.avail, final=True)
        if self.run_start is not None:
            self._finish(self.run_start, self.avail)
            self.run_start = None
        if self.best is None:
            return None
        first, end = self.best
        n = min(end - first, int(round(self.seconds / dt)) + 1)
        start = first + (end - first - n) // 2
        return slice(start, start + n)
