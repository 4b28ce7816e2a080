"""Loop analysis (issue 24, hhbus_analysis.loop_analysis; docs/controller.md "Loop analysis"):
the finite differences against analytic systems, the plant's linear model against its nonlinear
settling and the component equations, the margins against python-control's own and a textbook
loop, the command's JSON."""
from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest

from hhbus_analysis import loop_analysis as la
from hhbus_common.data_directory import DataDirectory
from hhbus_plant.params import load_parameters


@pytest.fixture(scope="module")
def params():
    return load_parameters(DataDirectory.resolve(None))


@pytest.fixture(scope="module")
def analyser(params):
    return la.LoopAnalyser(params, "pi", "ours")


# -- the finite differences -------------------------------------------------------------------------
def test_jacobians_of_a_nonlinear_map_equal_its_derivatives():
    """x+ = [x0 + dt (-x0^3 + u), 0.5 x1 + sin(x0)], y = x0 x1 + 2 u at a point: every entry."""
    dt = 0.01

    def step(x, u):
        return (np.array([x[0] + dt * (-x[0] ** 3 + u[0]), 0.5 * x[1] + math.sin(x[0])]),
                np.array([x[0] * x[1] + 2.0 * u[0]]))

    x0, u0 = np.array([0.7, -1.3]), np.array([0.2])
    A, B, C, D = la.jacobians(step, x0, u0)
    np.testing.assert_allclose(A, [[1 - 3 * dt * 0.7 ** 2, 0.0], [math.cos(0.7), 0.5]], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(B, [[dt], [0.0]], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(C, [[-1.3, 0.7]], rtol=1e-8)
    np.testing.assert_allclose(D, [[2.0]], rtol=1e-8)


def test_influential_keeps_what_reaches_the_outputs():
    """States 0 <- 1 feed the output; state 2 is fed by them but feeds nothing (an energy total)."""
    A = np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.0], [1.0, 1.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    assert la.influential(A, C, np.ones(3), np.ones(1), [0]) == [0, 1]


class _FirstOrder:
    """A controller with a filter state, a constant and a scratch value: command(state) -> object."""

    def __init__(self):
        self.alpha, self.gain = 0.2, 3.0   # constants: not states
        self.filtered = 0.0
        self.scratch = 0.0                 # overwritten before use: not a state

    def reset(self):
        self.filtered = 0.0

    def command(self, state):
        self.scratch = state.sensed_emotor_speed
        self.filtered += self.alpha * (self.scratch - self.filtered)
        return type("Out", (), {"motor_displacement_fraction": -self.gain * self.filtered,
                                "pump_displacement_fraction": 1.0})()


def test_machine_finds_a_controllers_state_and_linearises_it(params):
    """The filter is the one state: s+ = 0.8 s + 0.2 y, u = -3 (0.8 s + 0.2 y)."""
    lp = la.LinearisablePlant(params)
    lp.plant.reset(initial_speed=5.0)
    sample = lp.plant.state
    machine = la.Machine(_FirstOrder(), la.STRATEGY_OUTPUTS)
    machine.obj.filtered = 100.0
    block = la.linearise_machine(machine, sample)
    assert block.states == ("filtered",)
    j = block.inputs.index("sensed_emotor_speed")
    np.testing.assert_allclose(block.A, [[0.8]], rtol=1e-9)
    np.testing.assert_allclose(block.B[0, j], 0.2, rtol=1e-9)
    np.testing.assert_allclose(block.C[0], [-2.4], rtol=1e-9)
    np.testing.assert_allclose(block.D[0, j], -0.6, rtol=1e-9)
    others = [k for k, n in enumerate(block.inputs) if n != "sensed_emotor_speed"]
    assert not np.any(block.D[:, others]) and not np.any(block.B[:, others])


# -- the plant ---------------------------------------------------------------------------------------
def test_plant_linear_model_matches_its_settling_and_the_sensor_lag(params, analyser):
    """At a cruise-like point: (a) the sensor's lag is exp(-dt/tau) in the linear model; (b) the DC
    gain of the linear plant from the Dm command to the e-motor speed equals the difference of two
    nonlinear trims at Dm +- 1 % (speed held); (c) it is the flow-matched kinematics' dw/dDm
    (eq. 5.12, 5.19) within the leakage's share."""
    lp, omap = analyser.plant, analyser.map
    point = la.trim(lp, omap, 1000.0, 8.85)
    assert point is not None and not point.saturated and point.settle_residual < 1e-9
    outputs = ("sensed_emotor_speed", "sensed_vehicle_speed")
    block = la.linearise_plant(lp, point, outputs)
    # (a) the resolver's lag: sample.sensed_emotor_speed(k+1) = keep * filtered_2(k) + (1 - keep) w_em(k+1)
    keep = math.exp(-lp.dt / params.sensors.speed_lag)
    row = block.states.index("sample.sensed_emotor_speed")
    assert block.A[row, block.states.index("filtered_2")] == pytest.approx(keep, rel=1e-6)
    # (b) DC gain of the fast part: the vehicle speed held (its state removed: a column/row cut)
    keep_idx = [k for k, n in enumerate(block.states) if n not in ("speed", "sample.sensed_vehicle_speed",
                                                                   "filtered_0", "distance", "acceleration")]
    A = block.A[np.ix_(keep_idx, keep_idx)]
    B = block.B[keep_idx, 2]
    out = keep_idx.index(row)
    dc = float(np.linalg.solve(np.eye(len(A)) - A, B)[out])
    delta = 0.01
    settled = []
    for dm in (point.motor_fraction + delta, point.motor_fraction - delta):
        x, u = point.x.copy(), point.u.copy()
        u[2] = dm
        s_speed = lp.state_names.index("speed")
        for _ in range(400):
            x, r = lp.step(x, u)
            x[s_speed] = point.speed
        settled.append(r[lp.row_names.index("sensed_emotor_speed")])
    nonlinear = (settled[0] - settled[1]) / (2 * delta)
    assert dc == pytest.approx(nonlinear, rel=0.02)
    # (c) kinematics: w = N (x_m D_m w_m + G p) / (x_p D_p); at constant torque p ~ 1/x_m (eq. 5.5)
    v, t = params.vehicle, params.transmission
    w_m = point.speed * v.differential_ratio / v.wheel_radius
    kinematic = t.gear_ratio * params.motor.displacement * w_m / (point.pump_fraction * params.pump.displacement)
    assert dc == pytest.approx(kinematic, rel=0.15)
    assert 0.0 < dc


# -- the margins ---------------------------------------------------------------------------------------
def test_margins_of_a_textbook_loop_equal_python_control():
    """L(s) = 2 / (s (s + 1) (s + 2)) at 100 Hz (zoh): GM ~3 at ~sqrt(2) rad/s (Routh: K = 6),
    and the margins python-control finds from the transfer function's polynomials."""
    L = control.c2d(control.tf([2.0], [1.0, 3.0, 2.0, 0.0]), 0.01, "zoh")
    r = la.loop_margins(control.ss(L), 0.01)
    with warnings.catch_warnings():   # the polynomial method on the transfer function, not a frequency grid
        warnings.simplefilter("ignore")
        gm, pm, _, wpc, wgc, _ = control.stability_margins(L, method="poly")
    assert r.gain_margin == pytest.approx(gm, rel=2e-3)
    assert r.phase_margin_deg == pytest.approx(pm, rel=2e-3)
    assert r.crossover_rad_s == pytest.approx(wgc, rel=2e-3)
    assert r.phase_crossover_rad_s == pytest.approx(wpc, rel=2e-3)
    assert r.gain_margin == pytest.approx(3.0, rel=0.03) and r.phase_crossover_rad_s == pytest.approx(
        math.sqrt(2.0), rel=0.02)
    # the step of L / (1 + L): a stable loop with an integrator settles at 1
    assert math.isfinite(r.overshoot_pct) and r.overshoot_pct > 0 and 0 < r.settling_time_s < 20
    # an unstable loop (x 4 past the gain margin) shows as a gain margin below 1, a negative phase margin
    bad = la.loop_margins(control.ss(4 * L), 0.01)
    assert bad.gain_margin < 1 and bad.phase_margin_deg < 0 and math.isnan(bad.overshoot_pct)


def test_a_stable_loop_has_a_closed_loop_inside_the_unit_circle(analyser):
    """`pi` at the bogota_urban cruise point: positive margins on the e-motor loop and the closed
    loop's poles (both loops) agree with them (inside the unit circle)."""
    r = analyser.analyse(1000.0, 8.85)
    em = r.loops["emotor_speed"]
    assert not em.no_feedback and em.gain_margin > 1 and em.phase_margin_deg > 0
    assert r.spectral_radius < 1.0
    assert r.loops["vehicle_speed"].phase_margin_deg > 0


def test_a_wrapped_plugin_strategy_is_analysed_as_itself(params, analyser):
    """A strategy behind the plugin contract's wrapper (GuardedStrategy: the sensor view, its own
    bookkeeping floats) gives the loop of the strategy it wraps."""
    from hhbus_hst_ctrl.contract import GuardedStrategy
    from hhbus_hst_ctrl.strategies import make_strategy

    inner = make_strategy("pi", params, la.DT, optimal_map=analyser.map)
    wrapped = la.LoopAnalyser(params, "pi", "ours", optimal_map=analyser.map,
                              strategy=GuardedStrategy(inner, "pi-plugin", params, la.DT))
    a, b = analyser.analyse(1000.0, 8.85), wrapped.analyse(1000.0, 8.85)
    for loop in la.LOOPS:
        assert b.loops[loop].gain_margin == pytest.approx(a.loops[loop].gain_margin, rel=1e-6)
        assert b.loops[loop].phase_margin_deg == pytest.approx(a.loops[loop].phase_margin_deg, rel=1e-6)


@pytest.mark.parametrize("strategy", ["fuzzy", "pi"])
def test_the_linear_loop_predicts_the_nonlinear_one(params, strategy):
    """At the bogota_urban cruise point (8.85 m/s, the road load), whatever strategy is in force:
    a closed loop outside the unit circle means the nonlinear loop (the strategy on the plant's own
    step, speed held) hunts at the linear loop's phase crossover; inside, the kick dies out."""
    from hhbus_plant.vehicle import tractive_torque

    torque = float(tractive_torque(params.vehicle, 8.85, 0.0))
    an = la.LoopAnalyser(params, strategy, "ours")
    linear = an.analyse(torque, 8.85)
    run = la.held_speed_run(an, torque, 8.85, seconds=4.0)
    em = linear.loops["emotor_speed"]
    if linear.spectral_radius > 1.0:
        assert em.gain_margin < 1.0
        assert run.relative_peak_to_peak > 0.005
        assert 1.0 / run.period_s == pytest.approx(em.phase_crossover_rad_s / (2 * math.pi), rel=0.15)
    else:
        assert em.no_feedback or em.gain_margin > 1.0
        assert run.relative_peak_to_peak < 1e-3


# -- the command ------------------------------------------------------------------------------------------
def test_loops_command_writes_json_and_figures(tmp_path):
    from hhbus_bringup.cli import main

    out, path = tmp_path / "fig", tmp_path / "loops.json"
    assert main(["loops", "--strategy", "pi", "--grid", "2x2", "--cycle", "none", "--out", str(out),
                 "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert set(data) == {"strategy", "driver", "dt_s", "worst", "grid", "cruise"}
    assert data["strategy"] == "pi" and data["driver"] == "ours" and data["cruise"] == []
    point = data["grid"][0]
    for key in ("torque_nm", "speed_mps", "motor_fraction", "saturated", "spectral_radius", "loops"):
        assert key in point
    assert set(point["loops"]) == set(la.LOOPS)
    for key in ("gain_margin", "gain_margin_db", "phase_margin_deg", "crossover_rad_s", "crossover_hz",
                "overshoot_pct", "settling_time_s", "no_feedback"):
        assert key in point["loops"]["emotor_speed"]
    assert {p.name for p in out.iterdir()} >= {"loops_margin_map_emotor_speed.png",
                                               "loops_margin_map_vehicle_speed.png"}


def test_loops_command_refuses_a_bad_grid(capsys):
    from hhbus_bringup.cli import main

    assert main(["loops", "--grid", "0x3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hhbus: error: argument --grid")
