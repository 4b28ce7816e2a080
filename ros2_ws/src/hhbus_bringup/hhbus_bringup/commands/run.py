"""``hhbus run``: run a scenario on the ROS 2 node graph and record it (see hhbus_bringup.launcher).

    ./hhbus run [--cycle NAME|CSV] [--strategy NAME|path/to/file.py:Class] [--driver ours|thesis]
                [--coast-policy hold|destroke|freewheel]
                [--mode lockstep|realtime]
                [--rate HZ] [--out DIR] [--without plant] [--duration S]
                [--plant can --can-interface virtual|socketcan|tcp --can-channel NAME]
                [--plant fmu:FILE.fmu [--fmu-map MAP.yaml]]
                [--live [--live-port P] [--live-host HOST]] [--transmission hst|power_split|electric]

Leaves in DIR (default runs/<timestamp>/): bag/ (rosbag2, MCAP), summary.json (computed from the
bag), the report PNGs, params/ (the ROS parameter file of each node) and logs/ (each node's log).
Exit status: 0 run complete, 1 a node failed (named on stderr), 2 bad argument, 130/143 stopped
by SIGINT/SIGTERM (nodes stopped, bag finalised).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hhbus_common.errors import ArgumentError
from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_bringup.commands.can_bench import add_can_arguments, can_channel, can_log_path
from hhbus_bringup.commands.fmu import plant_choice
# numpy and the numba kernels through the registries: every CLI start builds this parser (its
# defaults and choices come from them), so they are imported here rather than in add_parser
from hhbus_bringup.launcher import RunConfig, launch
from hhbus_driver.registry import drivers
from hhbus_hst_ctrl.registry import strategies

NAME = "run"


def add_parser(subparsers) -> argparse.ArgumentParser:
    d = RunConfig()  # the run's defaults (tests/test_node_parameters.py ties them to the nodes')
    p = subparsers.add_parser(NAME, help="run a scenario on the node graph and record it",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cycle", default=d.cycle, help="built-in cycle name or a CSV file (default %(default)s)")
    p.add_argument("--strategy", default=d.strategy, metavar="NAME",
                   help=f"the displacement strategy: {strategies.choices_text()} (docs/plugins.md; default %(default)s)")
    p.add_argument("--driver", default=d.driver_variant, metavar="VARIANT",
                   help="ours (default: driver.fis, look-ahead) | thesis (the thesis' driver: fig 7.11 rules "
                        f"alone, the error of eq. 7.1, no look-ahead); all: {drivers.choices_text()}")
    p.add_argument("--regeneration", action="store_true",
                   help="regenerative braking into the accumulator and launch assist (valve modes, docs/regeneration.md)")
    p.add_argument("--coast-policy", default=d.coast_policy, metavar="POLICY",
                   help="what the controller does while the bus coasts: hold | destroke | freewheel "
                        "(the inverter off; docs/dynamic_plant.md); default: the strategy's own")
    p.add_argument("--mode", default=d.mode, help="lockstep (default, deterministic) | realtime")
    p.add_argument("--rate", default=f"{d.rate_hz:g}", help="step rate in Hz, 10..1000 (default %(default)s)")
    p.add_argument("--out", default=None, help="output directory (must not exist; default runs/<timestamp>)")
    p.add_argument("--without", action="append", default=[], metavar="NODE",
                   help="do not start NODE (plant: drive whatever plant answers on the run's domain: "
                        "give the bench's with --domain N)")
    p.add_argument("--domain", type=int, default=d.domain, metavar="N",
                   help="join the known ROS domain N (a real bench, a plant on another host, --without "
                        "plant); default: a domain of the run's own, free on this machine")
    p.add_argument("--processes", default=d.processes, metavar="FORM",
                   help="composed (every node in one process, one executor; realtime: the recorder in its own; "
                        "the default) | separate (a process per node: the --without default)")
    p.add_argument("--duration", type=float, default=d.duration_s, help="run only the first S seconds of the cycle")
    p.add_argument("--step-timeout", type=float, default=d.step_timeout_s,
                   help="lockstep: seconds a command may take (default %(default)g)")
    p.add_argument("--stale-periods", type=float, default=d.stale_periods,
                   help="realtime: a command this many periods old puts the plant in its safe state (default %(default)g)")
    p.add_argument("--qos-deadline-periods", type=float, default=d.qos_deadline_periods, metavar="N",
                   help="realtime: the DDS deadline and liveliness lease of the topics between the nodes, in "
                        "periods; a command topic that misses it puts the plant in its safe state (default "
                        "%(default)g; 0 = off; docs/realtime.md)")
    p.add_argument("--executor", default=d.executor, help="events (default) | single")
    p.add_argument("--lifecycle", default=d.lifecycle, metavar="launcher|self",
                   help="who moves the nodes to active: launcher (default: configure, then activate, over each "
                        "node's change_state service) | self (each node configures itself and activates when its "
                        "discovery gate opens; docs/ros_conventions.md)")
    p.add_argument("--transmission", default="hst",
                   help="hst (default) | power_split (its own strategy, docs/power_split.md) | electric (future work 5)")
    p.add_argument("--plant-model", default=d.plant_model, metavar="MODEL",
                   help="dynamic | quasi_static (default: plant.model in the data directory's dynamics.yaml)")
    p.add_argument("--plant", default=d.plant, metavar="model|can|fmu:FILE.fmu",
                   help="model (the plant node, default) | can: the gateway to a bench over CAN (docs/can_bench.md) "
                        "| fmu:FILE.fmu: an FMI 2.0 co-simulation FMU stepped in the plant's place (docs/fmu.md)")
    p.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.yaml",
                   help="with --plant fmu:FILE.fmu: which FMU variables are the contract's (default: our export's names)")
    add_can_arguments(p, default_interface="virtual")
    p.add_argument("--live", action="store_true",
                   help="serve the graph's topics to Foxglove over its WebSocket protocol while running "
                        "(layout docs/foxglove/hhbus_layout.json)")
    p.add_argument("--live-port", type=int, default=8765, metavar="P", help="the live view's port (default 8765)")
    p.add_argument("--live-host", default="127.0.0.1", metavar="HOST",
                   help="the address the live view listens on (default 127.0.0.1, this machine only)")
    p.add_argument("--network", default="", metavar="ADDR|SUBNET|IFACE",
                   help="let DDS use this interface of the machine too (192.168.1.20, 192.168.1.0/24 or eth0); "
                        "default: every socket of the run binds 127.0.0.1 (docs/ros_conventions.md)")
    add_maps_argument(p)
    p.add_argument("--bag-compression", default="zstd", choices=("zstd", "lz4", "none"),
                   help="MCAP chunk compression of the bag (default zstd: docs/faults.md)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _strategy_for_transmission(args, default_strategy: str) -> str:
    """The hst_ctrl node's strategy for --transmission: the power split runs its own (power_split)."""
    from hhbus_plant.transmissions import TRANSMISSIONS  # deferred: numpy and the numba kernels (CLI startup)

    if args.transmission not in TRANSMISSIONS:
        raise ArgumentError(f"argument --transmission: {args.transmission!r} is not one of {', '.join(TRANSMISSIONS)}")
    if args.transmission == "power_split":
        if args.strategy not in (default_strategy, "power_split"):
            raise ArgumentError(f"argument --strategy {args.strategy}: the power split runs its own strategy, power_split")
        return "power_split"
    if args.strategy == "power_split":
        raise ArgumentError("argument --strategy power_split: needs --transmission power_split")
    return args.strategy


