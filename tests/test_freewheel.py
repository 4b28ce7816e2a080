"""The `freewheel` coast policy (issue 13): HstCommand.emotor_enabled end to end.

(a) the message, the bags and the CAN codec carry the bit; old bags read it as true.
(b) freewheel against destroke on sort1 (in-process, fuzzy, first 120 s), both plant models: less
    idle/coast loss and battery energy, the e-motor slows while coasting and is back at the
    flow-matched speed within the spin-up time once drive resumes, the balance closes.
(c) every strategy with its own policy (and hold, destroke) keeps the inverter on.
(d) a lockstep graph run with freewheel equals the in-process loop.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from hhbus_common.signals import DriverCommandSample, HstCommandSample

ROOT = Path(__file__).resolve().parents[1]


# ---- (a) the bit on every path


@pytest.mark.parametrize("enabled", [True, False])
def test_hst_command_message_round_trip_carries_emotor_enabled(enabled):
    from rclpy.serialization import deserialize_message, serialize_message

    from hhbus_msgs.msg import HstCommand
    from hhbus_node_shell.conversions import msg_to_sample, sample_to_msg

    sample = HstCommandSample(step=7, motor_displacement_fraction=0.1, pump_displacement_fraction=0.1,
                              reference_emotor_speed=math.nan, valve_mode=0, emotor_enabled=enabled)
    msg = sample_to_msg(sample, HstCommand())
    assert msg.emotor_enabled is enabled
    back = msg_to_sample(deserialize_message(serialize_message(msg), HstCommand), HstCommandSample)
    assert back.emotor_enabled is enabled and back.step == 7


def test_hst_command_default_is_enabled():
    from hhbus_msgs.msg import HstCommand
    assert HstCommandSample(0, 1.0, 1.0, 0.0).emotor_enabled is True
    assert HstCommand().emotor_enabled is True  # the .msg's default: a client that does not set it drives


def test_bag_recorded_before_the_field_reads_enabled(tmp_path):
    """A bag whose HstCommand definition has no emotor_enabled decodes by its own definition and
    the sample takes the default (True)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from hhbus_bringup.bag import read_messages
    from hhbus_node_shell.conversions import msg_to_sample

    definition = (ROOT / "ros2_ws/src/hhbus_msgs/msg/HstCommand.msg").read_text()
    assert "bool emotor_enabled" in definition
    old_definition = definition.split("bool emotor_enabled")[0]
    old = get_typestore(Stores.ROS2_JAZZY)
    old.register(get_types_from_msg(old_definition, "hhbus_msgs/msg/HstCommand"))
    types = old.types
    msg = types["hhbus_msgs/msg/HstCommand"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=10_000_000),
                                            frame_id=""),
        step=1, motor_displacement_fraction=0.5, pump_displacement_fraction=1.0, reference_emotor_speed=200.0,
        valve_mode=0)
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/hhbus/hst/command", "hhbus_msgs/msg/HstCommand", typestore=old)
        writer.write(conn, 10_000_000, old.serialize_cdr(msg, "hhbus_msgs/msg/HstCommand"))
    (decoded,) = [m for _t, _ts, m in read_messages(bag)]
    sample = msg_to_sample(decoded, HstCommandSample)
    assert sample.emotor_enabled is True and sample.motor_displacement_fraction == 0.5


def test_msg_to_sample_still_refuses_a_missing_required_field():
    from types import SimpleNamespace

    from hhbus_node_shell.conversions import msg_to_sample
    with pytest.raises(AttributeError, match="reference_emotor_speed"):
        msg_to_sample(SimpleNamespace(step=1, motor_displacement_fraction=1.0, pump_displacement_fraction=1.0),
                      HstCommandSample)


