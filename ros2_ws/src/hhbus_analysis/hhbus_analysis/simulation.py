"""The in-process closed loop: cycle -> fuzzy driver -> strategy -> plant, no ROS.

It runs the very same core objects as the node graph, in the step order of
docs/ARCHITECTURE.md, so the lockstep graph must reproduce its plant states exactly.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, fields

import numpy as np

from hhbus_analysis.control_quality import STATE_COLUMNS
from hhbus_analysis.metrics import summarize
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.dynamic_plant import make_plant
from hhbus_common.signals import (CycleReferenceSample, DriverCommandSample, HstCommandSample,
                                 PlantStateSample)


@dataclass
class ClosedLoopResult:
    cycle_name: str
    strategy: str
    dt: float
    references: list = field(default_factory=list)       # CycleReferenceSample, steps 0..N-1
    driver_commands: list = field(default_factory=list)  # DriverCommandSample, steps 0..N-1
    hst_commands: list = field(default_factory=list)     # HstCommandSample, steps 0..N-1
    states: list = field(default_factory=list)           # PlantStateSample, steps 0..N
    wall_time: float = 0.0
    plant: object = None                                 # the plant, for its energy balance

    def series(self, name: str, source: str = "states") -> np.ndarray:
        """One field over the run as an array, e.g. series('vehicle_speed')."""
        return np.array([getattr(s, name) for s in getattr(self, source)])

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: self.series(f.name) for f in fields(PlantStateSample)}

    @property
    def real_time_factor(self) -> float:
        simulated = (len(self.states) - 1) * self.dt
        return simulated / self.wall_time if self.wall_time > 0 else float("inf")

    def summary(self, mode: str = "inprocess") -> dict:
        """summary.json keys (issue 6), pairing state k+1 with the commands of step k."""
        # through `series`, so a result held as arrays (hhbus_analysis.compiled_loop) summarises alike
        col = lambda name: self.series(name)[1:]  # noqa: E731
        return summarize(
            cycle=self.cycle_name, strategy=self.strategy, mode=mode, rate_hz=1.0 / self.dt,
            time=col("time"), vehicle_speed=col("vehicle_speed"),
            reference_speed=np.append(self.series("reference_speed", "references")[1:], np.nan),
            distance=col("distance"), energy_electric=col("energy_electric"),
            energy_wheel_positive=col("energy_wheel_positive"), emotor_speed=col("emotor_speed"),
            optimal_emotor_speed=self.series("reference_emotor_speed", "hst_commands"),
            tractive_torque=col("tractive_torque"), pressure=col("pressure"),
            limit_violations=col("limit_violations"), valve_mode=col("valve_mode"),
            control=self.control_arrays(col), real_time_factor=self.real_time_factor)

    def control_arrays(self, col) -> dict:
        """summarize's `control` (issue 24): the state columns control_quality needs beyond the
        metrics', and the plant's relief cracking pressure (None where the plant has no HST)."""
        transmission = getattr(getattr(self.plant, "params", None), "transmission", None)
        return {name: col(name) for name in STATE_COLUMNS} | {"relief_pressure": getattr(transmission, "relief_pressure", None)}


def run_closed_loop(cycle, strategy_name: str, params, dt: float | None = None, optimal_map=None,
                    progress=None, driver=None, strategy=None, plant=None, data=None) -> ClosedLoopResult:
    """Run the cycle to its end; `cycle` is resampled to `dt` (default: the cycle's own step).
    `driver`, `strategy` and `plant` default to the fuzzy driver, `strategy_name` and the HST plant;
    the driver's and the strategy's files come from `data` (a DataDirectory; default: the
    directory `params` came from)."""
    dt = float(dt if dt is not None else cycle.dt)
    if abs(cycle.dt - dt) > 1e-12:
        cycle = cycle.resample(dt)
    if driver is None:
        driver = make_driver(params, dt, data=data)
    if strategy is None:
        strategy = make_strategy(strategy_name, params, dt, optimal_map=optimal_map, data=data)
    if plant is None:
        # params.plant.model (dynamic | quasi_static); both have the accumulator's valve modes
        plant = make_plant(params, dt)
    result = ClosedLoopResult(cycle_name=cycle.name, strategy=strategy_name, dt=dt, plant=plant)
    state = plant.initial_state()
    result.states.append(state)
    n = len(cycle)
    # the bound methods and the result lists, looked up once (the loop's own cost per step)
    reference_at, drive, control, advance = cycle.reference, driver.command, strategy.command, plant.step
    references, driver_commands, hst_commands, states = (result.references, result.driver_commands,
                                                         result.hst_commands, result.states)
    start = _time.perf_counter()
    for k in range(n):
        reference: CycleReferenceSample = reference_at(k)
        command: DriverCommandSample = drive(reference, state)
        hst: HstCommandSample = control(state)
        state = advance(command, hst, reference.road_grade)
        references.append(reference)
        driver_commands.append(command)
        hst_commands.append(hst)
        states.append(state)
        if progress is not None and (k % 100 == 0 or k == n - 1):
            progress(k + 1, n)
    result.wall_time = _time.perf_counter() - start
    return result
