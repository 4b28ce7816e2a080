"""The fuzzy driver response model (thesis section 7.3, figs 7.7-7.12, eq. 7.1).

One Mamdani system (maps/driver.fis, MATLAB .fis) with inputs
  acceleration  the reference acceleration of the cycle sample (m/s^2),
  velocity      the reference velocity of the cycle sample, in km/h (the thesis figures' unit;
                converted here at the boundary),
  error         eq. 7.1 made safe at standstill:
                e = (v - v_target) / max(v_ref, v_floor), v_floor = 2 m/s,
                with v_target = v_ref + a_ref * t_lookahead (the driver looks at the road ahead:
                the speed the cycle asks for t_lookahead later, from the sample's own speed and
                acceleration),
and output the signed pedal compression u in [-1, 1] (the universe runs to 1.5: above 1 only the
AccFull shoulder, so the whole pedal is reachable; u is clipped to [-1, 1]).

Two variants (`make_driver(..., variant=)`):
- ``ours`` (default, maps/driver.fis): fig 7.11 plus our error rules, the error above, the look-ahead;
- ``thesis`` (maps/driver_thesis.fis): fig 7.11's rules alone, the error of eq. 7.1 as printed,
  e = (v - v_ref) / max(v, v_floor) (divided by the ACTUAL speed, floored at standstill), no
  look-ahead, no preview, no pedal dwell. The thesis gives no error rule, so its error input fires
  none: the pedal is the table's feed-forward of the reference acceleration and speed.
Ours (issue 24, docs/driver.md "Launches and stops"): the acceleration input is the acceleration the
driver asks for, a_ref + g sin(alpha) - K_e e (the grade it sees, ERROR_ACCELERATION), so fig 7.11's
table, monotonic in the
acceleration, closes small speed errors with the pedal map's own gain; the error rules act on large
errors only, each where the reference's acceleration allows that pedal; a pedal reversal waits
until both pedals have been released PEDAL_DWELL s (the foot moving across).
The driver sees the bus's speed through its wheel-speed sensor (`hhbus_common.signals.measured`). u is smoothed by a first-order lag
(time constant tau, a human foot; deterministic), then split: accelerator = max(u, 0),
brake = brake_gain * max(-u, 0), clipped to [0, 1]; never both pressed. Nothing but the fuzzy
system's output sets the pedals (no hidden controller). docs/driver.md gives the design.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hhbus_plant.params import BusParameters
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError
from hhbus_common.signals import CycleReferenceSample, DriverCommandSample, PlantStateSample, measured
from hhbus_driver import kernels

KMH_PER_MPS = 3.6
V_FLOOR = 2.0  # m/s, denominator floor of the error (eq. 7.1 at standstill)
LOOKAHEAD = 0.2  # s
GRAVITY = 9.81  # m/s^2: the grade's acceleration the driver adds (g sin alpha; 0: the flat-road pedal of fig 7.5)
ERROR_ACCELERATION = 10.0  # m/s^2 per unit relative speed error: the acceleration the driver adds (issue 24; 0: none)
PEDAL_DWELL = 0.3  # s, both pedals released at least this long before a reversal (foot transfer time)
TAU = 0.1  # s, pedal lag
BRAKE_GAIN = 1.0
DRIVER_VARIANTS = ("ours", "thesis")
ERROR_FORMS = ("reference", "actual")  # error normalised by max(v_ref, floor) (ours) | max(v, floor) (eq. 7.1)


def _finite(x, fallback=0.0):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return fallback
    return x if math.isfinite(x) else fallback


class FuzzyDriver:
    """Fuzzy driver; `command(reference_k, state_k)` -> pedals of step k (deterministic)."""

    def __init__(self, dt: float, system, v_floor=V_FLOOR, lookahead=LOOKAHEAD, tau=TAU, brake_gain=BRAKE_GAIN,
                 error_form="reference", error_acceleration=ERROR_ACCELERATION, pedal_dwell=PEDAL_DWELL,
                 gravity=GRAVITY):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"driver step dt = {dt!r} s must be positive")
        names = tuple(system.input_names)
        if names != ("acceleration", "velocity", "error") or len(system.outputs) != 1:
            raise ValueError(f"{system.source}: driver system needs inputs (acceleration, velocity, error) "
                             f"and one output, got inputs {names}")
        if error_form not in ERROR_FORMS:
            raise ValueError(f"driver error_form {error_form!r} is not one of {ERROR_FORMS}")
        self.dt, self.system, self.error_form = float(dt), system, error_form
        for name, value in (("error_acceleration", error_acceleration), ("pedal_dwell", pedal_dwell),
                            ("gravity", gravity)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"driver {name} = {value!r} must be finite and >= 0")
        self.v_floor, self.lookahead, self.tau, self.brake_gain = v_floor, lookahead, tau, brake_gain
        self.error_acceleration, self.pedal_dwell = float(error_acceleration), float(pedal_dwell)
        self.gravity = float(gravity)
        self._alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-self.dt / tau)
        self._inputs = np.empty(3)  # the fuzzy system's input vector, filled per step (no allocation)
        self.reset()

    def reset(self) -> None:
        self._u = 0.0
        self._side = 0.0          # the pedal last pressed: 1 accelerator, -1 brake, 0 none yet
        self._released_for = 0.0  # s both pedals have been released

    def warm_up(self) -> None:
        """The fuzzy system's kernels loaded now (FuzzySystem.warm_up; the driver node at configure)."""
        self.system.warm_up()

    def fuzzy_pedal(self, acceleration: float, speed_kmh: float, error: float) -> float:
        """The system's crisp signed pedal for one input vector (inputs clipped to the universes)."""
        inputs = self._inputs
        inputs[0], inputs[1], inputs[2] = acceleration, speed_kmh, error
        return float(self.system.evaluate(inputs)[0])

    def command(self, reference: CycleReferenceSample, state: PlantStateSample) -> DriverCommandSample:
        acceleration, speed_kmh, error = kernels.driver_inputs(
            _finite(reference.reference_speed), _finite(reference.reference_acceleration),
            _finite(measured(state, "vehicle_speed")), self.lookahead, self.v_floor, self.error_form == "actual",
            self.error_acceleration, self.gravity, _finite(reference.road_grade))
        u = self.fuzzy_pedal(acceleration, speed_kmh, error)
        accelerator, brake, u, self._u, self._side, self._released_for = kernels.driver_pedals(
            u, self._u, self._alpha, self.brake_gain, self.pedal_dwell, self._side, self._released_for, self.dt)
        return DriverCommandSample(step=reference.step, accelerator_pedal=accelerator, brake_pedal=brake,
                                   pedal_compression=u)