def run(args) -> int:

    try:
        rate = float(args.rate)
    except ValueError:
        raise ArgumentError(f"argument --rate: {args.rate!r} is not a number") from None
    node_params = {}
    args.plant, fmu_parameters = plant_choice(args)  # fmu:FILE.fmu: the FMU and its map checked before any node starts
    if fmu_parameters:
        node_params["plant"] = fmu_parameters
    strategy = _strategy_for_transmission(args, RunConfig().strategy)
    if args.transmission != "hst":
        if args.plant == "can":
            raise ArgumentError(f"argument --transmission {args.transmission}: the CAN bench is its own plant (leave out --plant can)")
        node_params["plant"] = {"transmission": args.transmission}
    if args.plant == "can":
        node_params["plant"] = {"can_interface": args.can_interface, "can_channel": can_channel(args),
                                "can_simulated_bench": args.can_interface == "virtual"}
        if args.can_log:
            node_params["plant"]["can_log"] = can_log_path(args)
    elif args.can_log:
        raise ArgumentError("argument --can-log: a trace of the CAN link needs --plant can")
    if args.live:
        if not 0 <= args.live_port <= 65535:
            raise ArgumentError(f"argument --live-port: {args.live_port} is outside 0..65535")
        node_params["recorder"] = {"live_port": int(args.live_port), "live_host": str(args.live_host)}
    if args.bag_compression != "zstd":  # the recorder's default
        node_params.setdefault("recorder", {})["compression"] = args.bag_compression
    cfg = RunConfig(cycle=args.cycle, strategy=strategy, driver_variant=args.driver, regeneration=args.regeneration,
                    coast_policy=args.coast_policy, mode=args.mode, rate_hz=rate, out=args.out,
                    without=tuple(args.without), duration_s=args.duration, step_timeout_s=args.step_timeout,
                    stale_periods=args.stale_periods, qos_deadline_periods=args.qos_deadline_periods,
                    executor=args.executor, plant_model=args.plant_model, maps_dir=str(data_directory(args)), progress=not args.quiet, plots=not args.no_plots,
                    domain=args.domain, processes=args.processes, plant=args.plant, node_params=node_params,
                    network=args.network, lifecycle=args.lifecycle)
    result = launch(cfg)
    s = result.summary or {}
    if result.code == 0:
        print(f"run complete: {result.out}")
        for key in ("cycle", "strategy", "driver_variant", "coast_policy", "plant_model", "mode", "processes", "ros_domain_id", "duration_s", "distance_km", "energy_electric_kwh",
                    "kwh_per_km", "speed_error_pct", "em_speed_error_pct", "max_pressure_bar",
                    "messages_recorded", "real_time_factor"):
            if key in s:
                value = s[key]
                print(f"  {key:22s} {value:.4g}" if isinstance(value, float) else f"  {key:22s} {value}")
    else:
        print(f"hhbus run: {result.message}", file=sys.stderr)
        if result.out is not None:
            print(f"hhbus run: what was recorded is in {result.out}", file=sys.stderr)
    return result.code
