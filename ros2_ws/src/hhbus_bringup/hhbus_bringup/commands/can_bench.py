"""``hhbus can-bench --can-interface virtual|socketcan|tcp --can-channel NAME``: the bench simulator
(the plant core behind a CAN bus, protocol dbc/hhbus_bench.dbc; docs/can_bench.md).

socketcan and tcp: serve as the bench until Ctrl-C (or --seconds); ``./hhbus run --plant can
--can-interface ... --can-channel ...`` then drives it. tcp serves the loopback hub at HOST:PORT
(default 127.0.0.1:29536) that the gateway connects to. virtual is python-can's in-process bus: the
command then runs the whole loop in this process over it (cycle, fuzzy driver, controller, the
gateway's core ``CanPlant``, the bench) and prints the over-CAN figures: the states against the same
run with the plant in place of the bench (the step error the DBC's quantisation makes), the bus
load and the answer time.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from hhbus_common.errors import ArgumentError
from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_can_bench.interfaces import INTERFACES

NAME = "can-bench"


def add_can_arguments(parser, default_interface: str = "tcp") -> None:
    """--can-interface / --can-channel, shared with ``./hhbus run --plant can``."""
    parser.add_argument("--can-interface", choices=INTERFACES, default=default_interface,
                        help=f"python-can interface of the bench link (default {default_interface}): virtual "
                             "(in-process), socketcan (a Linux CAN FD interface), tcp (loopback hub)")
    parser.add_argument("--can-channel", default=None,
                        help="socketcan: the interface (can0, vcan0); tcp: HOST:PORT (default 127.0.0.1:29536); "
                             "virtual: the bus name (default hhbus)")
    parser.add_argument("--can-log", default=None, metavar="FILE",
                        help="write a trace of every frame the link's gateway sends and receives (python-can's "
                             "Logger; the suffix picks the format: .blf Vector BLF, .asc Vector ASC, .log candump)")


def can_log_path(args) -> str:
    """--can-log as an absolute path ("" when not given), its suffix and directory checked."""
    from hhbus_can_bench.trace import check_trace_path  # deferred: python-can (its formats: asammdf) at CLI startup

    if not getattr(args, "can_log", None):
        return ""
    return str(check_trace_path(args.can_log).resolve())


def can_channel(args) -> str:
    if args.can_channel:
        return args.can_channel
    return {"tcp": "127.0.0.1:29536", "virtual": "hhbus", "socketcan": "can0"}[args.can_interface]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="the CAN bench simulator (plant core behind a CAN bus)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_can_arguments(p)
    p.add_argument("--rate", type=float, default=100.0, help="step rate the gateway runs, Hz (default 100)")
    p.add_argument("--seconds", type=float, default=None,
                   help="serve this long and stop (socketcan, tcp); virtual: simulate this much of the cycle")
    p.add_argument("--cycle", default="sort1", help="virtual: the cycle of the self-contained run (default sort1)")
    p.add_argument("--strategy", default="fuzzy", help="virtual: the displacement strategy (default fuzzy)")
    p.add_argument("--plant-model", default="", metavar="MODEL",
                   help="dynamic | quasi_static (default: plant.model in the data directory's dynamics.yaml)")
    add_maps_argument(p)
    return p


def _check_rate(rate: float) -> None:
    if not (10.0 <= rate <= 1000.0) or math.isnan(rate):
        raise ArgumentError(f"argument --rate: {rate:g} Hz is outside 10..1000 Hz")


def run(args) -> int:
    # deferred (./hhbus --help): python-can (asammdf through its formats), cantools, numpy, numba
    from hhbus_plant.params import load_parameters
    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_can_bench.buses import CanTcpHub, open_bus, parse_tcp_channel
    from hhbus_can_bench.protocol import BenchProtocol
    from hhbus_can_bench.trace import traced

    _check_rate(args.rate)
    can_log_path(args)  # a bad --can-log before anything runs
    data = data_directory(args)
    params = load_parameters(data)
    protocol = BenchProtocol()
    protocol.check_rate(args.rate)  # before any bus is opened
    channel = can_channel(args)
    if args.can_interface == "virtual":
        return _virtual_run(args, params, data, protocol, channel)
    hub = None
    if args.can_interface == "tcp":
        host, port = parse_tcp_channel(channel)
        try:
            hub = CanTcpHub(host, port)
        except OSError as exc:
            raise ArgumentError(f"argument --can-channel: cannot listen on {host}:{port}: {exc}") from None
        channel = hub.channel
    bus = traced(open_bus(args.can_interface, channel), can_log_path(args))  # the bench's side of the link
    bench = BenchSimulator(bus, params, args.rate, protocol, plant_model=args.plant_model or None)
    print(f"can-bench: {args.can_interface} {channel}, {args.rate:g} Hz, DBC {protocol.path}; "
          f"{len(protocol.frames_per_step())} frames per step, nominal bus load "
          f"{100 * protocol.bus_load(args.rate):.1f} % (CAN FD 500 kbit/s / 2 Mbit/s). Ctrl-C stops.",
          file=sys.stderr, flush=True)
    try:
        bench.serve(duration_s=args.seconds)
    except KeyboardInterrupt:
        pass
    finally:
        c = bench.endpoint.counters
        print(f"can-bench: {bench.steps} steps, {c.frames_received} frames received ({c.bad_frames} bad, "
              f"{c.lost_frames} lost), {c.frames_sent} sent, command timeouts {bench.command_timeouts}",
              file=sys.stderr)
        bus.shutdown()
        if hub is not None:
            hub.close()
    return 0


def _virtual_run(args, params, data, protocol, channel) -> int:
    """The loop over python-can's virtual bus in this process, and its figures against the plant."""
    # deferred (./hhbus --help): numpy, numba, python-can
    import numpy as np

    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_can_bench.buses import open_bus
    from hhbus_can_bench.can_plant import CanPlant, QuantisedPlant
    from hhbus_can_bench.trace import traced

    dt = 1.0 / args.rate
    cycle = truncate_cycle(load_cycle(args.cycle, dt=dt), float(args.seconds or 0.0))
    log = can_log_path(args)  # the gateway's side of the link
    bench_bus, gateway_bus = open_bus("virtual", channel), traced(open_bus("virtual", channel), log)
    bench = BenchSimulator(bench_bus, params, args.rate, protocol, plant_model=args.plant_model or None)
    thread = bench.start_thread()
    try:
        plant = CanPlant(gateway_bus, args.rate, protocol)
        t0 = time.perf_counter()
        over_can = run_closed_loop(cycle, args.strategy, params, dt=dt, plant=plant)
        wall = time.perf_counter() - t0
    finally:
        bench.stop()
        thread.join(timeout=2.0)
        bench_bus.shutdown()
        gateway_bus.shutdown()
    model = args.plant_model or None
    quantised = run_closed_loop(cycle, args.strategy, params, dt=dt,
                                plant=QuantisedPlant(make_plant(params, dt, model), protocol))
    direct = run_closed_loop(cycle, args.strategy, params, dt=dt, plant=make_plant(params, dt, model))
    same = all(_same(a, b) for a, b in zip(over_can.states, quantised.states))
    print(f"over CAN (virtual bus, {args.rate:g} Hz, {args.strategy}, {cycle.name}, {len(cycle)} steps): "
          f"{wall:.1f} s wall, {(len(cycle) * dt) / wall:.2f}x real time")
    print(f"  equals the in-process run with the DBC's quantisation bit for bit: {'yes' if same else 'NO'}")
    print("  step error against the plant in place of the bench (max |CAN - plant| over the run, LSB = DBC factor):")
    for name in ("vehicle_speed", "emotor_speed", "tractive_torque", "pressure", "motor_displacement_fraction",
                 "energy_electric", "distance"):
        a, b = over_can.series(name), direct.series(name)
        err = float(np.nanmax(np.abs(a - b)))
        lsb = protocol.state_signals[name].factor
        print(f"    {name:30s} {err:12.4g}  ({err / lsb:8.2f} LSB of {lsb:g}; max |value| {np.nanmax(np.abs(b)):.4g})")
    link = plant.link_values()
    print(f"  bus load {link['can_bus_load_pct']:.1f} % of CAN FD 500 kbit/s / 2 Mbit/s "
          f"({len(protocol.frames_per_step())} frames per step, {protocol.bus_time_per_step_s() * 1e3:.3f} ms per step, "
          f"worst-case stuffing)")
    print(f"  answer time p99 {link['can_answer_p99_ms']:.2f} ms; bad frames {link['can_bad_frames']}, "
          f"lost {link['can_lost_frames']}")
    return 0 if same else 1


def _same(a, b) -> bool:
    for x, y in zip(vars(a).values(), vars(b).values()):
        if not (x == y or (x != x and y != y)):
            return False
    return True
