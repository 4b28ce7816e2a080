"""`build_optimal_map`: the optimisation of thesis section 7.1 (figs 7.2-7.4) assembled into an
`OptimalMap` (axes, `search.search_optimum`, `search.optimum_fields`, the Appendix tables) with its
metadata (provenance, build settings, units). Orchestration only: the numbers come from `search`
and `tables`; not in `provenance.CODE_MODULES`."""
from __future__ import annotations

import datetime as _dt
import time
from typing import Callable

from hhbus_plant.maps.lookup import FORMAT, FORMAT_VERSION, OptimalMap
from hhbus_plant.maps.provenance import code_provenance
from hhbus_plant.maps.search import (DEFAULT_CHUNK_BYTES, DEFAULT_GRID, DEFAULT_MESH, FIELDS, map_axes,
                                     optimum_fields, search_optimum)
from hhbus_plant.maps.tables import TABLE_DOC, appendix_tables
from hhbus_plant.params import BusParameters


def build_optimal_map(params: BusParameters, torque_points=DEFAULT_MESH[0], speed_points=DEFAULT_MESH[1],
                      motor_fractions=DEFAULT_GRID[0], pump_fractions=DEFAULT_GRID[1],
                      progress: Callable[[int, int], None] | None = None,
                      chunk_bytes: int = DEFAULT_CHUNK_BYTES, tables: bool = True) -> OptimalMap:
    """The optimisation of section 7.1 over a (torque x speed) mesh and a (Dm x Dp) grid.

    Counts give uniform axes: torque (T_max/n .. T_max], speed (V_top/n .. V_top], Dm and Dp
    from each unit's min_displacement_fraction to 1; arrays give explicit axes (`search.map_axes`).
    `progress(done, total)` is called after each chunk of mesh points.
    """
    started = time.perf_counter()
    axes = map_axes(params, torque_points, speed_points, motor_fractions, pump_fractions)
    torque, speed, xm, xp = axes.torque, axes.speed, axes.motor_fractions, axes.pump_fractions
    res = search_optimum(params, torque, speed, xm, xp, chunk_bytes=chunk_bytes, progress=progress)
    search_s = time.perf_counter() - started
    fields, feasible = optimum_fields(params, torque, speed, xm, xp, res)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "parameter_hash": params.source_hash, "parameter_directory": params.source_directory,
        "code": code_provenance(),
        "build": {"mesh": [len(torque), len(speed)], "grid": [len(xm), len(xp)],
                  "chunk_bytes": int(chunk_bytes), "candidates": res.candidates,
                  "search_seconds": round(search_s, 3),
                  "build_seconds": round(time.perf_counter() - started, 3),
                  "criterion": "max total efficiency = wheel power / electric power (= min electric power)",
                  "quasi_static": True},
        "units": {"torque": "N*m (tractive, at the wheels)", "speed": "m/s (vehicle)",
                  "motor_fractions": "1", "pump_fractions": "1", **{f"field.{k}": u for k, u in FIELDS.items()}},
    }
    out = OptimalMap(torque=torque, speed=speed, motor_fractions=xm, pump_fractions=xp, fields=fields,
                     feasible=feasible, metadata=meta)
    if tables:
        out.tables.update(appendix_tables(params, motor_fractions=xm))
        meta["tables"] = TABLE_DOC
    meta["build"]["build_seconds"] = round(time.perf_counter() - started, 3)
    return out
