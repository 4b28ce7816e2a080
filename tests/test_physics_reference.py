"""The dynamic plant's physics against references that are not copies of it (issue 25).

The kernel (components.step_kernel, the one source of the step) against:
(a) closed forms: the displacement servo's second-order step response (exact discretisation:
    to rounding), the line's pressure behind closed units decaying through its leakage, and
    through relief and leakage from above the cracking pressure (exact piecewise exponentials: to
    rounding), the rotor spinning down under the pump's viscous and constant losses (explicit in
    the load: first order, within the bound of the scheme's error, and halving the substep halves it);
(b) itself at half the substep: a closed loop of sort1 (60 s) moves its electric and wheel energy by
    less than 1e-4 relative from a 1 ms to a 0.5 ms substep (measured 1.2e-5 and 2.2e-5);
(c) scipy's Radau (rtol 1e-9) integrating the same ODEs: a line pressure transient through the
    relief, a servo step with and without its rate limit, and the inverter-rotor-line transient
    of an accelerator step with the bus held by its brakes.
The energy balance and the stiff limit are test_energy_balance.py's, test_dynamic_plant.py's and
test_dynamic_regeneration.py's. No ROS.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hhbus_common.signals import VALVE_MODE_DRIVE
from hhbus_plant import emotor as em
from hhbus_plant.components import step_kernel as k
from hhbus_plant.components.step_kernel import N_OUT, WORK_ROWS
from hhbus_plant.components.wilson import torque_loss
from hhbus_plant.dynamic_plant import DynamicPlant
from hhbus_plant.params import load_parameters

DT = 0.01


@pytest.fixture(scope="module")
def params():
    p = load_parameters()
    return replace(p, sensors=replace(p.sensors, ideal=True))


@pytest.fixture(scope="module")
def plant(params):
    return DynamicPlant(params, DT)


def _servo_closed_form(wn, zeta, x0, command, t):
    """x(t), v(t) of x'' = wn^2 (command - x) - 2 zeta wn x' from rest at x0 (zeta < 1)."""
    root = math.sqrt(1.0 - zeta * zeta)
    wd, decay = wn * root, math.exp(-zeta * wn * t)
    e0 = x0 - command
    x = command + e0 * decay * (math.cos(wd * t) + zeta / root * math.sin(wd * t))
    v = -e0 * wn / root * decay * math.sin(wd * t)
    return x, v


# -- (a) closed forms ---------------------------------------------------------------------------------

def test_servo_step_is_the_second_order_closed_form(params, plant):
    """A step small enough to stay below the rate limit: the exact discretisation follows the
    closed form to rounding (1e-12 over 1000 substeps), both servos."""
    c, h = plant._constants, plant.h
    for base, servo in ((k.C_PUMP_PHI00, params.dynamics.pump_servo), (k.C_MOTOR_PHI00, params.dynamics.motor_servo)):
        x, v, command = 1.0, 0.0, 0.97
        for i in range(1, 1001):
            x, v = k._servo(c, base, x, v, command)
            want_x, want_v = _servo_closed_form(servo.natural_frequency, servo.damping_ratio, 1.0, command, i * h)
            assert abs(x - want_x) < 1e-12 and abs(v - want_v) < 1e-10, (i, x, want_x, v, want_v)
        assert abs(v) < params.transmission.displacement_rate_limit


