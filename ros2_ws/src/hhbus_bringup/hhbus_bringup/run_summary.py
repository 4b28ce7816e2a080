"""summary.json of a run, computed from its bag (and the plant's last /diagnostics in it)."""
from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

from hhbus_analysis.variants import variant_name
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import HhbusError
from hhbus_common.files import atomic_write
from hhbus_common.signals import PLANT_MODEL_DYNAMIC, PLANT_MODEL_QUASI_STATIC
from hhbus_hst_ctrl.strategies import coast_policy_of
from hhbus_plant.params import load_parameters


def diagnostic_level(value) -> int:
    """DiagnosticStatus.level (a ROS ``byte``: bytes in rclpy, int in rosbags) as an int."""
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def plant_diagnostics(bag) -> dict:
    """The last /diagnostics values of plant_node in the bag (real-time factor, timing stats)."""
    # deferred: rosbags and mcap (hhbus_bringup.bag) load when the summary is written, after the run
    # (the launcher's probe imports this module as the run starts)
    from hhbus_bringup.bag import read_messages
    last = {}
    level_max = 0
    errors = []
    for _topic, _ts, msg in read_messages(bag, ["/diagnostics"]):
        for st in msg.status:
            if st.name == "plant_node":
                values = {kv.key: kv.value for kv in st.values}
                if "real_time_factor" in values:
                    last = values
                if diagnostic_level(st.level) >= 2:
                    errors.append(st.message)
                    del errors[:-100]  # the last ones (summary.json keeps 5): bounded memory
                level_max = max(level_max, diagnostic_level(st.level))
    return {"values": last, "errors": errors, "max_level": level_max}


def _num(text, default=None):
    try:
        return float(text)
    except (TypeError, ValueError):
        return default


def plant_model_name(state: dict) -> str:
    """The plant model the bag's states name (PlantState.plant_model of the last state)."""
    values = state.get("plant_model")
    if values is None or not len(values):
        return "unknown"
    return {PLANT_MODEL_DYNAMIC: "dynamic", PLANT_MODEL_QUASI_STATIC: "quasi_static"}.get(int(values[-1]), "unknown")


def run_name(work: Path) -> str:
    """The run directory's name from the launcher's working directory ``.<name>.tmp-<pid>``
    (the figures are titled by it, not by the temporary name)."""
    name = work.name
    if name.startswith(".") and ".tmp-" in name:
        return name[1:].rsplit(".tmp-", 1)[0]
    return name


def relief_pressure_of(maps_dir) -> float | None:
    """The relief valve's cracking pressure (Pa, transmission.relief_pressure_bar) of the data
    directory `maps_dir` ("" or None: the default); None when its parameters do not load."""
    try:
        return float(load_parameters(DataDirectory.resolve(maps_dir)).transmission.relief_pressure)
    except (HhbusError, OSError):
        return None


def write_summary(bag: Path, work: Path, cfg, wall: float, code: int, message: str,
                  recovered, plots: bool = True, extra: dict | None = None) -> dict:
    # deferred: the bag's modules (rosbags, mcap) and the report's, after the run (see plant_diagnostics)
    from hhbus_bringup.bag import topic_counts
    from hhbus_bringup.report import bag_summary, load_bag_series, streamed_digest, write_report

    relief = relief_pressure_of(cfg.maps_dir)
    head = {"cycle": str(cfg.cycle), "strategy": variant_name(cfg.strategy, cfg.regeneration), "mode": cfg.mode,
            "rate_hz": float(cfg.rate_hz)}
    # one pass over the bag in bounded memory (issue 30); a bag that cannot be streamed is read whole
    digest = streamed_digest(bag, work if plots else None, summary={**head, "relief_pressure": relief}, plots=plots)
    data = None
    if digest is not None:
        summary = dict(digest.summary)
        last = digest.last
    else:
        data = load_bag_series(bag)
        summary = bag_summary(data, **head, relief_pressure=relief)
        state = data["state"]
        last = {k: state[k][-1] for k in ("step", "rejected_commands", "plant_model")} if len(state["step"]) else {}
    counts = topic_counts(bag)
    diag = plant_diagnostics(bag)
    v = diag["values"]
    summary.update({
        "messages_recorded": int(sum(counts.values())),
        "messages_per_topic": counts,
        "real_time_factor": _num(v.get("real_time_factor"), float("nan")),
        "steps": int(last["step"]) if last else 0,
        "rejected_commands": int(last["rejected_commands"]) if last else 0,
        "plant_model": plant_model_name({"plant_model": [last["plant_model"]] if last else []}),
        # the driver_node's variant (ours | thesis); None when the run started no driver (--without driver)
        "driver_variant": None if "driver" in cfg.without else str(cfg.driver_variant),
        # what the hst_ctrl node's strategy did while coasting (--coast-policy, else the strategy's own)
        "coast_policy": None if "hst_ctrl" in cfg.without else coast_policy_of(cfg.strategy, cfg.coast_policy),
        "launcher_wall_s": wall,
        "status": "ok" if code == 0 else "failed",
        "exit_code": code,
        "message": message,
        "diagnostic_errors": diag["errors"][-5:],
        "bag_recovered": recovered,
        "config": {k: (list(x) if isinstance(x, tuple) else x) for k, x in asdict(cfg).items()},
        **(extra or {}),
    })
    if not math.isfinite(summary["real_time_factor"]) and wall > 0:
        # a foreign plant (--without plant) that reports no real_time_factor: the launcher's view
        summary["real_time_factor"] = summary["duration_s"] / wall
    if cfg.mode == "realtime":
        for key in ("period_error_p50_ms", "period_error_p99_ms", "period_error_max_ms",
                    "missed_deadlines", "late_commands", "overruns", "work_p99_ms",
                    "command_latency_p50_ms", "command_latency_p99_ms", "command_latency_max_ms"):
            summary[key] = _num(v.get(key))
        # what the OS granted the plant's period thread (SCHED_FIFO, mlockall, ...; docs/realtime.md)
        summary["realtime_settings"] = str(v.get("realtime_settings", ""))
    if plots:
        report = write_report(bag, work, title=run_name(work), data=data, relief_pressure=relief, digest=digest)
        summary["plots"] = [Path(p).name for p in report["figures"]]
    summary = {k: _finite(x) for k, x in summary.items()}
    atomic_write(work / "summary.json", json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary
