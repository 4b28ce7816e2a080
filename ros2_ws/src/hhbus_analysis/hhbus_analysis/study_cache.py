"""A study's inputs read once per process (issue 26): the parameter set and the optimal map of a data
directory, kept while its files are unchanged.

`compare.run_variant` and `compare.bound_results` read the parameter YAMLs (pure-Python PyYAML: ~0.2 s a
set on this machine) and the map (.npz + .json, ~0.08 s) at every run; a compare of sort1 read them 12
times in each process. Here they are read at the first run of a process and handed out again while
every file they came from has the same size and modification time (a changed file is read again, so an
edited `--maps` copy is seen by the next run). The pool's forkserver runs one warm-up run
(hhbus_analysis.pool_warmup) before it forks the workers, so they start with both in memory.

What is handed out is what the loaders return: `BusParameters` is frozen; the `OptimalMap` is only read
by the strategies (its lazily built lookup tables are deterministic), so a run gives the same numbers
with a cached map as with a fresh one (tests/test_study_cache.py).
"""
from __future__ import annotations

import os
from pathlib import Path

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import HhbusError
from hhbus_plant.params import BusParameters, load_parameters

_PARAMETERS: dict = {}
_MAPS: dict = {}


def _stamp(paths) -> tuple:
    """(path, size, mtime_ns) of each existing file of `paths`: what says a file is unchanged."""
    out = []
    for path in paths:
        try:
            st = os.stat(path)
        except OSError:
            continue
        out.append((str(path), st.st_size, st.st_mtime_ns))
    return tuple(out)


def parameters(data=None) -> BusParameters:
    """`load_parameters(data)` (a DataDirectory, a path or None: the default), read again only when a
    YAML file of the directory changed."""
    data = DataDirectory.resolve(data, check=False)
    root = Path(data.root).resolve()
    key = (root, _stamp(sorted(root.glob("*.yaml"))))
    params = _PARAMETERS.get(key)
    if params is None:
        params = load_parameters(data)
        _PARAMETERS.clear()  # one directory at a time is the usual study; no growth over edits
        _PARAMETERS[key] = params
    return params


def optimal_map(data, params: BusParameters):
    """The optimal map of `data` checked against `params` (hhbus_plant.maps.load_map, which refuses a
    stale one), read again only when its files changed; None where it cannot be loaded (a stale or
    missing map): the caller's own loader then raises, or runs without it, as it would have."""
    from hhbus_plant.maps import load_map  # deferred as in hhbus_hst_ctrl.strategies

    data = DataDirectory.resolve(data, check=False)
    npz = Path(data.optimal_map)
    key = (_stamp((npz, npz.with_suffix(".json"))), params.source_hash, str(params.source_directory))
    if not key[0]:
        return None
    omap = _MAPS.get(key)
    if omap is None:
        try:
            omap = load_map(npz, params)
        except (HhbusError, OSError):
            return None
        _MAPS.clear()
        _MAPS[key] = omap
    return omap


def clear() -> None:
    """Forget everything read (the next run reads its files again)."""
    _PARAMETERS.clear()
    _MAPS.clear()


__all__ = ["parameters", "optimal_map", "clear"]
