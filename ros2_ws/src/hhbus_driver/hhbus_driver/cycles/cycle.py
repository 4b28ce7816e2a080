"""The driving-cycle type: `DrivingCycle`, a speed trace on a fixed time step from t = 0 with the
reference acceleration and the road grade at every sample (SI: s, m/s, m/s^2, rad), and the one
routine that puts a trace onto a fixed step (`resample_onto_step`), used by `DrivingCycle.resample`
and by the CSV reader for non-uniform files.

Acceleration convention: central differences of the sampled speed,
``a[k] = (v[k+1] - v[k-1]) / (2 dt)``, one-sided differences at the first and last sample
(``numpy.gradient``). It is second-order accurate, symmetric in time, and at the ends gives
the slope of the first/last interval (a cycle that starts from rest gets the initial
acceleration of the launch, not zero). Acceleration is always recomputed from speed after
resampling, so statistics such as ``max_acceleration`` depend slightly on ``dt``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from hhbus_common.errors import CycleError
from hhbus_common.signals import CycleReferenceSample

KMH = 1.0 / 3.6  # m/s per km/h
MPH = 0.44704  # m/s per mph (exact)
# m/s: a data sanity limit well above any bus (issue 13); the bus's own top speed (~75 km/h, HST-
# limited) is the plant's business (governor, flagged) and the sizing's (`size` fails the check)
DEFAULT_MAX_SPEED = 150.0 * KMH
DT_MAX = 10.0  # s
MAX_SAMPLES = 5_000_000  # 100 Hz for ~14 h; guards memory against absurd durations
STOP_SPEED = 0.1  # m/s: below this the bus counts as standing still (describe())


def _readonly(values: np.ndarray) -> np.ndarray:
    array = np.array(values, dtype=float, copy=True)
    array.flags.writeable = False
    return array


def central_acceleration(speed: np.ndarray, dt: float) -> np.ndarray:
    """Central differences inside, one-sided at the ends (see the module docstring)."""
    return np.gradient(speed, dt, edge_order=1)


def check_dt(dt: object, what: str = "dt") -> float:
    """dt as a float in (0, DT_MAX] s, or CycleError naming `what`."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
        raise CycleError(f"argument {what}={dt!r}: must be a number of seconds in (0, {DT_MAX:g}]")
    value = float(dt)
    if not math.isfinite(value) or value <= 0.0 or value > DT_MAX:
        raise CycleError(f"argument {what}={value!r} s is out of range: must be in (0, {DT_MAX:g}] s")
    return value


def check_max_speed(max_speed: object) -> float:
    """max_speed as a positive finite float (m/s), or CycleError."""
    if isinstance(max_speed, bool) or not isinstance(max_speed, (int, float, np.integer, np.floating)):
        raise CycleError(f"argument max_speed={max_speed!r}: must be a speed in m/s")
    value = float(max_speed)
    if not math.isfinite(value) or value <= 0.0:
        raise CycleError(f"argument max_speed={value!r} m/s: must be a positive, finite speed in m/s")
    return value


def step_grid(duration: float, dt: float, what: str) -> np.ndarray:
    """k * dt from 0 covering `duration` (at least 2 samples): if the duration is not a multiple of
    dt the last sample lies up to dt beyond the end. CycleError naming `what` beyond MAX_SAMPLES."""
    steps = math.ceil(duration / dt - 1e-9)
    if steps + 1 > MAX_SAMPLES:
        raise CycleError(f"{what}: {duration:g} s at dt = {dt:g} s would need {steps + 1} samples "
                         f"(limit {MAX_SAMPLES})")
    return np.arange(max(steps, 1) + 1) * dt