THESIS_DRIVER_FIS = "driver_thesis.fis"  # beside driver.fis in the data directory


def make_driver(params: BusParameters, dt: float, data=None, fis_path=None, variant: str = "ours",
                **options) -> FuzzyDriver:
    """The fuzzy driver reading driver.fis (variant ``ours``) or driver_thesis.fis (``thesis``: eq. 7.1
    error, no look-ahead) of `data` (a DataDirectory or path; default: the directory `params` came
    from), or `fis_path`; options: see FuzzyDriver."""
    # deferred: the fuzzy engine (hhbus_fuzzy, 15-20 ms) loads when a driver is built, not at the start
    # of ./hhbus run, whose launcher imports this module through the driver registry
    from hhbus_fuzzy.fis import read_fis_cached

    if variant not in DRIVER_VARIANTS:
        raise ArgumentError(f"unknown driver {variant!r} (choose from {', '.join(DRIVER_VARIANTS)})")
    if fis_path is None:
        fis_path = DataDirectory.resolve(data if data is not None else params.source_directory, check=False).driver_fis
        if variant == "thesis":
            fis_path = Path(fis_path).with_name(THESIS_DRIVER_FIS)
    if variant == "thesis":  # section 7.3 as published: no look-ahead, preview or pedal dwell
        options.setdefault("error_form", "actual")
        options.setdefault("lookahead", 0.0)
        options.setdefault("error_acceleration", 0.0)
        options.setdefault("gravity", 0.0)
        options.setdefault("pedal_dwell", 0.0)
    # read once per process while the file is unchanged (its kernels load at the first evaluation)
    system = read_fis_cached(Path(fis_path))
    return FuzzyDriver(dt, system, **options)


__all__ = ["FuzzyDriver", "make_driver", "V_FLOOR", "DRIVER_VARIANTS"]
