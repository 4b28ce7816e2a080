"""The power split's optimisation map (issue 17): section 7.1's search over the power split's
control variables, in the same file format as the HST's map (`store`: npz + JSON, `OptimalMap`).

Axes: the HST map's torque x speed mesh (`search.map_axes`, so the two maps compare point by
point, fig 7.4 side by side), unit B's fraction (`motor_fractions`) and unit A's (`pump_fractions`)
with 0 first: unit A at 0 is the lock-up, the mechanical mode. At every mesh point every split
candidate (`power_split.evaluate_split`) and the lock-up (`power_split.evaluate_lockup`) are tried,
every limit checked (circulating power included), and the one of least electric power is kept
with every variable. `motor_*` fields are unit B's, `pump_*` unit A's, `hst_efficiency` the
variator's.

Provenance: the parameter hash covers power_split.yaml with the bus's parameter files, the code
block the modules that compute this map's numbers (`POWER_SPLIT_MODULES`: the transmission, this
search, the unit and e-motor loss models, the mesh axes and `hst`, whose max_tractive_torque sets the
torque axis; not the HST map's own search and tables); `load_power_split_map` refuses a map that
either changed since.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import time
from pathlib import Path

import numpy as np

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import MapError
from hhbus_plant import power_split as _ps
from hhbus_plant.maps.lookup import OptimalMap
from hhbus_plant.maps.provenance import HASH_SCHEME, code_provenance, module_path, source_hash
from hhbus_plant.maps.search import DEFAULT_MESH, FIELDS, map_axes
from hhbus_plant.maps.store import FORMAT, FORMAT_VERSION, read_map
from hhbus_plant.params import BusParameters

MAP_FILE = "power_split_map.npz"  # with its .json sidecar
DEFAULT_SPLIT_GRID = (46, 46)  # unit B x unit A (the lock-up is added to unit A's axis)
REBUILD_COMMAND = "tools/env.sh python -m hhbus_plant.maps.power_split [--maps DIR]"
POWER_SPLIT_MODULES = ("hhbus_plant.power_split", "hhbus_plant.maps.power_split", "hhbus_plant.hydraulic_units",
                       "hhbus_plant.components.wilson", "hhbus_plant.emotor", "hhbus_plant.maps.search", "hhbus_plant.hst",
                       "hhbus_plant.hst_point", "hhbus_plant.plant_kernels",
                       "hhbus_plant.power_split_kernel")


def default_power_split_map_path(directory=None) -> Path:
    return Path(DataDirectory.resolve(directory, check=False).root) / MAP_FILE


def parameter_hash(params: BusParameters, split: _ps.PowerSplitParameters) -> str:
    """The bus's parameter hash and power_split.yaml's, combined."""
    return hashlib.sha256(f"{params.source_hash}\n{split.source_hash}".encode()).hexdigest()


def power_split_code_hashes() -> dict[str, str]:
    return {m: source_hash(module_path(m).read_text(encoding="utf-8"), m) for m in POWER_SPLIT_MODULES}


def split_axes(params: BusParameters, motor_fractions=DEFAULT_SPLIT_GRID[0], pump_fractions=DEFAULT_SPLIT_GRID[1]):
    """Unit B's fractions (its minimum .. 1) and unit A's: 0 (the lock-up), then its minimum .. 1."""
    xb = np.linspace(params.motor.min_displacement_fraction, 1.0, int(motor_fractions))
    xa = np.concatenate([[0.0], np.linspace(params.pump.min_displacement_fraction, 1.0, int(pump_fractions))])
    return xb, xa


def search_power_split(params: BusParameters, split: _ps.PowerSplitParameters, torque, speed, xb, xa, progress=None,
                       lockup: bool = True):
    """(best unit-B index, best unit-A index (0 = lock-up), electric power) over the mesh; -1 and +inf
    where nothing is feasible. One torque row at a time (nv x nB x nA candidates). `lockup=False`:
    the splitting mode alone (docs/power_split.md's study of the variator branch)."""
    nT, nv = len(torque), len(speed)
    best_b = np.full((nT, nv), -1)
    best_a = np.full((nT, nv), -1)
    best_pe = np.full((nT, nv), np.inf)
    locked = _ps.evaluate_lockup(params, split, torque[:, None], speed[None, :])
    lock_pe = np.where(locked.feasible & lockup, locked.electric_power, np.inf)
    v4, b4, a4 = speed[:, None, None], xb[None, :, None], xa[None, None, 1:]
    for i, t in enumerate(torque):
        point = _ps.evaluate_split(params, split, t, v4, b4, a4)
        pe = np.where(point.feasible, point.electric_power, np.inf).reshape(nv, -1)
        flat = np.argmin(pe, axis=1)
        row_pe = pe[np.arange(nv), flat]
        use_lock = lock_pe[i] <= row_pe
        best_pe[i] = np.where(use_lock, lock_pe[i], row_pe)
        b_index, a_index = np.divmod(flat, len(xa) - 1)
        best_b[i] = np.where(use_lock, len(xb) - 1, b_index)
        best_a[i] = np.where(use_lock, 0, a_index + 1)
        if progress is not None:
            progress(i + 1, nT)
    none = ~np.isfinite(best_pe)
    best_b[none], best_a[none] = -1, -1
    return best_b, best_a, best_pe


def optimum_point(params, split, torque, speed, xb_opt, xa_opt):
    """Every variable at the chosen (unit B, unit A) fractions; unit A = 0 is the lock-up."""
    tt, vv = np.broadcast_arrays(np.asarray(torque, float)[:, None], np.asarray(speed, float)[None, :])
    locked = _ps.evaluate_lockup(params, split, tt, vv)
    splitting = _ps.evaluate_split(params, split, tt, vv, np.where(np.isfinite(xb_opt), xb_opt, 1.0),
                                   np.where(xa_opt > 0, xa_opt, 1.0))
    lock = xa_opt == 0.0
    return {name: np.where(lock, getattr(locked, name), getattr(splitting, name))
            for name in FIELDS if name not in ("motor_displacement_fraction", "pump_displacement_fraction")}


def build_power_split_map(params: BusParameters, split: _ps.PowerSplitParameters | None = None,
                          torque_points=DEFAULT_MESH[0], speed_points=DEFAULT_MESH[1],
                          motor_fractions=DEFAULT_SPLIT_GRID[0], pump_fractions=DEFAULT_SPLIT_GRID[1],
                          progress=None, lockup: bool = True) -> OptimalMap:
    """The power split's optimum on the HST map's mesh (module docstring); `lockup=False` leaves the
    mechanical mode out (the splitting mode's own optimum, a study; not the map the strategy reads)."""
    split = split or _ps.load_power_split(params.source_directory)
    started = time.perf_counter()
    axes = map_axes(params, torque_points, speed_points)
    torque, speed = axes.torque, axes.speed
    xb, xa = split_axes(params, motor_fractions, pump_fractions)
    best_b, best_a, best_pe = search_power_split(params, split, torque, speed, xb, xa, progress, lockup=lockup)
    found = best_b >= 0
    xb_opt = np.where(found, xb[np.maximum(best_b, 0)], np.nan)
    xa_opt = np.where(found, xa[np.maximum(best_a, 0)], np.nan)
    fields = optimum_point(params, split, torque, speed, xb_opt, xa_opt)
    fields = {k: np.where(found, np.asarray(v, float), np.nan) for k, v in fields.items()}
    fields["motor_displacement_fraction"], fields["pump_displacement_fraction"] = xb_opt, xa_opt
    if not np.allclose(fields["electric_power"][found], best_pe[found], rtol=1e-9, atol=1e-6):
        raise MapError("power split map: the optimum's re-evaluation differs from the search")
    commit = code_provenance()
    code = {"git_describe": commit["git_describe"], "git_commit": commit["git_commit"], "hash_scheme": HASH_SCHEME,
            "modules": power_split_code_hashes()}
    candidates = len(torque) * len(speed) * (len(xb) * (len(xa) - 1) + 1)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "transmission": "power_split" if lockup else "power_split (splitting mode alone)",
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "parameter_hash": parameter_hash(params, split), "parameter_directory": params.source_directory,
        "code": code,
        "build": {"mesh": [len(torque), len(speed)], "grid": [len(xb), len(xa)], "candidates": candidates,
                  "build_seconds": round(time.perf_counter() - started, 3),
                  "criterion": "min electric power over the split candidates and the lock-up (unit A = 0)",
                  "quasi_static": True},
        "units": {"torque": "N*m (tractive, at the wheels)", "speed": "m/s (vehicle)",
                  "motor_fractions": "1 (unit B, on the sun)", "pump_fractions": "1 (unit A, on the input; 0 = lock-up)",
                  **{f"field.{k}": u for k, u in FIELDS.items()}},
    }
    return OptimalMap(torque=torque, speed=speed, motor_fractions=xb, pump_fractions=xa, fields=fields,
                      feasible=found, metadata=meta)


