"""A swash-plate displacement servo: second order with rate and position limits (issue 13).

    x'' = wn^2 (x_cmd - x) - 2 zeta wn x',   |x'| <= r_max,   x_min <= x <= 1

(Manring ch. 8: a valve-controlled servo piston with position feedback is second order to a good
approximation). The linear part is advanced with its exact discretisation over the substep h
(the 2x2 transition matrix, computed once), then the limits are applied: the velocity clipped to
the rate limit, the position held at its stops with the velocity zeroed there. Limits reached are
reported, never exceeded. `advance` is mirrored by `components.step_kernel` (`_servo`, the
compiled substep loop; tests/test_plant_kernel.py).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from hhbus_plant.params import ServoParameters


class DisplacementServo:
    """States: position x (displacement fraction, 1) and velocity v (1/s)."""

    def __init__(self, servo: ServoParameters, rate_limit: float, position_min: float,
                 position_max: float, h: float):
        wn, zeta = servo.natural_frequency, servo.damping_ratio
        self.natural_frequency, self.damping_ratio = wn, zeta
        self.rate_limit = float(rate_limit)
        self.position_min, self.position_max = float(position_min), float(position_max)
        self.h = float(h)
        # [x - x_cmd, v]' = A [x - x_cmd, v] for a held command: exact over h by its exponential
        phi = expm(np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]) * h)
        self._phi = tuple(float(v) for v in (phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1]))

    def advance(self, position: float, velocity: float, command: float) -> tuple[float, float, bool, bool]:
        """One substep towards `command`: (position, velocity, rate limited, at a stop)."""
        p00, p01, p10, p11 = self._phi
        error = position - command
        x = command + p00 * error + p01 * velocity
        v = p10 * error + p11 * velocity
        rate_limited = abs(v) > self.rate_limit or abs(x - position) > self.rate_limit * self.h
        if rate_limited:
            v = max(-self.rate_limit, min(self.rate_limit, v))
            step = self.rate_limit * self.h
            x = position + max(-step, min(step, x - position))
        at_stop = False
        if x < self.position_min:
            x, v, at_stop = self.position_min, 0.0, True
        elif x > self.position_max:
            x, v, at_stop = self.position_max, 0.0, True
        return x, v, rate_limited, at_stop