@pytest.mark.parametrize("enabled", [True, False])
def test_can_command_frame_carries_emotor_enabled(enabled):
    pytest.importorskip("cantools")
    from hhbus_can_bench.protocol import COMMAND, BenchProtocol, Endpoint

    protocol = BenchProtocol()
    sig = protocol.command_signals["emotor_enabled"]
    assert sig.bits == 1 and not sig.is_float
    driver = DriverCommandSample(5, 0.0, 0.2, -0.2)
    hst = HstCommandSample(5, 0.1, 0.1, math.nan, 0, emotor_enabled=enabled)
    sender, receiver = Endpoint(protocol), Endpoint(protocol)
    frame = sender.pack(COMMAND, protocol.command_values(driver, hst, 0.01))
    name, values = receiver.unpack(frame)
    _driver, back, _grade = protocol.command_from_values(values)
    assert name == COMMAND and back.emotor_enabled is enabled
    assert protocol.quantise_command(driver, hst, 0.01)[1].emotor_enabled is enabled
    # the bit is its own: flipping it changes the frame (and with it the checksum) and nothing else
    other = sender.pack(COMMAND, protocol.command_values(driver, HstCommandSample(5, 0.1, 0.1, math.nan, 0,
                                                                                  emotor_enabled=not enabled), 0.01))
    assert receiver.unpack(other)[1]["emotor_enabled"] == int(not enabled)


# ---- (b) freewheel against destroke on sort1

SORT1_S, DT = 120.0, 0.01


@pytest.fixture(scope="module", params=["dynamic", "quasi_static"])
def sort1_runs(request):
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = with_plant_model(load_parameters(), request.param)
    cycle = truncate_cycle(load_cycle("sort1", dt=DT), SORT1_S)
    from hhbus_hst_ctrl import kernels

    runs = {policy: run_closed_loop(cycle, "fuzzy", params, DT,
                                    strategy=make_strategy("fuzzy", params, DT, coast_policy=policy))
            for policy in ("destroke", "freewheel")}
    # the plant's spin-up after a coast at speed: the short cycle's coast down and drive again, the
    # inverter off at once (no COAST_DELAY, issue 24), so that every lift-off is a re-enable to measure
    at_once = make_strategy("fuzzy", params, DT, coast_policy="freewheel")
    at_once.coast_delay = 0.0
    at_once._command_constants = kernels.strategy_constants(at_once)
    runs["freewheel_at_once"] = run_closed_loop(load_cycle(str(_short_cycle_csv()), dt=DT), "fuzzy", params, DT,
                                                strategy=at_once)
    return request.param, params, runs


def _intervals(commands, enabled: bool, min_steps: int):
    """(first, last) state indices of the runs of steps whose command had emotor_enabled == enabled;
    state k + 1 is the result of command k."""
    out, start = [], None
    for k, c in enumerate(commands + [None]):
        hit = c is not None and c.emotor_enabled == enabled
        if hit and start is None:
            start = k
        elif not hit and start is not None:
            if k - start >= min_steps:
                out.append((start + 1, k))
            start = None
    return out


def test_freewheel_loses_less_while_coasting_and_closes_the_balance(sort1_runs):
    model, _params, runs = sort1_runs
    balances = {policy: r.plant.energy_balance() for policy, r in runs.items() if policy != "freewheel_at_once"}
    for policy, b in balances.items():
        assert abs(b["residual"]) < 0.005 * b["wheel"], (model, policy, b["residual"], b["wheel"])
    assert balances["freewheel"]["idle_coast"] < 0.6 * balances["destroke"]["idle_coast"], model
    assert balances["freewheel"]["electric"] < balances["destroke"]["electric"], model
    # the same trip: the bus rolls and drives the cycle either way
    d_free, d_destroke = runs["freewheel"].states[-1].distance, runs["destroke"].states[-1].distance
    assert abs(d_free - d_destroke) < 0.01 * d_destroke
    # the inverter is off once there has been no demand for COAST_DELAY (a shorter lift-off keeps it on)
    from hhbus_hst_ctrl.strategies import COAST_DELAY
    free = runs["freewheel"]
    idle = 0
    for c in free.hst_commands:
        idle = idle + 1 if not free.states[c.step].tractive_torque_demand > 0.0 else 0
        assert c.emotor_enabled == (idle * DT < COAST_DELAY - 1e-9), (c.step, idle)
    assert all(c.emotor_enabled for c in runs["destroke"].hst_commands)


