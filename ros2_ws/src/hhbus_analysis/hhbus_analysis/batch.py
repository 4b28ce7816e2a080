"""The batch entry point (issue 15): N scenarios of the in-process loop at once on a process pool.

A scenario is the run configuration of `hhbus_analysis.sweep` (`sweep.expand` makes them), a plain
dict {"run_id", "cycle", "kernel", "settings", "changes", "stamp"}, with one more kernel:
- `ideal`, `closed_loop`: a sweep run, `sweep.run_one` (its row);
- `variant`: one closed loop (thesis section 8: fuzzy driver, strategy, plant) of one variant of
  `compare.VARIANTS` on the HST: `changes` holds `strategy` (the variant), `plant_model` and the
  parameter overrides (the names and ranges of `sweep.PARAMETERS`; the bus changes, and the driver
  and strategy know it); `plant` optionally a `mismatch.PlantDraw` as a dict (the plant alone
  changes, the controllers keep the nominal parameters: the model-mismatch study); `seed` the plant's
  sensor-noise seed (None: the data directory's). Built by `scenario(...)`.
`run_batch(scenarios, workers=N)` validates every scenario before any work (`BatchError` naming the
scenario and the key), then runs them on a `concurrent.futures` pool with the 'forkserver' context
(workers=1: in this process) and returns their results in the scenarios' order, bit for bit what
`run_scenario` gives one by one (each run is deterministic and shares no state with another), but
for the timings `TIMING_KEYS`.
"""
from __future__ import annotations

import math
import multiprocessing
import time
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import replace
from typing import Callable

from hhbus_analysis import sweep
from hhbus_analysis.compare import with_plant_model
from hhbus_analysis.loop_choice import run_loop
from hhbus_analysis.plant_draws import PlantDraw, perturbed
from hhbus_analysis.study_pool import check_workers
from hhbus_analysis.sweep import apply_changes, config_hash, run_one
from hhbus_analysis.variants import variant as parse_variant
from hhbus_analysis.catalogue import load_catalogue
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import HhbusError
from hhbus_driver.cycles import load_cycle
from hhbus_driver.registry import make_named_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.dynamic_plant import make_plant
from hhbus_plant.params import PLANT_MODELS, load_parameters

VARIANT_KERNEL = "variant"
TIMING_KEYS = ("wall_s", "cpu_s")  # a result's keys that are measured, not computed
NOT_OVERRIDES = ("strategy", "plant_model")  # keys of `changes` that are not parameter overrides
POOL_CONTEXT = "forkserver"  # no fork of a process with threads (ROS, Dask); the server imports once
PRELOAD = ("hhbus_analysis.simulation", "hhbus_analysis.sweep", "hhbus_analysis.compare", "hhbus_driver.driver",
           "hhbus_hst_ctrl.strategies", "hhbus_plant.dynamic_plant",
           "hhbus_analysis.pool_warmup")  # the compiled loop's kernels loaded in the server, once for every worker


class BatchError(HhbusError):
    """A scenario names an unknown kernel, variant, plant model or parameter, or a value out of range."""


def scenario(cycle: str, strategy: str = "fuzzy", overrides: dict | None = None, plant_model: str = "dynamic",
             seed: int | None = None, dt: float = 0.01, plant=None) -> dict:
    """A `variant` scenario (module docstring); `plant`: a mismatch.PlantDraw or its dict. Not yet checked:
    `check_scenarios` (run_batch calls it) does that."""

    for key in NOT_OVERRIDES:
        if key in (overrides or {}):
            raise BatchError(f"scenario ({cycle}, {strategy}): override '{key}' is given by its own argument")
    draw = plant.as_dict() if hasattr(plant, "as_dict") else plant
    config = {"cycle": cycle, "kernel": VARIANT_KERNEL, "settings": {"dt": dt},
              "changes": {**(overrides or {}), "strategy": strategy, "plant_model": plant_model},
              "plant": draw, "seed": seed}
    return {"run_id": config_hash(config), **config}


class _Context:
    """What the runs of one process share, loaded once: the data directory, its parameters, the
    catalogue and the cycles (by name and step)."""

    def __init__(self, maps_dir=None, params=None, cycles=None, catalogue=None):

        self.data = DataDirectory.resolve(maps_dir)
        self._params, self._catalogue = params, catalogue
        self.sweep_cycles = dict(cycles or {})
        self._cycles: dict = {}

    @property
    def params(self):
        if self._params is None:
            self._params = load_parameters(self.data)
        return self._params

    @property
    def catalogue(self):
        if self._catalogue is None:
            self._catalogue = load_catalogue()
        return self._catalogue

    def cycle(self, name: str, dt: float):
        if (name, dt) not in self._cycles:
            self._cycles[(name, dt)] = load_cycle(name, dt=dt)
        return self._cycles[(name, dt)]


