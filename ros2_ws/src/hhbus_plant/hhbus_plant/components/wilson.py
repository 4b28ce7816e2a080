"""Wilson's loss model of an axial-piston unit, once (thesis eq. 5.4-5.7; issue 25).

D is the unit's maximum displacement (m^3/rad) and x its displacement fraction; the losses are
referred to D, not x*D, so efficiency collapses at low displacement (DESIGN section 3):
    leakage   Q_s = C_s D dp / mu           = G dp                  (G = C_s D / mu)
    torque    T_l = C_v mu D |w| + C_f D dp + T_c = c_w |w| + c_p dp + T_c
`coefficients` reads a unit's parameters into its `WilsonUnit` record (G, c_w, c_p, T_c: the
model's parameters); the functions below are the model, njit-compiled for the kernels (the plant
step, the compiled loop) and called from Python on scalars; the `*_array` forms run the same
compiled functions over broadcast numpy arrays. `hhbus_plant.hydraulic_units` (the vectorised quasi-static API, the
maps), `hst`, `power_split`, both plants and the step kernel all use these: a change of the
leakage model is an edit of `leakage_flow` (and of `coefficients` for new parameters).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class WilsonUnit(NamedTuple):
    """One unit's loss coefficients (SI): what the model's functions take."""

    displacement: float            # D, m^3/rad (maximum)
    leakage_conductance: float     # G = C_s D / mu, m^3/(s*Pa)
    viscous_per_speed: float       # c_w = C_v mu D, N*m*s/rad
    friction_per_pressure: float   # c_p = C_f D, N*m/Pa
    constant: float                # T_c, N*m


def coefficients(unit) -> WilsonUnit:
    """The `WilsonUnit` of a `params.HydraulicUnitParameters` (C_s, C_v, C_f, T_c, mu, D)."""
    d, mu = float(unit.displacement), float(unit.oil_viscosity)
    return WilsonUnit(displacement=d, leakage_conductance=unit.slip_coefficient * d / mu,
                      viscous_per_speed=unit.viscous_coefficient * mu * d,
                      friction_per_pressure=unit.friction_coefficient * d, constant=float(unit.constant_torque_loss))


@njit(cache=True)
def leakage_flow(conductance, pressure):
    """Laminar slip Q_s = G dp (eq. 5.6, 5.7), none below zero pressure difference, m^3/s
    (`0.0 if dp <= 0 else dp`: numpy's maximum(dp, 0), signed zero and NaN included)."""
    return conductance * (0.0 if pressure <= 0.0 else pressure)


@njit(cache=True)
def torque_loss(viscous_per_speed, friction_per_pressure, constant, pressure, speed):
    """Viscous + Coulomb (pressure) + constant torque loss of a turning unit (eq. 5.4, 5.5), N*m."""
    return viscous_per_speed * abs(speed) + friction_per_pressure * (0.0 if pressure <= 0.0 else pressure) + constant


@njit(cache=True)
def motor_pressure_for_torque(displacement, viscous_per_speed, friction_per_pressure, constant,
                              hydraulic_torque, displacement_fraction, speed):
    """dp giving a motor's hydraulic torque M_m = x D dp - T_l (eq. 5.5 inverted; the thesis'
    sol_P_HM.m), Pa. Affine in dp, so exact: dp = (M_m + c_w |w| + T_c) / (x D - c_p); +inf where
    x D <= c_p (no pressure gives the torque); <= 0 for M_m <= -(losses)."""
    effective = displacement * displacement_fraction - friction_per_pressure
    if effective <= 0.0:
        return math.inf
    return (hydraulic_torque + viscous_per_speed * abs(speed) + constant) / effective


@njit(cache=True)
def efficiencies(displacement, conductance, viscous_per_speed, friction_per_pressure, constant,
                 pressure, displacement_fraction, speed, pumping):
    """(volumetric, mechanical) efficiency of the unit pumping (efficiency_HP.m: Q/Q_i, M_i/M) or
    motoring (efficiency_HM.m: Q_i/Q, M/M_i), each in [0, 1], 0 where no ideal flow or torque."""
    ideal_flow = speed * displacement_fraction * displacement
    ideal_torque = displacement_fraction * displacement * pressure
    leak = leakage_flow(conductance, pressure)
    loss = torque_loss(viscous_per_speed, friction_per_pressure, constant, pressure, speed)
    if pumping:
        volumetric = (ideal_flow - leak) / ideal_flow if ideal_flow > 0.0 else 0.0
        mechanical = ideal_torque / (ideal_torque + loss) if ideal_torque > 0.0 else 0.0
    else:
        volumetric = ideal_flow / (ideal_flow + leak) if ideal_flow > 0.0 else 0.0
        mechanical = (ideal_torque - loss) / ideal_torque if ideal_torque > 0.0 else 0.0
    # min(max(eta, 0.0), 1.0) each, as the built-ins keep ties (the first argument)
    volumetric = 0.0 if 0.0 > volumetric else volumetric
    mechanical = 0.0 if 0.0 > mechanical else mechanical
    return (1.0 if 1.0 < volumetric else volumetric), (1.0 if 1.0 < mechanical else mechanical)


_LINEARITY_POINTS = (1.0e5, 1.0e7, 4.0e7)   # Pa


def linear_conductance(conductance: float) -> float:
    """The leakage per Pa of `leakage_flow` (its value at 1 Pa: the coefficient itself for the
    model as written), m^3/(s*Pa), for the solvers that use the leakage's linearity in dp (the
    dynamic plant's line and valve-A node, the power split's closed-form e-motor speed). A
    `leakage_flow` that is not linear in dp is refused (ValueError), not approximated."""
    g = float(leakage_flow(conductance, 1.0))
    for p in _LINEARITY_POINTS:
        if not math.isclose(float(leakage_flow(conductance, p)), g * p, rel_tol=1e-12, abs_tol=0.0):
            raise ValueError("components.wilson.leakage_flow is not linear in the pressure: the dynamic plant's "
                             "line update (step_kernel._line_advance) and the power split's closed-form speed "
                             "need a solver for the new model")
    return g


# -- the scalar functions over numpy arrays (the vectorised API, hhbus_plant.hydraulic_units) ----------

@njit(cache=True)
def _leakage_loop(g, pressure, out):
    for k in range(out.size):
        out[k] = leakage_flow(g, pressure[k])


@njit(cache=True)
def _torque_loss_loop(cw, cp, tc, pressure, speed, out):
    for k in range(out.size):
        out[k] = torque_loss(cw, cp, tc, pressure[k], speed[k])


@njit(cache=True)
def _motor_pressure_loop(d, cw, cp, tc, torque, fraction, speed, out):
    for k in range(out.size):
        out[k] = motor_pressure_for_torque(d, cw, cp, tc, torque[k], fraction[k], speed[k])


@njit(cache=True)
def _efficiencies_loop(d, g, cw, cp, tc, pressure, fraction, speed, pumping, volumetric, mechanical):
    for k in range(volumetric.size):
        volumetric[k], mechanical[k] = efficiencies(d, g, cw, cp, tc, pressure[k], fraction[k], speed[k], pumping)


def _flat(*arrays):
    """The arrays broadcast, as contiguous 1-D float64 copies, and their common shape."""
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return [np.ascontiguousarray(a).ravel() for a in arrays], arrays[0].shape


def leakage_flow_array(unit: WilsonUnit, pressure) -> np.ndarray:
    """`leakage_flow` at every point of the array."""
    (pressure,), shape = _flat(pressure)
    out = np.empty(pressure.size)
    _leakage_loop(unit.leakage_conductance, pressure, out)
    return out.reshape(shape)


def torque_loss_array(unit: WilsonUnit, pressure, speed) -> np.ndarray:
    """`torque_loss` at every point of the broadcast arrays."""
    (pressure, speed), shape = _flat(pressure, speed)
    out = np.empty(pressure.size)
    _torque_loss_loop(unit.viscous_per_speed, unit.friction_per_pressure, unit.constant, pressure, speed, out)
    return out.reshape(shape)


def motor_pressure_for_torque_array(unit: WilsonUnit, hydraulic_torque, displacement_fraction, speed) -> np.ndarray:
    """`motor_pressure_for_torque` at every point of the broadcast arrays."""
    (torque, fraction, speed), shape = _flat(hydraulic_torque, displacement_fraction, speed)
    out = np.empty(torque.size)
    _motor_pressure_loop(unit.displacement, unit.viscous_per_speed, unit.friction_per_pressure, unit.constant,
                         torque, fraction, speed, out)
    return out.reshape(shape)


def efficiencies_array(unit: WilsonUnit, pressure, displacement_fraction, speed, pumping: bool):
    """`efficiencies` at every point of the broadcast arrays: (volumetric, mechanical) arrays."""
    (pressure, fraction, speed), shape = _flat(pressure, displacement_fraction, speed)
    volumetric, mechanical = np.empty(pressure.size), np.empty(pressure.size)
    _efficiencies_loop(unit.displacement, unit.leakage_conductance, unit.viscous_per_speed, unit.friction_per_pressure,
                       unit.constant, pressure, fraction, speed, bool(pumping), volumetric, mechanical)
    return volumetric.reshape(shape), mechanical.reshape(shape)


__all__ = ["WilsonUnit", "coefficients", "linear_conductance", "leakage_flow", "torque_loss", "motor_pressure_for_torque", "efficiencies",
           "leakage_flow_array", "torque_loss_array", "motor_pressure_for_torque_array", "efficiencies_array"]