def test_freewheel_emotor_slows_while_coasting(sort1_runs):
    model, _params, runs = sort1_runs
    states, commands = runs["freewheel"].states, runs["freewheel"].hst_commands
    coasts = [(a, b) for a, b in _intervals(commands, False, 100) if states[a].vehicle_speed > 3.0]
    assert coasts, "sort1's first 120 s coast at speed"
    for a, b in coasts:
        start, end = states[a - 1].emotor_speed, states[b].emotor_speed
        assert start > 20.0 and end < 0.2 * start, (model, a, start, end)
        assert all(s.emotor_electric_power == 0.0 and s.emotor_torque == 0.0 for s in states[a:b + 1])
        if model == "quasi_static":  # taken as stopped
            assert all(s.emotor_speed == 0.0 for s in states[a:b + 1])
        else:  # slows monotonically on its own losses and the pump's
            speeds = [s.emotor_speed for s in states[a:b + 1]]
            assert all(w1 <= w0 + 1e-9 for w0, w1 in zip(speeds, speeds[1:]))


def test_freewheel_emotor_back_at_flow_matched_speed_within_the_spin_up_time(sort1_runs):
    """After each re-enable at speed (drive held >= 0.5 s), the e-motor is at 90 % of the
    flow-matched speed within the spin-up time: J_eq w / T_max at the envelope (the quasi-static
    plant's own model, quantised to dt), plus three time constants of the speed loop (dynamic)."""
    from hhbus_plant import emotor as em
    from hhbus_plant.idle import rotor_inertia

    model, params, runs = sort1_runs
    states, commands = runs["freewheel_at_once"].states, runs["freewheel_at_once"].hst_commands
    j, gear = rotor_inertia(params), params.transmission.gear_ratio
    loop = 3.0 / (2.0 * math.pi * params.dynamics.speed_loop_bandwidth) if model == "dynamic" else 0.0
    resumes = [a for a, _b in _intervals(commands, True, 50) if a > 1 and states[a - 1].vehicle_speed > 2.0]
    assert resumes
    for a in resumes:
        def flow_matched(s):
            if model == "dynamic":
                return s.emotor_speed_reference
            return gear * s.motor_speed * s.motor_displacement_fraction * params.motor.displacement / (
                s.pump_displacement_fraction * params.pump.displacement)
        target = max(flow_matched(s) for s in states[a:a + 50])
        allowed = j * target / float(em.max_torque(params.emotor, 0.0)) + loop + 2 * DT
        reached = next(k for k in range(a, a + 50) if states[k].emotor_speed >= 0.9 * flow_matched(states[k]))
        assert (reached - a + 1) * DT <= allowed + 1e-9, (model, a, reached, allowed)
        if model == "quasi_static":  # no HST torque before the spin-up is done, drive right after
            assert states[a].tractive_torque <= 0.0
            assert any(s.tractive_torque > 0.0 for s in states[a:a + 3])


# ---- (c) the inverter stays on for every other policy


def test_every_strategy_keeps_the_inverter_on_unless_freewheel():
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle(str(_short_cycle_csv()), dt=DT)
    for name in STRATEGIES:
        for policy in (None, "hold") + (("destroke",) if name != "power_split" else ()):  # power split: its own
            strategy = make_strategy(name, params, DT, coast_policy=policy)
            if policy is None:
                assert strategy.coast_policy != "freewheel"
            result = run_closed_loop(cycle, name, params, DT, strategy=strategy,
                                     plant=None if name != "power_split" else _power_split_plant(params))
            assert all(c.emotor_enabled is True for c in result.hst_commands), (name, policy)


def _power_split_plant(params):
    from hhbus_plant.transmissions import make_transmission_plant
    return make_transmission_plant(params, DT, "power_split")


def _short_cycle_csv() -> Path:
    """10 s: launch, coast down (2.5 s: longer than COAST_DELAY), drive again, cruise (the freewheel
    transitions in a short run)."""
    import tempfile
    path = Path(tempfile.gettempdir()) / "hhbus_test_freewheel_cycle_v2.csv"
    path.write_text("time_s,speed_kmh\n0,0\n0.5,0\n3.5,20\n6,13\n7.5,20\n10,20\n")
    return path


