"""REMY HVH 250 e-motor: torque/power/speed envelope and loss-model efficiency (EM_eff.m). Vectorised."""
from __future__ import annotations

import numpy as np

from hhbus_plant.params import EMotorParameters


def max_torque(emotor: EMotorParameters, speed):
    """Envelope: max torque up to base speed, constant power above, zero beyond max speed (N*m).
    A float speed takes `scalar_max_torque` (the same formula on floats, the same bits)."""
    if isinstance(speed, float):
        return scalar_max_torque(emotor, speed)
    speed = np.abs(np.asarray(speed, dtype=float))
    with np.errstate(divide="ignore"):
        torque = np.minimum(emotor.max_torque, emotor.max_power / np.maximum(speed, 1e-9))
    return np.where(speed <= emotor.max_speed * (1 + 1e-9), torque, 0.0)


def scalar_max_torque(emotor: EMotorParameters, speed: float) -> float:
    """`max_torque` at one speed in plain floats (the plants' scalar paths; 0 at NaN as there)."""
    speed = abs(speed)
    torque = emotor.max_power / (speed if speed > 1e-9 else 1e-9)
    if not torque < emotor.max_torque:
        torque = emotor.max_torque
    return torque if speed <= emotor.max_speed * (1 + 1e-9) else 0.0


def power_loss(emotor: EMotorParameters, torque, speed):
    """Machine + inverter losses k_cu T^2 + k_fe |w|^1.5 + k_w |w|^3 + P_0 (W), motoring or generating."""
    torque = np.asarray(torque, dtype=float)
    speed = np.abs(np.asarray(speed, dtype=float))
    return (emotor.copper_loss_coefficient * torque**2 + emotor.iron_loss_coefficient * speed**1.5
            + emotor.windage_loss_coefficient * speed**3 + emotor.constant_loss)


def electric_power(emotor: EMotorParameters, torque, speed):
    """Battery-side power T w + P_loss (W): positive motoring, negative generating."""
    return np.asarray(torque, dtype=float) * np.asarray(speed, dtype=float) + power_loss(emotor, torque, speed)


def efficiency(emotor: EMotorParameters, torque, speed):
    """Efficiency (0..1): T w / P_e motoring, P_e / (T w) generating, 0 where no mechanical power
    flows (efficiency_EM.m, which gives 0-100 %)."""
    torque = np.asarray(torque, dtype=float)
    speed = np.asarray(speed, dtype=float)
    mechanical = torque * speed
    electric = electric_power(emotor, torque, speed)
    with np.errstate(divide="ignore", invalid="ignore"):
        motoring = np.where(electric > 0, mechanical / electric, 0.0)
        generating = np.where(mechanical < 0, electric / mechanical, 0.0)
    eta = np.where(mechanical > 0, motoring, np.where(mechanical < 0, generating, 0.0))
    return np.clip(eta, 0.0, 1.0)