def test_line_pressure_decays_through_its_leakage_and_relief_as_the_closed_form(plant):
    """Both units at rest (no ideal flow): C dp/dt = -G p below the cracking pressure, and -G p -
    K_r (p - p_c) above it, so p falls exponentially, with the faster rate until p_c; the energy
    the line loses is what the leakage and the relief dissipate."""
    c, h, line = plant._constants, plant.h, plant.line
    cap, g, k_r, p_c = line.capacitance, line.leakage_conductance, line.relief_conductance, line.cracking_pressure
    # below the relief: p0 exp(-G t / C)
    p = p0 = 0.8 * p_c
    lost = 0.0
    for i in range(1, 3001):
        p, _, relief_flow, leakage, relief = k._line_advance(c, p, 0.0, h)
        lost += leakage + relief
        assert p == pytest.approx(p0 * math.exp(-g * i * h / cap), rel=1e-11) and relief_flow == 0.0
    assert lost == pytest.approx(0.5 * cap * (p0 * p0 - p * p), rel=1e-10)
    # from above the cracking pressure: towards p_inf = K_r p_c / (G + K_r) until p_c, then leakage alone
    p = p0 = p_c * 1.05
    b = g + k_r
    p_inf = k_r * p_c / b
    t_crack = cap / b * math.log((p0 - p_inf) / (p_c - p_inf))
    lost = 0.0
    for i in range(1, 2001):
        p, _, _, leakage, relief = k._line_advance(c, p, 0.0, h)
        lost += leakage + relief
        t = i * h
        want = (p_inf + (p0 - p_inf) * math.exp(-b * t / cap) if t < t_crack
                else p_c * math.exp(-g * (t - t_crack) / cap))
        assert p == pytest.approx(want, rel=1e-9), (t, p, want)
    assert t_crack < 2000 * h and lost == pytest.approx(0.5 * cap * (p0 * p0 - p * p), rel=1e-9)


def _spin_down(bus, w0, seconds):
    """The kernel's substep loop (valve A open, so the pump idles at zero pressure behind valve B;
    the inverter off; the bus at rest): the e-motor speed every 10 ms."""
    plant = DynamicPlant(bus, DT)
    c, n = plant._constants, plant.substeps
    out, work = np.empty(N_OUT), np.empty((WORK_ROWS, n + 1))
    acc = bus.accumulator
    w, speeds = w0, [w0]
    for _ in range(int(round(seconds / DT))):
        k._substeps(c, n, 1.0, 1.0, True, False, False, 0.0, math.inf, 0.0, 0.0, 0.0, 0.0, 0.0,
                    1.0, 1.0, 0.0, 0.0, 0.0, w, 0.0, 0.0, 0.0, w, acc.gas_volume, acc.ambient_temperature, out, work)
        w = out[k.O_W_EM]
        speeds.append(w)
    return np.array(speeds), plant


def test_rotor_spins_down_under_viscous_and_constant_loss_as_the_closed_form(params):
    """The pump idling at zero pressure, the inverter off, the machine's own drag zeroed: J w' = -(c_w
    w / N + T_c + T_charge) / (N eta_g), so w(t) = (w0 + b/a) e^(-a t) - b/a until it stops. The
    rotor is advanced explicitly in its load (first order): the error stays within the scheme's
    bound (w0 + b/a) a^2 h t (twice the leading term), and halves with the substep."""
    bus = replace(params, emotor=replace(params.emotor, iron_loss_coefficient=0.0, windage_loss_coefficient=0.0))
    w0 = 300.0
    speeds, plant = _spin_down(bus, w0, 4.0)
    n, eta = bus.transmission.gear_ratio, bus.transmission.gear_efficiency
    j = plant.rotor.rotor_inertia
    a = plant.pump_unit.viscous_per_speed / (n * n * eta * j)
    b = (plant.pump_unit.constant + bus.charge.pump_torque) / (n * eta * j)
    t = np.arange(len(speeds)) * DT
    stop = math.log((w0 + b / a) / (b / a)) / a
    assert stop < t[-1] and speeds[-1] == 0.0          # it stops, and stays stopped
    turning = t < stop - 0.05
    want = (w0 + b / a) * np.exp(-a * t[turning]) - b / a
    error = np.abs(speeds[turning] - want)
    bound = (w0 + b / a) * a * a * plant.h * t[turning] + 1e-9
    assert np.all(error <= bound) and error.max() > 0.0
    fine, _ = _spin_down(replace(bus, dynamics=replace(bus.dynamics, substep=0.5 * bus.dynamics.substep)), w0, 4.0)
    ratio = error.max() / np.abs(fine[turning] - want).max()
    assert 1.8 < ratio < 2.2, ratio                        # first order in the substep


# -- (b) convergence -----------------------------------------------------------------------------------