def resample_onto_step(time: np.ndarray, speed: np.ndarray, grade: np.ndarray, dt: float,
                       what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time, speed, grade) on `step_grid(time[-1], dt)` by linear interpolation of speed and grade
    (time from 0, increasing); past the end the last speed and grade hold; speed clipped at 0."""
    grid = step_grid(float(time[-1]), dt, what)
    return grid, np.maximum(np.interp(grid, time, speed), 0.0), np.interp(grid, time, grade)


@dataclass(frozen=True, eq=False)
class DrivingCycle:
    """A speed trace on a fixed step from t = 0 (SI: s, m/s, m/s^2, rad); arrays are read-only."""

    name: str
    source: str
    time: np.ndarray  # s, time[k] = k * dt
    speed: np.ndarray  # m/s, >= 0
    acceleration: np.ndarray  # m/s^2, central differences of speed
    grade: np.ndarray  # rad, positive uphill
    dt: float  # s
    _stats: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    # (speed, acceleration, grade) as lists of floats, made at the first `reference` (issue 15: no
    # numpy scalar per step)
    _samples: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        where = f"DrivingCycle {self.name!r}"
        dt = check_dt(self.dt, f"dt of {where}")
        arrays = {}
        for key in ("time", "speed", "acceleration", "grade"):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.ndim != 1:
                raise CycleError(f"{where}: {key} must be a 1-D array, got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise CycleError(f"{where}: {key} contains NaN or infinity")
            arrays[key] = value
        n = arrays["time"].size
        if n < 2:
            raise CycleError(f"{where}: needs at least 2 samples, got {n}")
        for key, value in arrays.items():
            if value.size != n:
                raise CycleError(f"{where}: {key} has {value.size} samples, time has {n}")
        if not np.allclose(arrays["time"], np.arange(n) * dt, rtol=0.0, atol=1e-6 * max(dt, 1.0) + 1e-9 * n * dt):
            raise CycleError(f"{where}: time must be k * dt from 0 with dt = {dt:g} s")
        if np.any(arrays["speed"] < 0.0):
            raise CycleError(f"{where}: speed must not be negative")
        object.__setattr__(self, "dt", dt)
        for key, value in arrays.items():
            object.__setattr__(self, key, _readonly(value))

    @classmethod
    def from_speed(cls, name: str, source: str, speed: Sequence[float], dt: float,
                   grade: Sequence[float] | None = None) -> "DrivingCycle":
        """Build a cycle from speed samples (m/s) on step dt; acceleration by central differences."""
        dt = check_dt(dt)
        v = np.asarray(speed, dtype=float)
        if v.ndim != 1 or v.size < 2:
            raise CycleError(f"DrivingCycle {name!r}: speed needs at least 2 samples in a 1-D array")
        if not np.all(np.isfinite(v)):
            raise CycleError(f"DrivingCycle {name!r}: speed contains NaN or infinity")
        g = np.zeros_like(v) if grade is None else np.asarray(grade, dtype=float)
        return cls(name=name, source=source, time=np.arange(v.size) * dt, speed=v,
                   acceleration=central_acceleration(v, dt), grade=g, dt=dt)

    def __repr__(self) -> str:
        return (f"DrivingCycle(name={self.name!r}, samples={len(self)}, dt={self.dt:g} s, "
                f"duration={self.duration:g} s, distance={self.distance:.0f} m)")

    def __len__(self) -> int:
        return int(self.time.size)

    def reference(self, k: int) -> CycleReferenceSample:
        """Sample k as the cycle reference of step k (`finished` on the last sample)."""
        n = len(self)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < n:
            raise IndexError(f"step {k!r} is outside cycle {self.name!r} (0..{n - 1})")
        k = int(k)
        if not self._samples:
            self._samples.extend((self.speed.tolist(), self.acceleration.tolist(), self.grade.tolist()))
        speed, acceleration, grade = self._samples
        return CycleReferenceSample(step=k, reference_speed=speed[k], reference_acceleration=acceleration[k],
                                    road_grade=grade[k], finished=k == n - 1)

    @property
    def duration(self) -> float:
        """Duration in s (time of the last sample)."""
        return float(self.time[-1])

    @property
    def distance(self) -> float:
        """Distance in m, trapezoidal integral of speed."""
        return float(np.trapezoid(self.speed, dx=self.dt))

    def head(self, duration_s: float) -> "DrivingCycle":
        """The first ``duration_s`` seconds (samples unchanged; 0, less, or the whole duration or
        more: the cycle itself)."""
        if duration_s <= 0:
            return self
        n = min(len(self), int(math.floor(duration_s / self.dt + 1e-9)) + 1)
        if n >= len(self):
            return self
        return DrivingCycle(name=self.name, source=self.source, time=self.time[:n], speed=self.speed[:n],
                            acceleration=self.acceleration[:n], grade=self.grade[:n], dt=self.dt)

    def resample(self, dt: float) -> "DrivingCycle":
        """Linear interpolation of speed and grade onto a new step dt (s); acceleration recomputed.

        The new grid k*dt covers the whole cycle: if the duration is not a multiple of dt the
        last sample lies up to dt beyond the end, holding the last speed and grade.
        """
        dt = check_dt(dt)
        time, speed, grade = resample_onto_step(self.time, self.speed, self.grade, dt,
                                                f"argument dt={dt:g} s: cycle {self.name!r}")
        base = re.sub(r"; resampled \(linear\) to dt = [^;]*$", "", self.source)
        source = f"{base}; resampled (linear) to dt = {dt:g} s"
        return DrivingCycle(name=self.name, source=source, time=time, speed=speed,
                            acceleration=central_acceleration(speed, dt), grade=grade, dt=dt)

    def describe(self) -> dict:
        """Statistics: duration, distance, speeds, extreme accelerations, stops, idle fraction.

        Standing still means speed < STOP_SPEED (0.1 m/s); `stops` counts the times the bus
        comes to rest after moving (an idle start does not count). `max_deceleration` is a
        positive magnitude. Mean speed = distance / duration; mean running speed is the mean
        over moving samples.
        """
        if not self._stats:
            v = self.speed
            moving = v >= STOP_SPEED
            stops = int(np.count_nonzero(moving[:-1] & ~moving[1:]))
            distance_km = self.distance / 1000.0
            stats = {
                "name": self.name,
                "dt_s": self.dt,
                "duration_s": self.duration,
                "distance_km": distance_km,
                "max_speed_kmh": float(v.max()) * 3.6,
                "mean_speed_kmh": (self.distance / self.duration) * 3.6,
                "mean_running_speed_kmh": float(v[moving].mean()) * 3.6 if moving.any() else 0.0,
                "max_acceleration": max(float(self.acceleration.max()), 0.0),
                "max_deceleration": max(-float(self.acceleration.min()), 0.0),
                "stops": stops,
                "stops_per_km": stops / distance_km if distance_km > 0 else 0.0,
                "idle_fraction": float(np.count_nonzero(~moving)) / v.size,
                "max_grade_pct": float(np.tan(self.grade.max())) * 100.0,
                "min_grade_pct": float(np.tan(self.grade.min())) * 100.0,
            }
            self._stats.update(stats)
        return dict(self._stats)