def _err(index: int, s, key: str, what: str) -> BatchError:
    label = f"{s.get('cycle')}, {s.get('changes', {}).get('strategy', s.get('kernel'))}" if isinstance(s, dict) else ""
    return BatchError(f"scenario {index} ({label}): key '{key}' {what}")


def check_scenarios(scenarios, context: _Context | None = None) -> list[dict]:
    """Every scenario checked (kernel, cycle, variant, plant model, overrides, draw, seed, dt) before any
    run: BatchError naming the first bad one. Returns them as a list."""

    context = context or _Context()
    out = list(scenarios)
    for i, s in enumerate(out):
        if not isinstance(s, dict):
            raise BatchError(f"scenario {i}: must be a scenario dict (batch.scenario or sweep.expand), got {s!r}")
        kernel = s.get("kernel")
        if kernel not in sweep.KERNELS + (VARIANT_KERNEL,):
            raise _err(i, s, "kernel", f"= {kernel!r} is not one of {', '.join(sweep.KERNELS + (VARIANT_KERNEL,))}")
        changes, settings = s.get("changes"), s.get("settings")
        if not isinstance(changes, dict) or not isinstance(settings, dict):
            raise _err(i, s, "changes", "and 'settings' must be mappings")
        dt = settings.get("dt")
        low, high = sweep.SETTINGS["dt"]
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not low <= dt <= high:
            raise _err(i, s, "settings.dt", f"= {dt!r} is out of range [{low:g}, {high:g}] s")
        if kernel != VARIANT_KERNEL:
            if s["cycle"] not in context.sweep_cycles:
                raise _err(i, s, "cycle", f"= {s['cycle']!r} is not among the sweep's loaded cycles")
            for k, v in changes.items():
                sweep.check_value(k, v, f"scenario {i}", f"changes.{k}", context.catalogue, kernel)
            continue
        try:
            context.cycle(s.get("cycle"), float(dt))
        except (HhbusError, TypeError) as exc:
            raise _err(i, s, "cycle", f"= {s.get('cycle')!r} is not a cycle: {exc}") from None
        variant = changes.get("strategy")
        try:
            chosen = parse_variant(variant)
        except HhbusError as exc:
            raise _err(i, s, "changes.strategy", f"names an {exc}") from None
        if not chosen.drives_hst:
            raise _err(i, s, "changes.strategy", f"= {variant!r} is not an HST variant (the batch runs the HST; "
                                                 "the electric and power-split buses go through compare)")
        if changes.get("plant_model") not in PLANT_MODELS:
            raise _err(i, s, "changes.plant_model", f"= {changes.get('plant_model')!r} is not one of "
                                                    f"{', '.join(PLANT_MODELS)}")
        for k, v in changes.items():
            if k in NOT_OVERRIDES:
                continue
            if k == "cycle" or (k in sweep.PARAMETERS and sweep.PARAMETERS[k].kind == "choice"):
                raise _err(i, s, f"changes.{k}", "is not a parameter override (give the cycle, strategy and "
                                                 "plant model as their own arguments)")
            sweep.check_value(k, v, f"scenario {i}", f"changes.{k}", context.catalogue, "closed_loop")
        draw = s.get("plant")
        if draw is not None:
            try:
                PlantDraw(**draw)
            except TypeError as exc:
                raise _err(i, s, "plant", f"is not a mismatch.PlantDraw: {exc}") from None
        seed = s.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise _err(i, s, "seed", f"must be a non-negative integer or None, got {seed!r}")
    return out


