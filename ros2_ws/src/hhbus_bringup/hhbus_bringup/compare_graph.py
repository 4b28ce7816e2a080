"""`hhbus compare --graph`: the variants through the ROS 2 node graph (lockstep), one run each.

Each variant is a `hhbus run` (launcher.launch) into its own directory under the compare output;
the summary and the plotted series are read back from each run's bag, so the table is the
graph's own. driver_node's ``driver_variant`` is the Variant's driver (hhbus_analysis.variants; ``thesis``
for `thesis`: the thesis' driver); `electric` has no graph plant and runs in-process.
"""
from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path

from hhbus_analysis.compare import SERIES, VariantResult, add_savings, run_variant
from hhbus_analysis.metrics import J_PER_KWH
from hhbus_analysis.variants import NAMED, variant as parse_variant
from hhbus_bringup.launcher import RunConfig, launch
from hhbus_bringup.report import aligned, bag_summary, load_bag_series
from hhbus_bringup.run_summary import relief_pressure_of
from hhbus_common.errors import HhbusError


# no graph counterpart: the electric bus has no graph plant
IN_PROCESS_ONLY = tuple(v.name for v in NAMED if v.transmission == "electric")


def _graph_variant(variant: str, cycle: str, rate_hz: float, maps_dir, workdir: Path,
                   plant_model: str = "", coast_policy: str | None = None) -> VariantResult:
    v = parse_variant(variant).with_coast_policy(coast_policy)
    strategy, regeneration, coast_policy = v.strategy, v.regeneration, v.coast_policy
    node_params = {"plant": {"transmission": v.transmission}}
    out = workdir / (re.sub(r"[^A-Za-z0-9_.-]+", "_", variant).strip("_") or "variant")  # a file spec too
    result = launch(RunConfig(cycle=cycle, strategy=strategy, driver_variant=v.driver,
                              regeneration=regeneration, coast_policy=coast_policy or "", rate_hz=rate_hz,
                              out=str(out), maps_dir=str(maps_dir or ""), plant_model=plant_model or "",
                              progress=False, plots=False,
                              node_params=node_params))
    if result.code != 0:
        raise HhbusError(f"compare --graph: the run of {variant!r} failed: {result.message} (see {out}/logs)")
    data = load_bag_series(out / "bag")
    summary = bag_summary(data, cycle=cycle, strategy=variant, mode="lockstep", rate_hz=rate_hz,
                          relief_pressure=relief_pressure_of(maps_dir))
    summary["real_time_factor"] = (result.summary or {}).get("real_time_factor", math.nan)
    summary["plant_model"] = (result.summary or {}).get("plant_model", "unknown")
    state = data["state"]
    summary["friction_brake_kwh"] = float(state["energy_friction_brake"][-1]) / J_PER_KWH
    summary["accumulator_end_kwh"] = float(state["energy_accumulator"][-1]) / J_PER_KWH
    summary["balance_residual_pct"] = math.nan  # the plant's full balance is in-process only
    # issue 13's columns, from the state's running totals: the spinning units' losses while the HST
    # carried no drive torque, the battery's own loss (V_oc I - terminal), and the strategy's coast policy
    summary["idle_coast_loss_kwh"] = float(state["energy_idle_coast_loss"][-1]) / J_PER_KWH
    summary["battery_loss_kwh"] = float(state["energy_battery_internal"][-1] - state["energy_electric"][-1]) / J_PER_KWH
    summary["coast_policy"] = (result.summary or {}).get("coast_policy")  # the run's (run_summary)
    after = state["step"] >= 1
    series = {name: state[name][after] for name in SERIES}
    steps = state["step"][after]
    series["reference_speed"] = aligned(data, "reference", "reference_speed", steps - 1)
    series["reference_emotor_speed"] = aligned(data, "hst", "reference_emotor_speed", steps - 1)
    return VariantResult(variant, summary, {}, series)


def compare_graph(cycle: str, variants, rate_hz: float = 100.0, maps_dir=None, progress=None,
                  workdir: Path | None = None, plant_model: str | None = None,
                  coast_policy: str | None = None) -> list[VariantResult]:
    workdir = Path(workdir or tempfile.mkdtemp(prefix="hhbus-compare-graph-"))
    results = []
    for i, variant in enumerate(variants, start=1):
        if variant in IN_PROCESS_ONLY:
            results.append(run_variant(variant, cycle, 1.0 / rate_hz, maps_dir))
        else:
            results.append(_graph_variant(variant, cycle, rate_hz, maps_dir, workdir, plant_model or "", coast_policy))
        if progress:
            progress(i, len(variants), variant)
    add_savings(results)
    return results
