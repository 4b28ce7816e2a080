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
  look-ahead. The thesis gives no error rule, so its error input fires none: the pedal is the
  table's feed-forward of the reference acceleration and speed.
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
from hhbus_common.errors import ArgumentError
from hhbus_common.signals import CycleReferenceSample, DriverCommandSample, PlantStateSample, measured

KMH_PER_MPS = 3.6
V_FLOOR = 2.0  # m/s, denominator floor of the error (eq. 7.1 at standstill)
LOOKAHEAD = 0.3  # s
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
                 error_form="reference"):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"driver step dt = {dt!r} s must be positive")
        names = tuple(system.input_names)
        if names != ("acceleration", "velocity", "error") or len(system.outputs) != 1:
            raise ValueError(f"{system.source}: driver system needs inputs (acceleration, velocity, error) "
                             f"and one output, got inputs {names}")
        if error_form not in ERROR_FORMS:
            raise ValueError(f"driver error_form {error_form!r} is not one of {ERROR_FORMS}")
        self.dt, self.system, self.error_form = float(dt), system, error_form
        self.v_floor, self.lookahead, self.tau, self.brake_gain = v_floor, lookahead, tau, brake_gain
        self._alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-self.dt / tau)
        self._inputs = np.empty(3)  # the fuzzy system's input vector, filled per step (no allocation)
        self.reset()

    def reset(self) -> None:
        self._u = 0.0

    def fuzzy_pedal(self, acceleration: float, speed_kmh: float, error: float) -> float:
        """The system's crisp signed pedal for one input vector (inputs clipped to the universes)."""
        inputs = self._inputs
        inputs[0], inputs[1], inputs[2] = acceleration, speed_kmh, error
        return float(self.system.evaluate(inputs)[0])

    def command(self, reference: CycleReferenceSample, state: PlantStateSample) -> DriverCommandSample:
        v_ref = max(_finite(reference.reference_speed), 0.0)
        a_ref = _finite(reference.reference_acceleration)
        v = max(_finite(measured(state, "vehicle_speed")), 0.0)
        target = max(v_ref + a_ref * self.lookahead, 0.0)
        error = (v - target) / max(v_ref if self.error_form == "reference" else v, self.v_floor)
        u = self.fuzzy_pedal(a_ref, v_ref * KMH_PER_MPS, error)
        self._u += self._alpha * (u - self._u)
        u = min(max(self._u, -1.0), 1.0)
        accelerator = max(u, 0.0)
        brake = min(self.brake_gain * max(-u, 0.0), 1.0)
        return DriverCommandSample(step=reference.step, accelerator_pedal=accelerator, brake_pedal=brake,
                                   pedal_compression=u)


THESIS_DRIVER_FIS = "driver_thesis.fis"  # beside driver.fis in the data directory


def make_driver(params: BusParameters, dt: float, data=None, fis_path=None, variant: str = "ours",
                **options) -> FuzzyDriver:
    """The fuzzy driver reading driver.fis (variant ``ours``) or driver_thesis.fis (``thesis``: eq. 7.1
    error, no look-ahead) of `data` (a DataDirectory or path; default: the directory `params` came
    from), or `fis_path`; options: see FuzzyDriver."""
    from hhbus_common.data_directory import DataDirectory
    from hhbus_fuzzy.fis import read_fis

    if variant not in DRIVER_VARIANTS:
        raise ArgumentError(f"unknown driver {variant!r} (choose from {', '.join(DRIVER_VARIANTS)})")
    if fis_path is None:
        fis_path = DataDirectory.resolve(data if data is not None else params.source_directory, check=False).driver_fis
        if variant == "thesis":
            fis_path = Path(fis_path).with_name(THESIS_DRIVER_FIS)
    if variant == "thesis":
        options.setdefault("error_form", "actual")
        options.setdefault("lookahead", 0.0)
    system = read_fis(Path(fis_path))
    # warm-up: the engine's first evaluation builds its caches; do it now, not in the first
    # realtime period
    system.evaluate([0.5 * (v.lo + v.hi) for v in system.inputs])
    return FuzzyDriver(dt, system, **options)


__all__ = ["FuzzyDriver", "make_driver", "V_FLOOR", "DRIVER_VARIANTS"]