def _run_variant(s: dict, context: _Context) -> dict:
    """One `variant` scenario: the closed loop's summary (without the wall-clock real-time factor),
    its steps, wall time and CPU time (`wall_s`, `cpu_s`: the only keys that differ run to run)."""


    started, cpu_started = time.perf_counter(), time.process_time()
    changes, dt = s["changes"], float(s["settings"]["dt"])
    variant = changes["strategy"]
    overrides = {k: v for k, v in changes.items() if k not in NOT_OVERRIDES}
    bus = apply_changes(context.params, context.catalogue, overrides) if overrides else context.params
    chosen = parse_variant(variant)
    strategy_name, regeneration = chosen.strategy, chosen.regeneration
    model = with_plant_model(bus, changes["plant_model"]).plant.model
    cycle = context.cycle(s["cycle"], dt)
    data = context.data
    strategy = make_strategy(strategy_name, bus, dt, data=data, regeneration=regeneration)
    driver = make_named_driver(chosen.driver, bus, dt, data=data)
    plant_params = perturbed(bus, PlantDraw(**s["plant"])) if s.get("plant") is not None else bus
    if s.get("seed") is not None and plant_params.sensors is not None:
        plant_params = replace(plant_params, sensors=replace(plant_params.sensors, seed=int(s["seed"])))
    plant = make_plant(with_plant_model(plant_params, model), dt)
    result, used = run_loop(chosen, cycle, with_plant_model(bus, model), dt, strategy=strategy,
                            driver=driver, plant=plant, data=data)
    summary = {k: v for k, v in result.summary().items() if k != "real_time_factor"}
    return {"run_id": s.get("run_id"), **summary, "variant": variant, "plant_model": model, "loop": used,
            "plant": s["plant"]["index"] if s.get("plant") is not None else None,
            "steps": len(result.states) - 1, "wall_s": time.perf_counter() - started,
            "cpu_s": time.process_time() - cpu_started}


def run_scenario(s: dict, context: _Context | None = None) -> dict:
    """One scenario's result (a sweep row for the sweep kernels; `_run_variant`'s dict for `variant`)."""
    context = context or _Context()
    if s["kernel"] == VARIANT_KERNEL:
        return _run_variant(s, context)
    return run_one(s, context.params, context.sweep_cycles, context.catalogue)


_WORKER_CONTEXT: _Context | None = None


def init_worker(maps_dir, params, cycles, catalogue) -> None:
    """A pool worker's shared context (run_scenario_here reads it)."""
    global _WORKER_CONTEXT
    _WORKER_CONTEXT = _Context(maps_dir, params, cycles, catalogue)


def _run_in_worker(s: dict) -> dict:
    return run_scenario(s, _WORKER_CONTEXT)


def run_scenario_here(s: dict) -> dict:
    """run_scenario in this process's shared context (a pool worker's, `_init_worker`; else the
    default data directory's): a study_pool job."""
    global _WORKER_CONTEXT
    if _WORKER_CONTEXT is None:
        _WORKER_CONTEXT = _Context()
    return run_scenario(s, _WORKER_CONTEXT)


def run_batch(scenarios, workers: int | None = 1, maps_dir=None, params=None, cycles=None, catalogue=None,
              on_result: Callable | None = None) -> list[dict]:
    """Run the scenarios, `workers` at once (None: one per core; 1: in this process, one after the
    other) and return their results in order. `maps_dir`: the data directory (default maps/);
    `params`, `cycles` (name -> DrivingCycle, for the sweep kernels), `catalogue`: the shared inputs,
    loaded from the data directory when None. `on_result(index, result)` is called as each finishes."""
    workers = check_workers(workers)
    context = _Context(maps_dir, params, cycles, catalogue)
    todo = check_scenarios(scenarios, context)
    results: list = [None] * len(todo)
    if workers == 1 or len(todo) <= 1:
        for i, s in enumerate(todo):
            results[i] = run_scenario(s, context)
            if on_result is not None:
                on_result(i, results[i])
        return results
    mp_context = multiprocessing.get_context(POOL_CONTEXT)
    mp_context.set_forkserver_preload(list(PRELOAD))  # each worker forks from a server that imported them
    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp_context,
                               initializer=init_worker,
                               initargs=(context.data, params, context.sweep_cycles, catalogue))
    try:
        index = {pool.submit(_run_in_worker, s): i for i, s in enumerate(todo)}
        pending = set(index)
        while pending:
            done, pending = wait(pending, return_when=FIRST_EXCEPTION)
            for future in done:
                results[index[future]] = future.result()  # a failed run raises here; the rest is cancelled
                if on_result is not None:
                    on_result(index[future], results[index[future]])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results


def steps_per_second(results: list[dict], wall_s: float) -> float:
    """Closed-loop steps of the `variant` results per second of `wall_s`."""
    steps = sum(r.get("steps", 0) for r in results)
    return steps / wall_s if wall_s > 0 else math.nan


__all__ = ["BatchError", "scenario", "check_scenarios", "run_scenario", "run_scenario_here", "run_batch", "check_workers",
           "steps_per_second", "VARIANT_KERNEL"]
