"""The optimal map's file format: `<name>.npz` (the arrays) + `<name>.json` (metadata: provenance,
build settings, units, the npz's sha256, a summary), written atomically (hhbus_common.files);
reading, staleness (parameters or model code changed since the build, `provenance`) and
`load_map`, which refuses a stale map or rebuilds it. Computes none of the map's numbers: not in
`provenance.CODE_MODULES`."""
from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from hhbus_common.errors import MapError
from hhbus_common.files import atomic_write
from hhbus_plant.maps.build import build_optimal_map
from hhbus_plant.maps.lookup import FORMAT, FORMAT_VERSION, OptimalMap
from hhbus_plant.maps.provenance import changed_modules
from hhbus_plant.maps.search import DEFAULT_CHUNK_BYTES, DEFAULT_GRID, DEFAULT_MESH, FIELDS
from hhbus_plant.params import BusParameters, default_parameter_directory, load_parameters
REBUILD_COMMAND = "./hhbus maps build"


def _paths(path) -> tuple[Path, Path]:
    path = Path(path)
    base = path.with_suffix("") if path.suffix in (".npz", ".json") else path
    return base.with_suffix(".npz"), base.with_suffix(".json")


def default_map_path() -> Path:
    return default_parameter_directory() / "optimal_map.npz"


def save_map(omap: OptimalMap, path) -> tuple[Path, Path]:
    """Write `<path>.npz` (arrays) and `<path>.json` (metadata, with the npz's sha256), each
    atomically (temp file + os.replace), npz first so a reader never sees a sidecar without data."""
    npz_path, json_path = _paths(path)
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"axis_torque": omap.torque, "axis_speed": omap.speed, "axis_motor_fraction": omap.motor_fractions,
              "axis_pump_fraction": omap.pump_fractions, "feasible": omap.feasible}
    arrays.update({f"field_{k}": v for k, v in omap.fields.items()})
    arrays.update({f"table_{k}": np.asarray(v) for k, v in omap.tables.items()})
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    meta = dict(omap.metadata)
    meta["npz_file"] = npz_path.name
    meta["npz_sha256"] = hashlib.sha256(data).hexdigest()
    meta["fields"] = sorted(omap.fields)
    meta["summary"] = omap.summary()
    atomic_write(npz_path, data)
    atomic_write(json_path, (json.dumps(meta, indent=2, sort_keys=False) + "\n").encode())
    omap.metadata = meta
    return npz_path, json_path


def read_map(path) -> OptimalMap:
    """Read a map file pair without staleness checks (for `maps show`); MapError names the file."""
    npz_path, json_path = _paths(path)
    for p in (npz_path, json_path):
        if not p.is_file():
            raise MapError(f"{p}: optimal map file not found (build it with '{REBUILD_COMMAND}')")
    try:
        meta = json.loads(json_path.read_text())
    except (OSError, ValueError) as exc:
        raise MapError(f"{json_path}: map metadata is not valid JSON: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise MapError(f"{json_path}: not an hhbus optimal map (key 'format' must be {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise MapError(f"{json_path}: key 'format_version' = {meta.get('format_version')!r}, this code reads "
                       f"{FORMAT_VERSION}; rebuild with '{REBUILD_COMMAND}'")
    data = npz_path.read_bytes()
    if meta.get("npz_sha256") != hashlib.sha256(data).hexdigest():
        raise MapError(f"{npz_path}: contents do not match the sha256 recorded in {json_path.name} "
                       f"(corrupt or from another build); rebuild with '{REBUILD_COMMAND} --force'")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/format errors of a corrupt file
        raise MapError(f"{npz_path}: cannot read the map arrays: {exc}") from None
    need = ["axis_torque", "axis_speed", "axis_motor_fraction", "axis_pump_fraction", "feasible"]
    need += [f"field_{k}" for k in FIELDS]
    missing = [k for k in need if k not in arrays]
    if missing:
        raise MapError(f"{npz_path}: missing array '{missing[0]}' ({len(missing)} missing)")
    torque, speed = arrays["axis_torque"], arrays["axis_speed"]
    shape = (torque.size, speed.size)
    for k in need[4:]:
        if arrays[k].shape != shape:
            raise MapError(f"{npz_path}: array '{k}' has shape {arrays[k].shape}, the grid is {shape}")
    for k in need[:4]:
        a = arrays[k]
        if a.ndim != 1 or a.size < 2 or np.any(np.diff(a) <= 0) or not np.all(np.isfinite(a)):
            raise MapError(f"{npz_path}: axis '{k}' must be 1-D, finite and strictly increasing")
    if list(meta.get("build", {}).get("mesh", [])) != list(shape):
        raise MapError(f"{json_path}: key 'build.mesh' = {meta.get('build', {}).get('mesh')} does not match "
                       f"the arrays' grid {list(shape)} in {npz_path.name}")
    fields = {k: arrays[f"field_{k}"].astype(float) for k in FIELDS}
    tables = {k[len("table_"):]: v for k, v in arrays.items() if k.startswith("table_")}
    return OptimalMap(torque=torque.astype(float), speed=speed.astype(float),
                      motor_fractions=arrays["axis_motor_fraction"].astype(float),
                      pump_fractions=arrays["axis_pump_fraction"].astype(float), fields=fields,
                      feasible=arrays["feasible"].astype(bool), tables=tables, metadata=meta)


def staleness(meta: Mapping, params: BusParameters) -> list[str]:
    """What changed since the map was built (empty when it is current)."""
    reasons = []
    if meta.get("parameter_hash") != params.source_hash:
        reasons.append(f"the parameter files changed (map built from {meta.get('parameter_directory')} with hash "
                       f"{str(meta.get('parameter_hash'))[:12]}, now {params.source_directory} has "
                       f"{params.source_hash[:12]})")
    changed = changed_modules(meta.get("code", {}))
    if changed:
        reasons.append("the model code changed: " + ", ".join(changed))
    return reasons


def load_map(path=None, params: BusParameters | None = None, rebuild: bool = False,
             progress: Callable[[int, int], None] | None = None) -> OptimalMap:
    """Read a map and refuse it (MapError) if its parameters or model code differ from the
    current ones; with `rebuild=True` build it again with the recorded settings and save it."""
    params = params if params is not None else load_parameters()
    npz_path, _ = _paths(path if path is not None else default_map_path())
    try:
        omap = read_map(npz_path)
    except MapError:
        if not rebuild:
            raise
        omap = None
    reasons = staleness(omap.metadata, params) if omap is not None else ["no readable map"]
    if not reasons:
        return omap
    if not rebuild:
        raise MapError(f"{npz_path}: the optimal map is stale: {'; '.join(reasons)}. Rebuild it with "
                       f"'{REBUILD_COMMAND}' (or load with rebuild=True)")
    build = (omap.metadata.get("build", {}) if omap is not None else {})
    mesh = build.get("mesh", list(DEFAULT_MESH))
    grid = build.get("grid", list(DEFAULT_GRID))
    new = build_optimal_map(params, mesh[0], mesh[1], grid[0], grid[1], progress=progress,
                            chunk_bytes=int(build.get("chunk_bytes", DEFAULT_CHUNK_BYTES)))
    save_map(new, npz_path)
    return new