def test_halving_the_substep_moves_a_cycles_energy_less_than_1e4(params):
    """sort1's first 60 s in a closed loop (fuzzy driver and strategy) at substeps of 1 ms (the
    default) and 0.5 ms: the electric and the wheel energy move by less than 1e-4 relative. The
    step is first order in h (the rotor and the vehicle explicit in their loads; the line and the
    servos exact), so the 1 ms run's own error is about this move (Richardson), and 1e-4 is ten
    times below the last digit the README prints of a cycle's energy (kWh to 3 digits, ~1e-3)."""
    from hhbus_analysis.compiled_loop import build_loop, run_compiled   # the closed loop, compiled
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle

    cycle = truncate_cycle(load_cycle("sort1", dt=DT), 60.0)
    energies = []
    for substep in (params.dynamics.substep, 0.5 * params.dynamics.substep):
        bus = replace(params, dynamics=replace(params.dynamics, substep=substep))
        loop = build_loop(cycle, bus, DT)
        assert loop[3].substeps == round(DT / substep)
        run_compiled(cycle, bus, DT, loop=loop)
        energies.append(loop[3].energy_balance())
    coarse, fine = energies
    assert coarse["electric"] > 1e5 and coarse["wheel"] > 1e5
    for term in ("electric", "wheel", "road_load", "pump_loss", "motor_loss"):
        assert abs(coarse[term] - fine[term]) < 1e-4 * abs(fine[term]), (term, coarse[term], fine[term])


# -- (c) scipy's Radau on the same ODEs ------------------------------------------------------------------

RADAU = dict(method="Radau", rtol=1e-9)


def test_line_pressure_transient_agrees_with_radau(plant):
    """300 L/min into a line with both units at rest, from zero through the relief's cracking
    pressure to its steady state: C p' = q - G p - K_r max(p - p_c, 0). The kernel's update is exact
    for the held flow; Radau's own error sets the tolerance (1e-7 of the cracking pressure)."""
    c, h, line = plant._constants, plant.h, plant.line
    cap, g, k_r, p_c = line.capacitance, line.leakage_conductance, line.relief_conductance, line.cracking_pressure
    q = 300e-3 / 60.0
    t_end = 0.2
    times = np.arange(1, int(round(t_end / h)) + 1) * h
    ref = solve_ivp(lambda t, y: [(q - g * y[0] - k_r * max(y[0] - p_c, 0.0)) / cap], (0.0, t_end), [0.0],
                    t_eval=times, atol=1e-3, **RADAU)
    assert ref.success
    p, ours = 0.0, []
    for _ in times:
        p = k._line_advance(c, p, q, h)[0]
        ours.append(p)
    ours = np.array(ours)
    assert ours.max() > p_c                                              # the relief opens
    np.testing.assert_allclose(ours, ref.y[0], rtol=0.0, atol=1e-7 * p_c)


def _servo_rhs(wn, zeta, rate, command):
    """x' = v, v' = wn^2 (command - x) - 2 zeta wn v, v held at +-rate while the dynamics push past it."""
    def rhs(t, y):
        x, v = y
        dv = wn * wn * (command - x) - 2.0 * zeta * wn * v
        if (v >= rate and dv > 0.0) or (v <= -rate and dv < 0.0):
            dv = 0.0
        return [v, dv]
    return rhs


def test_servo_transients_agree_with_radau(params, plant):
    """A small step (below the rate limit: the kernel exact, agreement to Radau's 1e-8) and a full
    stroke (on the rate limit for most of it: the kernel clips the velocity and the stroke per
    substep, first order, within 2 r h of the reference)."""
    c, h = plant._constants, plant.h
    servo, rate = params.dynamics.motor_servo, params.transmission.displacement_rate_limit
    for command, tolerance in ((0.97, 1e-8), (params.motor.min_displacement_fraction, 2.0 * rate * h)):
        times = np.arange(1, 801) * h
        ref = solve_ivp(_servo_rhs(servo.natural_frequency, servo.damping_ratio, rate, command), (0.0, times[-1]),
                        [1.0, 0.0], t_eval=times, atol=1e-12, max_step=h, **RADAU)
        assert ref.success
        x, v, ours = 1.0, 0.0, []
        for _ in times:
            x, v = k._servo(c, k.C_MOTOR_PHI00, x, v, command)
            ours.append(x)
        np.testing.assert_allclose(ours, ref.y[0], rtol=0.0, atol=tolerance)
    assert abs(np.diff(ours)).max() == pytest.approx(rate * h)   # the full stroke was rate limited