def test_unknown_coast_policy_is_refused_naming_it():
    from hhbus_common.errors import ArgumentError
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters
    with pytest.raises(ArgumentError, match="'freewheal'.*freewheel"):
        make_strategy("fixed", load_parameters(), DT, coast_policy="freewheal")


# ---- (d) the graph with freewheel


def test_freewheel_graph_equals_inprocess_loop(tmp_path):
    from graph_support import assert_states_equal, launch_run_config, recorded_states, ros_available
    if not ros_available():
        pytest.skip("needs the ROS environment (tools/env.sh)")
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    cycle_csv, out = _short_cycle_csv(), tmp_path / "run"
    proc = launch_run_config(f"cycle={str(cycle_csv)!r}, strategy='fuzzy', out={str(out)!r}, progress=False, "
                             "plots=False, coast_policy='freewheel'")
    assert proc.returncode == 0 and proc.stdout.startswith("0"), proc.stderr + proc.stdout
    params = load_parameters()
    result = run_closed_loop(load_cycle(str(cycle_csv), dt=DT), "fuzzy", params, DT,
                             strategy=make_strategy("fuzzy", params, DT, coast_policy="freewheel"))
    assert_states_equal(recorded_states(out), result.states)
    enabled = [c.emotor_enabled for c in result.hst_commands]
    assert enabled.count(False) > 50 and any(a and not b for a, b in zip(enabled, enabled[1:]))  # it freewheeled


# ---- compare --coast-policy


def _compare(*args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "compare", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)


def test_compare_coast_policy_reaches_the_table_and_compare_json(tmp_path):
    import json
    out = tmp_path / "c"
    proc = _compare("--cycle", _short_cycle_csv(), "--variants", "fixed,fuzzy,electric", "--coast-policy", "freewheel",
                    "--no-bound", "--workers", "1", "--out", out)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    variants = json.loads((out / "compare.json").read_text())["variants"]
    assert variants["fixed"]["coast_policy"] == variants["fuzzy"]["coast_policy"] == "freewheel"
    assert variants["electric"]["coast_policy"] == "hold"  # its machine is the drive
    assert "freewheel" in proc.stdout


def test_compare_refuses_an_unknown_coast_policy_in_one_line(tmp_path):
    proc = _compare("--cycle", _short_cycle_csv(), "--variants", "fuzzy", "--coast-policy", "freewhel",
                    "--out", tmp_path / "c")
    assert proc.returncode == 2
    assert "--coast-policy" in proc.stderr and "'freewhel'" in proc.stderr and "freewheel" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "c").exists()


# ---- hhbus run --coast-policy


def test_run_refuses_an_unknown_coast_policy_before_anything_starts(tmp_path):
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--coast-policy", "freewhel",
                           "--out", str(tmp_path / "r"), "--quiet"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2
    assert "--coast-policy" in proc.stderr and "'freewhel'" in proc.stderr and "freewheel" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_run_coast_policy_reaches_the_controller_node_parameters(tmp_path):
    from hhbus_bringup.graph_parameters import NODES, node_parameters
    from hhbus_bringup.launcher import RunConfig, validate
    cfg = RunConfig(coast_policy="freewheel", duration_s=1.0)
    validate(cfg)
    params = node_parameters(cfg, "hst_ctrl", tmp_path, set(NODES))
    assert next(iter(params.values()))["ros__parameters"]["coast_policy"] == "freewheel"
    assert next(iter(node_parameters(RunConfig(), "hst_ctrl", tmp_path, set(NODES)).values()))[
        "ros__parameters"]["coast_policy"] == ""  # the strategy's own


@pytest.mark.parametrize("policy", ["destroke", "freewheel"])
def test_power_split_refuses_a_coast_policy_it_cannot_follow(policy):
    from hhbus_bringup.launcher import RunConfig, validate
    from hhbus_common.errors import ArgumentError
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters
    with pytest.raises(ArgumentError, match=f"'{policy}'.*power split"):
        make_strategy("power_split", load_parameters(), DT, coast_policy=policy)
    with pytest.raises(ArgumentError, match=f"--coast-policy.*'{policy}'"):
        validate(RunConfig(strategy="power_split", coast_policy=policy))
    assert make_strategy("power_split", load_parameters(), DT, coast_policy="hold").coast_policy == "hold"
