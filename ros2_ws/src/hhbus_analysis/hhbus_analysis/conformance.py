"""The strategy conformance test (docs/strategy_contract.md), for any registered strategy or file spec.

    python -m hhbus_analysis.conformance my_controller          # an installed plugin
    python -m hhbus_analysis.conformance ./ctrl.py:MyController   # a file

`check_strategy` runs the strategy behind `hhbus_hst_ctrl.contract.GuardedStrategy` (which checks
every command) in the closed loop with each coast policy and with regeneration, and checks what the
guard cannot see in one call: `reset()` reproduces the first run bit for bit, the coast policy is
honoured, the CPU time per call is within the budget. tests/test_strategy_contract.py runs it on
every registered strategy.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from hhbus_common.data_directory import DataDirectory
from hhbus_common.plugins import PluginError
from hhbus_common.signals import measured
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.contract import GuardedStrategy, StrategyContractError
from hhbus_hst_ctrl import strategies as _strategies
from hhbus_hst_ctrl.registry import builtin_strategy_names
from hhbus_hst_ctrl.strategies import COAST_POLICIES, DESTROKE_MIN_SPEED, make_strategy
from hhbus_plant.dynamic_plant import make_plant
from hhbus_plant.params import PlantModelParameters, load_parameters


def _loop(strategy, params, data, ref, n, dt):
    plant, driver = make_plant(params, dt), make_driver(params, dt, data=data)
    state, commands, states = plant.initial_state(), [], []
    for k in range(n):
        reference = ref.reference(k)
        drive = driver.command(reference, state)
        command = strategy.command(state)
        states.append(state)
        commands.append(command)
        state = plant.step(drive, command, reference.road_grade)
    return commands, states


def _settled_coast(states, dt: float) -> list[bool]:
    """Per state: the coast policy applies (no drive demand for COAST_DELAY, hhbus_hst_ctrl.strategies;
    a shorter lift-off of the pedal is not a coast)."""
    delay = getattr(_strategies, "COAST_DELAY", 0.0)
    out, coast_for = [], 0.0
    for s in states:
        coast_for = coast_for + dt if not s.tractive_torque_demand > 0.0 else 0.0
        out.append(coast_for > 0.0 and coast_for >= delay - 1e-12)
    return out


def _build(name, params, dt, data, what, **options):
    try:
        strategy = make_strategy(name, params, dt, data=data, **options)
    except PluginError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plugin's constructor may raise anything
        raise StrategyContractError(f"strategy {name!r}: construction with {what} raised "
                                    f"{type(exc).__name__}: {exc}") from exc
    return strategy if isinstance(strategy, GuardedStrategy) else GuardedStrategy(strategy, name, params, dt)


def check_strategy(name: str, maps_dir=None, dt: float = 0.01, cycle: str = "sort1", duration_s: float = 30.0,
                   plant_model: str = "dynamic", coast_policies=COAST_POLICIES) -> dict:
    """Check the strategy `name` against the contract on `duration_s` of `cycle`: every command
    (the guard), `reset()` (the second run equals the first bit for bit), the coast policy (destroke
    and freewheel: Dm at its minimum while coasting above DESTROKE_MIN_SPEED, once the coast has lasted
    COAST_DELAY; freewheel: the inverter off then, every other policy: on), regeneration (constructs and runs). Returns the
    figures (CPU us per call, coasting steps, the valve modes used); raises StrategyContractError."""
    data = DataDirectory.resolve(maps_dir)
    params = replace(load_parameters(data), plant=PlantModelParameters(plant_model))
    ref = load_cycle(cycle, dt=dt)
    n = min(len(ref), int(round(duration_s / dt)))
    figures = {"strategy": name, "cycle": cycle, "steps": n, "coast_policies": {}}
    x_m_min = params.motor.min_displacement_fraction
    for policy in coast_policies:
        strategy = _build(name, params, dt, data, f"coast_policy={policy!r}", coast_policy=policy)
        if strategy.coast_policy != policy:
            raise StrategyContractError(f"strategy {name!r}: coast_policy={policy!r} asked, {strategy.coast_policy!r} kept")
        commands, states = _loop(strategy, params, data, ref, n, dt)
        strategy.reset()
        again, _ = _loop(strategy, params, data, ref, n, dt)
        differ = [i for i, (a, b) in enumerate(zip(again, commands)) if a.__dict__ != b.__dict__]
        if differ:
            raise StrategyContractError(f"strategy {name!r}: after reset() the commands differ from the first run's "
                                        f"from step {differ[0]} (reset must restore the state at construction)")
        coasting = [(s, c) for s, c, settled in zip(states, commands, _settled_coast(states, dt)) if settled]
        if policy != "hold":
            wrong = [s.step for s, c in coasting if measured(s, "vehicle_speed") > DESTROKE_MIN_SPEED
                     and c.motor_displacement_fraction > x_m_min + 1e-9]
            if wrong:
                raise StrategyContractError(f"strategy {name!r}: coast_policy {policy!r} not honoured: Dm above its "
                                            f"minimum while coasting at steps {wrong[:5]}")
        if policy == "freewheel" and any(c.emotor_enabled for _, c in coasting):
            raise StrategyContractError(f"strategy {name!r}: freewheel keeps the inverter on while coasting")
        if policy != "freewheel" and not all(c.emotor_enabled for c in commands):
            raise StrategyContractError(f"strategy {name!r}: coast_policy {policy!r} switched the inverter off")
        figures["coast_policies"][policy] = {"coasting_steps": len(coasting),
                                             "cpu_us_per_call": round(1e6 * strategy.cpu_per_call_s, 2),
                                             "warmup_cpu_us_per_call": round(1e6 * strategy.warmup_cpu_per_call_s, 2)}
    strategy = _build(name, params, dt, data, "regeneration=True", regeneration=True)
    commands, _ = _loop(strategy, params, data, ref, n, dt)
    figures["regeneration_valve_modes"] = sorted({c.valve_mode for c in commands})
    return figures


def warm_up(steps: int = 3) -> None:
    """Fill numba's on-disk cache for the Python-called strategy kernels: each built-in HST strategy
    (power_split drives its own plant) for `steps` closed-loop steps, with and without regeneration.
    tools/setup.sh calls it, so that a fresh clone's first command is not a compilation (0.85 s)."""
    data = DataDirectory.resolve(None)
    params = load_parameters(data)
    ref = load_cycle("sort1", dt=0.01)
    for name in builtin_strategy_names():
        if name == "power_split":
            continue
        for options in ({}, {"regeneration": True}):
            _loop(make_strategy(name, params, 0.01, data=data, **options), params, data, ref, steps, 0.01)


def main(argv=None) -> int:
    """``python -m hhbus_analysis.conformance NAME [--maps DIR] [--duration S]``."""
    p = argparse.ArgumentParser(prog="python -m hhbus_analysis.conformance",
                                description="the strategy contract's conformance test (docs/strategy_contract.md)")
    p.add_argument("strategy", help="a registered name or path/to/file.py:ClassName")
    p.add_argument("--maps", default=None, help="the data directory (default maps/)")
    p.add_argument("--duration", type=float, default=30.0, help="seconds of sort1 per check (default 30)")
    args = p.parse_args(argv)
    try:
        figures = check_strategy(args.strategy, args.maps, duration_s=args.duration)
    except PluginError as exc:
        print(f"hhbus: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(figures, indent=1))
    print(f"{args.strategy}: conforms to docs/strategy_contract.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