def power_split_staleness(meta, params: BusParameters, split: _ps.PowerSplitParameters) -> list[str]:
    """What changed since the power split's map was built (empty when it is current)."""
    reasons = []
    if meta.get("transmission") != "power_split":
        reasons.append("not a power-split map")
    if meta.get("parameter_hash") != parameter_hash(params, split):
        reasons.append("the parameter files (or power_split.yaml) changed")
    code = meta.get("code", {})
    old = code.get("modules", {}) if code.get("hash_scheme") == HASH_SCHEME else {}
    changed = [m for m, h in power_split_code_hashes().items() if old.get(m) != h]
    if changed:
        reasons.append("the model code changed: " + ", ".join(changed))
    return reasons


def load_power_split_map(params: BusParameters, split: _ps.PowerSplitParameters | None = None,
                         path=None) -> OptimalMap:
    """Read the power split's map (default: power_split_map.npz of the parameters' directory),
    refusing a stale one (MapError naming the file and what changed)."""
    split = split or _ps.load_power_split(params.source_directory)
    path = Path(path) if path is not None else default_power_split_map_path(params.source_directory)
    omap = read_map(path)
    reasons = power_split_staleness(omap.metadata, params, split)
    if reasons:
        raise MapError(f"{path}: the power-split map is stale: {'; '.join(reasons)}. Rebuild it with "
                       f"'{REBUILD_COMMAND}'")
    return omap