def test_inverter_rotor_line_transient_agrees_with_radau(params):
    """An accelerator step with the bus held by its brakes: the inverter's speed loop (K) and
    feed-forward (the torque holding the pump at p_ref, plus J dw_ref/dt), its current loop (tau),
    the rotor (J) and the line (C, G) as one ODE in [p, w, T], the pump's Wilson losses, the
    envelope: the plant's pressure within 1 % of p_ref and its e-motor speed within 1.5 % of the
    speed's peak over 0.6 s (measured at 1 ms: 0.25 % and 0.6 %). The plant holds each substep's
    command and flows (first order in h): halving the substep halves the difference. The rotor's
    stiction at rest (held until the drive overcomes the load) is left out of the ODE: it holds the
    rotor for its first ~0.2 ms only, and Radau does not integrate through its discontinuity."""
    results = {}
    for substep in (params.dynamics.substep, 0.5 * params.dynamics.substep):
        bus = replace(params, dynamics=replace(params.dynamics, substep=substep))
        plant = DynamicPlant(bus, DT)
        rows = plant.replay(np.array([[0.3, 1.0, 1.0, 1.0, VALVE_MODE_DRIVE, 1.0, 0.0]] * 60))
        results[substep] = rows
    rows = results[params.dynamics.substep]
    col = {name: i for i, name in enumerate(k.ROW_NAMES)}
    assert np.all(rows[:, col["vehicle_speed"]] == 0.0)              # held: the motor does not turn
    p_ref = rows[-1, col["pressure_reference"]]
    assert p_ref > 50e5 and np.all(rows[:, col["pressure_reference"]] == p_ref)

    plant = DynamicPlant(params, DT)
    pu, line, rotor = plant.pump_unit, plant.line, plant.rotor
    gear, eta = params.transmission.gear_ratio, params.transmission.gear_efficiency
    a = pu.displacement / gear                                      # pump flow per e-motor rad/s (x_p = 1)
    cap, g, k_r, p_c = line.capacitance, line.leakage_conductance, line.relief_conductance, line.cracking_pressure
    j, gain, tau = rotor.rotor_inertia, rotor.speed_gain, params.dynamics.torque_time_constant
    charge = params.charge.pump_torque

    def pump_torque(p, w):
        return pu.displacement * p + torque_loss(pu.viscous_per_speed, pu.friction_per_pressure, pu.constant, p,
                                                 w / gear) + charge

    def rhs(t, y):
        p, w, torque = y
        dp = (a * w - g * p - k_r * max(p - p_c, 0.0)) / cap
        w_ref = gear * g * p / pu.displacement                      # the flow-matched speed: the leakage's
        feedforward = pump_torque(p_ref, w) / (gear * eta) + j * gear * g * dp / pu.displacement
        envelope = em.scalar_max_torque(params.emotor, w)
        command = min(max(feedforward + gain * (w_ref - w), -envelope), envelope)
        load = pump_torque(p, w) / (gear * eta)
        return [dp, (torque - load) / j, (command - torque) / tau]

    times = np.arange(1, 61) * DT
    ref = solve_ivp(rhs, (0.0, times[-1]), [0.0, 0.0, 0.0], t_eval=times, atol=1e-6, **RADAU)
    assert ref.success
    w_scale = ref.y[1].max()
    assert w_scale > 2.0 * ref.y[1][-1] > 0.0             # the speed overshoots, then settles
    errors = {}
    for substep, r in results.items():
        errors[substep] = (np.abs(r[:, col["pressure"]] - ref.y[0]).max() / p_ref,
                           np.abs(r[:, col["emotor_speed"]] - ref.y[1]).max() / w_scale)
    coarse, fine = errors[params.dynamics.substep], errors[0.5 * params.dynamics.substep]
    assert coarse[0] < 0.01 and coarse[1] < 0.015, coarse
    assert fine[0] < 0.65 * coarse[0] and fine[1] < 0.65 * coarse[1], (coarse, fine)
