"""A sweep's design (issue 16): the spec's runs, each a plain configuration dict with its content
hash (`expand`): one at a time, a grid, or a Latin hypercube (`design_points`), and the stamp of
what besides the configuration decides a run's numbers (`context_stamp`).
"""
from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path

import numpy as np

from hhbus_analysis.catalogue import FILES, default_catalogue_directory
from hhbus_analysis.sweep.spec import SweepSpec
from hhbus_plant.maps.provenance import code_hashes, combined_hash

def design_points(spec: SweepSpec) -> list[dict]:
    """The parameter changes of each run, before the cycles (one_at_a_time: the nominal point first)."""
    if spec.design == "one_at_a_time":
        points = [{}]
        for name, values in spec.parameters.items():
            points += [{name: v} for v in values]
        return points
    if spec.design == "grid":
        names = list(spec.parameters)
        return [dict(zip(names, combo)) for combo in itertools.product(*(spec.parameters[n] for n in names))]
    from scipy.stats import qmc  # deferred: scipy.stats, a heavy import only the latin_hypercube design needs

    names = list(spec.parameters)
    unit = qmc.LatinHypercube(d=len(names), seed=spec.seed).random(spec.samples)
    lows = np.array([spec.parameters[n][0] for n in names])
    highs = np.array([spec.parameters[n][1] for n in names])
    scaled = qmc.scale(unit, lows, highs)
    return [{n: float(row[i]) for i, n in enumerate(names)} for row in scaled]


def config_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:24]


def context_stamp(params, catalogue_dir=None) -> dict:
    """What besides the configuration decides a run's numbers: the parameter files, the catalogue
    files and the physics code (maps.provenance.CODE_MODULES). Part of every run's hash."""
    directory = Path(catalogue_dir) if catalogue_dir is not None else default_catalogue_directory()
    digest = hashlib.sha256()
    for name in sorted(FILES.values()):
        digest.update(name.encode() + b"\0" + (directory / name).read_bytes())
    data = hashlib.sha256()  # every parameter YAML and fuzzy system of the data directory (dynamics.yaml too)
    for path in sorted(Path(params.source_directory).glob("*")):
        if path.suffix in (".yaml", ".fis"):
            data.update(path.name.encode() + b"\0" + path.read_bytes())
    return {"parameter_hash": params.source_hash, "data_hash": data.hexdigest()[:24],
            "catalogue_hash": digest.hexdigest()[:24], "code_hash": combined_hash(code_hashes())[:24]}


def expand(spec: SweepSpec, stamp: dict) -> list[dict]:
    """Every run of the spec: {"run_id", "cycle", "kernel", "settings", "changes", "stamp"}; run_ids unique."""
    runs, seen = [], set()
    for cycle in spec.cycles:
        for point in design_points(spec):
            changes = {**spec.base, **point}
            config = {"cycle": cycle, "kernel": spec.kernel, "settings": spec.settings, "changes": changes,
                      "stamp": stamp}
            run_id = config_hash(config)
            if run_id in seen:
                continue
            seen.add(run_id)
            runs.append({"run_id": run_id, **config})
    return runs