__all__ = ["DEFAULT_SPLIT_GRID", "MAP_FILE", "POWER_SPLIT_MODULES", "build_power_split_map",
           "default_power_split_map_path", "load_power_split_map", "power_split_staleness",
           "search_power_split", "split_axes"]


def main(argv=None) -> int:
    """Build the power split's map of a data directory and write DIR/power_split_map.{npz,json}."""
    import argparse
    import sys

    # kept here: this module is hashed into the power split map's provenance (POWER_SPLIT_MODULES, as
    # its syntax tree); moving these to the top would make every built map stale. Nothing deferred
    # (the module's top loads all three modules already)
    from hhbus_common.errors import HhbusError
    from hhbus_plant.maps.store import save_map
    from hhbus_plant.params import load_parameters

    parser = argparse.ArgumentParser(prog="python -m hhbus_plant.maps.power_split", description=main.__doc__)
    parser.add_argument("--maps", default=None, metavar="DIR", help="data directory (default: the repository's maps/)")
    args = parser.parse_args(argv)
    try:
        params = load_parameters(args.maps)
        omap = build_power_split_map(params)
        npz, _ = save_map(omap, default_power_split_map_path(params.source_directory))
    except HhbusError as exc:
        print(f"hhbus: error: {exc}", file=sys.stderr)
        return 2
    share = float((omap.fields["pump_displacement_fraction"][omap.feasible] == 0.0).mean())
    print(f"wrote {npz} ({omap.metadata['build']['build_seconds']:.1f} s; lock-up at {100 * share:.1f} % of the feasible points)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
