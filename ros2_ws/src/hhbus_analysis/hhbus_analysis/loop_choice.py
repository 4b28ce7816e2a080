"""Which loop runs a variant (issue 26): the compiled loop (`hhbus_analysis.compiled_loop`) wherever
its `compiled_support(variant, params)` says the variant compiles, the Python objects
(`hhbus_analysis.simulation.run_closed_loop`) else. Both give a ClosedLoopResult; the compiled loop
equals the objects' loop to the last bit (tests/test_compiled_loop.py, tests/test_compare_loop.py),
so a study's numbers do not depend on the loop it ran on, only its time does.

compare.run_variant, the batch (compare's mismatch study) and the sweep's `closed_loop` kernel run
through `run_loop`, which also names the loop it used (`"compiled"` or `"objects"`, the summary's
`loop`). `loop="objects"` (or the environment's HHBUS_LOOP=objects, which worker processes inherit)
forces the objects: bench/studies.py measures both in one process.
"""
from __future__ import annotations

import os

from hhbus_analysis import compiled_loop
from hhbus_analysis.simulation import ClosedLoopResult, run_closed_loop
from hhbus_analysis.variants import Variant
from hhbus_common.errors import ArgumentError
from hhbus_common.signals import DriverCommandSample, HstCommandSample
from hhbus_plant.dynamic_plant import sample_from_row

COMPILED, OBJECTS, AUTO = "compiled", "objects", "auto"
LOOPS = (AUTO, COMPILED, OBJECTS)
LOOP_ENV = "HHBUS_LOOP"


def requested(loop: str | None = None) -> str:
    """The loop asked for: `loop`, else $HHBUS_LOOP, else "auto"; ArgumentError for another name."""
    chosen = loop or os.environ.get(LOOP_ENV) or AUTO
    if chosen not in LOOPS:
        raise ArgumentError(f"loop {chosen!r} (argument --loop or ${LOOP_ENV}) is not one of {', '.join(LOOPS)}")
    return chosen


def _default_only(v: Variant, params) -> str | None:
    """compiled_support of the compiled loop of issue 15 (the default variant only), where
    compiled_loop has no `compiled_support` of its own."""
    if (v.strategy, v.driver, v.transmission, v.regeneration) != ("fuzzy", "ours", "hst", False) or not v.builtin:
        return f"variant {v.name!r} has no compiled step (the compiled loop covers fuzzy with our driver)"
    if v.coast_policy not in (None, "hold", "destroke"):
        return f"coast policy {v.coast_policy!r} has no compiled step"
    if params.plant.model != "dynamic":
        return f"plant model {params.plant.model!r} is not the compiled dynamic plant"
    return None


def compiled_reason(v: Variant, params, plant=None) -> str | None:
    """None when `v` on `params` runs in the compiled loop (`params.plant.model` the model of `plant`,
    which may be built on other parameters: the mismatch study; a DynamicPlant(compiled=False) is
    refused); else why not."""
    support = getattr(compiled_loop, "compiled_support", None)
    reason = support(v, params) if support is not None else _default_only(v, params)
    if reason is None and plant is not None and getattr(plant, "compiled", True) is False:
        reason = f"plant {type(plant).__name__} has no compiled step"
    return reason


def run_loop(v: Variant, cycle, params, dt: float, *, driver, strategy, plant, data=None,
             loop: str | None = None) -> tuple[ClosedLoopResult, str]:
    """`v` on `cycle` at `dt` with these fresh objects (the driver and strategy built on `params`, the
    plant possibly on other parameters: the mismatch study): (its ClosedLoopResult, the loop used).
    `loop`: see `requested`; "compiled" for a variant that does not compile is an ArgumentError."""
    chosen = requested(loop)
    reason = compiled_reason(v, params, plant) if chosen != OBJECTS else "the objects were asked for"
    if reason is None and getattr(getattr(strategy, "reference", None), "map", False) is None:
        reason = "the strategy runs without an optimal map (the compiled loop reads its tables)"
    if reason is not None:
        if chosen == COMPILED:
            raise ArgumentError(f"--loop compiled: variant {v.name!r}: {reason}")
        return run_closed_loop(cycle, v.strategy, params, dt, driver=driver, strategy=strategy, plant=plant), OBJECTS
    dt = float(dt)
    if abs(cycle.dt - dt) > 1e-12:
        cycle = cycle.resample(dt)
    loop_objects = (cycle, driver, strategy, plant)
    if getattr(compiled_loop, "compiled_support", None) is not None:
        run = compiled_loop.run_compiled(cycle, params, dt, data=data, variant=v, loop=loop_objects)
    else:
        run = compiled_loop.run_compiled(cycle, params, dt, data=data, loop=loop_objects)
    result = run.closed_loop() if hasattr(run, "closed_loop") else _as_closed_loop(run, cycle, v.strategy)
    result.strategy = v.strategy
    return result, COMPILED


def _as_closed_loop(run, cycle, strategy_name: str) -> ClosedLoopResult:
    """A compiled run as a ClosedLoopResult of samples (where compiled_loop has no `closed_loop()`)."""
    result = ClosedLoopResult(cycle_name=run.cycle_name, strategy=strategy_name, dt=run.dt, wall_time=run.wall_time,
                              plant=run.plant)
    result.states = [sample_from_row(row) for row in run.states]
    result.references = [cycle.reference(k) for k in range(len(cycle))]
    result.driver_commands = [DriverCommandSample(step=k, accelerator_pedal=float(a), brake_pedal=float(b),
                                                  pedal_compression=float(c))
                              for k, (a, b, c) in enumerate(run.driver_commands)]
    result.hst_commands = [HstCommandSample(step=k, motor_displacement_fraction=float(m),
                                            pump_displacement_fraction=float(p), reference_emotor_speed=float(w),
                                            emotor_enabled=bool(e))
                           for k, (m, p, w, e) in enumerate(run.hst_commands[:, :4])]
    return result


__all__ = ["run_loop", "compiled_reason", "requested", "LOOPS", "COMPILED", "OBJECTS", "AUTO", "LOOP_ENV"]
