"""A swash-plate displacement servo: second order with rate and position limits (issue 13).

    x'' = wn^2 (x_cmd - x) - 2 zeta wn x',   |x'| <= r_max,   x_min <= x <= 1

(Manring ch. 8: a valve-controlled servo piston with position feedback is second order to a good
approximation). The linear part is advanced with its exact discretisation over the substep h
(the 2x2 transition matrix, computed once), then the limits are applied: the velocity clipped to
the rate limit, the position held at its stops with the velocity zeroed there. Limits reached are
reported, never exceeded. The update is `components.step_kernel._servo` (the one source,
compiled); this module gives the servo's parameters as the record the kernel's constants are packed
from.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from hhbus_plant.params import ServoParameters


class ServoRecord(NamedTuple):
    """The servo's exact transition matrix over the substep h and its limits (the kernel's constants)."""

    phi00: float
    phi01: float
    phi10: float
    phi11: float
    rate_limit: float     # 1/s
    position_min: float   # displacement fraction
    position_max: float


def servo_record(servo: ServoParameters, rate_limit: float, position_min: float, position_max: float,
                 h: float) -> ServoRecord:
    """[x - x_cmd, v]' = A [x - x_cmd, v] for a held command, exact over h by its exponential."""
    wn, zeta = servo.natural_frequency, servo.damping_ratio
    phi = expm(np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]) * h)
    return ServoRecord(float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]), float(phi[1, 1]), float(rate_limit),
                       float(position_min), float(position_max))
