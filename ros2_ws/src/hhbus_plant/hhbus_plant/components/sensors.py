"""Sensor channels: what a bus can measure, through documented sensor models (issue 13).

Each channel: the true value -> first-order lag (time constant tau, exact at the plant step dt)
-> additive Gaussian noise (1 sigma, from one seeded numpy PCG64 generator: the same seed gives
the same run) -> quantisation to the channel's resolution (round to the nearest step). The two pulse encoders
time the period between pulses with a timer of f_timer: the speed 2 pi / (ppr T) with T rounded
to the timer's tick (a resolution that grows with the speed squared); below one pulse per
timeout they read 0.

| channel | sensor | resolution |
| --- | --- | --- |
| sensed_vehicle_speed | wheel tone-wheel encoder, pulse period timed | period to 1 / f_timer |
| sensed_motor_speed | motor speed pickup, pulse period timed | period to 1 / f_timer |
| sensed_emotor_speed | resolver, angle differentiated per sample | 2 pi / (2^bits dt) rad/s |
| sensed_pressure | pressure transducer, ADC | full scale / 2^bits Pa |
| sensed_*_displacement_fraction | swash-plate angle sensor | 1 / 2^bits |

`ideal` passes the true values through unchanged (the limit the tests compare against).
The models are `components.step_kernel`'s (`_sense`, `_sensed`: the one source, compiled): it reads
the channels from `kernel_table` and the generator's noise, drawn NOISE_BLOCK steps at a time.
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_plant.params import BusParameters

NOISE_BLOCK = 1000  # steps of noise drawn at once (one generator call instead of one per step)
CHANNELS = ("sensed_vehicle_speed", "sensed_motor_speed", "sensed_emotor_speed", "sensed_pressure",
            "sensed_motor_displacement_fraction", "sensed_pump_displacement_fraction")


def _resolution(count: float, span: float) -> float:
    return span / count if count > 0.0 else 0.0


class SensorSet:
    """The bus's sensors, sampled once per plant step dt."""

    def __init__(self, params: BusParameters, dt: float, seed: int | None = None):
        s = params.sensors
        self.ideal = s.ideal
        self.seed = s.seed if seed is None else int(seed)
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        r = params.vehicle.wheel_radius
        two_pi = 2.0 * math.pi
        lags = (s.speed_lag, s.speed_lag, s.speed_lag, s.pressure_lag, s.displacement_lag, s.displacement_lag)
        self._keep = tuple(math.exp(-dt / tau) if tau > 0.0 else 0.0 for tau in lags)
        self._noise = (0.0, 0.0, 0.0, s.pressure_noise_fraction * s.pressure_full_scale,
                       s.displacement_noise_fraction, s.displacement_noise_fraction)
        # encoders: (angle per pulse in m or rad, timer tick s, slowest readable speed)
        self._encoders = tuple(
            (span / ppr, 1.0 / s.encoder_timer_frequency, span / ppr / s.encoder_timeout) if ppr > 0 and s.encoder_timer_frequency > 0
            else None for ppr, span in ((s.wheel_encoder_pulses_per_rev, two_pi * r),
                                        (s.motor_encoder_pulses_per_rev, two_pi)))
        self._step = (0.0, 0.0,
                      _resolution(2.0**s.emotor_resolver_bits * dt, two_pi) if s.emotor_resolver_bits > 0 else 0.0,
                      _resolution(2.0**s.pressure_bits, s.pressure_full_scale) if s.pressure_bits > 0 else 0.0,
                      _resolution(2.0**s.displacement_bits, 1.0) if s.displacement_bits > 0 else 0.0,
                      _resolution(2.0**s.displacement_bits, 1.0) if s.displacement_bits > 0 else 0.0)
        self._range = ((0.0, math.inf), (0.0, math.inf), (0.0, math.inf), (0.0, s.pressure_full_scale),
                       (0.0, 1.0), (0.0, 1.0))
        # per channel, in CHANNELS order: (name, noise sigma, encoder or None, quantum, low, high)
        self._channels = tuple((name, self._noise[i], self._encoders[i] if i < 2 else None, self._step[i])
                               + self._range[i] for i, name in enumerate(CHANNELS))

    def kernel_table(self) -> np.ndarray:
        """The channels as `components.step_kernel.plant_step_kernel` reads them: one float64 row per
        channel (CHANNELS order), the columns step_kernel.SENSOR_COLUMNS (lag factor, noise sigma,
        encoder or not, its pulse angle, timer tick and slowest speed, quantum, low, high)."""
        rows = []
        for keep, (_, sigma, encoder, step, low, high) in zip(self._keep, self._channels):
            pulse, tick, slowest = encoder if encoder is not None else (0.0, 0.0, 0.0)
            rows.append((keep, sigma, 0.0 if encoder is None else 1.0, pulse, tick, slowest, step, low, high))
        return np.array(rows, dtype=np.float64)

    def restart(self) -> None:
        """The generator back at its seed (a plant's reset)."""
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
