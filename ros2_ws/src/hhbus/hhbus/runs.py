"""Runs as Python objects: `simulate` one in-process, `load_run` one from its directory or bag,
`compare` several variants (docs/api.md)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from hhbus_analysis import compare as _compare
from hhbus_analysis import run_plots
from hhbus_analysis.variants import NAMED, REGEN_SUFFIX, split_regeneration, variant
from hhbus_bringup.bag import bag_dir
from hhbus_bringup.inprocess_bag import write_run_bag
from hhbus_bringup.report import load_bag_series
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError
from hhbus_common.signals import DriverCommandSample, HstCommandSample
from hhbus_driver.cycles import DrivingCycle
from hhbus_hst_ctrl.registry import strategy_names
from hhbus_plant.params import load_parameters


@dataclass
class Run:
    """One run: `summary` (summary.json's keys), `states` (every PlantState field over steps 0..N,
    arrays), `commands` (the HstCommand fields), `driver` (the DriverCommand fields), `balance`
    (the plant's energy balance, J; simulated runs only), `result` (the ClosedLoopResult of a
    simulated run), `path` (the directory of a loaded one)."""
    name: str
    summary: dict
    states: dict
    commands: dict = field(default_factory=dict)
    driver: dict = field(default_factory=dict)
    balance: dict | None = None
    result: object = None
    path: Path | None = None
    maps: object = None

    def table(self, source: str = "states"):
        """The arrays of `source` (states | commands | driver) as a pyarrow Table, one row per step."""
        import pyarrow as pa  # pinned (issue 16)
        return pa.table({k: np.asarray(v) for k, v in getattr(self, source).items()})

    def to_pandas(self, source: str = "states"):
        """`table(source)` as a pandas DataFrame (pandas is optional: ImportError naming it if absent)."""
        try:
            import pandas  # noqa: F401 - optional
        except ImportError as exc:
            raise ImportError("hhbus: Run.to_pandas needs pandas (pip install pandas); Run.table() gives a pyarrow Table") from exc
        return self.table(source).to_pandas()

    def save_bag(self, path) -> Path:
        """A simulated run written as a rosbag2 (MCAP) directory `path` (the graph's topics and types:
        `load_run`, `./hhbus report`, Foxglove read it); returns `path`."""
        if self.result is None:
            raise ArgumentError(f"{self.name}: only a simulated run is written as a bag (a loaded one has its bag: {self.path})")
        write_run_bag(self.result, path)
        return Path(path)

    def energy_breakdown(self) -> dict[str, float]:
        """kWh per component (hhbus_analysis.run_plots.energy_breakdown)."""
        return run_plots.energy_breakdown(self.states)

    def __repr__(self) -> str:
        s = self.summary
        return (f"Run({self.name!r}, cycle={s.get('cycle')!r}, steps={len(self.states.get('step', []))}, "
                f"energy_electric_kwh={s.get('energy_electric_kwh', math.nan):.4f}, "
                f"speed_error_pct={s.get('speed_error_pct', math.nan):.2f})")


def _columns(samples, sample_type) -> dict:
    return {f.name: np.array([getattr(x, f.name) for x in samples]) for f in fields(sample_type)}


def _variant_name(strategy: str, regeneration: bool) -> str:
    return strategy + REGEN_SUFFIX if regeneration and not split_regeneration(strategy)[1] else strategy


def simulate(cycle="sort1", strategy: str = "fuzzy", *, regeneration: bool = False, coast_policy: str | None = None,
             plant_model: str | None = None, dt: float = 0.01, duration_s: float = 0.0, maps=None) -> Run:
    """Run `strategy` on `cycle` in the in-process closed loop (the cores the graph runs, no ROS).

    `cycle`: a built-in name (``hhbus_driver.cycles``), a CSV path or a DrivingCycle; `strategy`: a
    variant of `variants()` (``fuzzy``, ``thesis``, ``electric``, ``power_split+regen`` ...), a
    strategy plugin's name or ``path/to/file.py:ClassName`` (docs/plugins.md); `regeneration`: add
    the accumulator (``+regen``); `coast_policy`: hold | destroke | freewheel (None: the
    strategy's own); `plant_model`: dynamic | quasi_static (None: maps/dynamics.yaml's);
    `duration_s`: only the first seconds (0: all); `maps`: the data directory (default maps/)."""
    name = _variant_name(strategy, regeneration)
    variant(name)  # an unknown strategy is one ArgumentError naming it
    if isinstance(cycle, DrivingCycle):
        raise ArgumentError("simulate: give the cycle as a name or a CSV path (write_cycle_csv writes a DrivingCycle)")
    r = _compare.run_variant(name, str(cycle), dt=dt, maps_dir=maps, plant_model=plant_model,
                             coast_policy=coast_policy, duration_s=duration_s, keep_run=True)
    result = r.run
    return Run(name, r.summary, result.arrays(), _columns(result.hst_commands, HstCommandSample),
               _columns(result.driver_commands, DriverCommandSample), r.balance, result, maps=maps)


def load_run(path, maps=None) -> Run:
    """A recorded run: `path` is a run directory (``runs/<timestamp>``, with summary.json) or its
    bag directory; the arrays are read from the bag (hhbus_bringup.report.load_bag_series)."""
    path = Path(path)
    bag = bag_dir(path)
    series = load_bag_series(bag)
    summary_file = next((p / "summary.json" for p in (path, bag.parent) if (p / "summary.json").is_file()), None)
    summary = json.loads(summary_file.read_text()) if summary_file else {}
    name = str(summary.get("strategy") or path.name)
    return Run(name, summary, series["state"], series["hst"], series["driver"], path=path, maps=maps)


@dataclass
class Comparison:
    """The rows of `compare`: `results` (hhbus_analysis.compare.VariantResult, with `saving_pct`)."""
    cycle: str
    results: list

    def table(self):
        """One row per variant: its summary's numbers and names, as a pyarrow Table."""
        import pyarrow as pa
        keys = [k for k, v in self.results[0].summary.items() if isinstance(v, (int, float, str, bool)) or v is None]
        rows = {k: [r.summary.get(k) for r in self.results] for k in keys}
        rows = {k: v for k, v in rows.items() if len({type(x) for x in v if x is not None}) <= 1}
        return pa.table({"variant": [r.variant for r in self.results], **rows})

    def to_pandas(self):
        return self.table().to_pandas()

    def text(self) -> str:
        """The table `./hhbus compare` prints."""
        return _compare.table_text(self.results)

    def _repr_markdown_(self) -> str:  # Jupyter
        return _compare.table_text(self.results, markdown=True)

    def __str__(self) -> str:
        return self.text()


def compare(cycle="sort1", variants=("fixed", "fuzzy"), *, dt: float = 0.01, plant_model: str | None = None,
            coast_policy: str | None = None, duration_s: float = 0.0, workers: int | None = None, maps=None) -> Comparison:
    """`./hhbus compare` in Python: each variant (any name `simulate` takes) on `cycle`, in parallel
    processes (`workers`, default one per core), with the saving against `fixed` where it is among them."""
    for name in variants:
        variant(name)
    results = _compare.compare(str(cycle), tuple(variants), dt=dt, maps_dir=maps, workers=workers,
                               plant_model=plant_model, coast_policy=coast_policy, duration_s=duration_s)
    return Comparison(str(cycle), results)


def strategies() -> tuple[str, ...]:
    """Every strategy name: the built-ins, then the installed plugins (hhbus_hst_ctrl.registry)."""
    return strategy_names()


def variants() -> tuple[str, ...]:
    """The bench's named variants (hhbus_analysis.variants.NAMED)."""
    return tuple(v.name for v in NAMED)


def parameters(maps=None):
    """The BusParameters of the data directory `maps` (default maps/)."""
    return load_parameters(DataDirectory.resolve(maps))
