"""Figures and summary of a recorded run, from its bag alone (thesis figs 8.1-8.10; issue 7).

Reads the rosbag2 (MCAP) directory into arrays per field (hhbus_bringup.bag.read_columns), pairs
the messages of each topic by their `step`, and draws: desired vs actual velocity (8.1/8.3),
pedal compression (8.2/8.4), ideal vs actual e-motor speed (8.5/8.7), motor displacement
(8.6/8.8), electric power (8.9/8.10), pressure and efficiencies, the accumulator when a run
used it, and a 10 s zoom into the longest steady cruise (report_cruise_zoom.png, issue 24). The
plotted arrays are saved beside the figures (report_series.npz) so they can be
checked against the bag. A run's bag is read in one pass in bounded memory
(hhbus_bringup.report_stream, issue 30); one that cannot be streamed (steps twice or out of
order) is read whole by load_bag_series, the reference the streamed report is tested against.
"""
from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

import numpy as np

from hhbus_analysis.control_quality import STATE_COLUMNS, cruise_window
from hhbus_analysis.metrics import summarize
from hhbus_analysis.metrics_stream import StreamMismatch
from hhbus_bringup.bag import BagError, read_columns
from hhbus_bringup.bag_stream import NotStreamable
from hhbus_bringup.report_stream import LINES, digest_bag
from hhbus_common.figures import FigureWriter, pyplot
from hhbus_common.signals import (CycleReferenceSample, DriverCommandSample, HstCommandSample,
                                 PlantStateSample)

TOPICS = {
    "/hhbus/plant/state": ("state", PlantStateSample),
    "/hhbus/hst/command": ("hst", HstCommandSample),
    "/hhbus/driver/command": ("driver", DriverCommandSample),
    "/hhbus/cycle/reference": ("reference", CycleReferenceSample),
}
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def load_bag_series(path) -> dict[str, dict[str, np.ndarray]]:
    """{'state'|'hst'|'driver'|'reference': {field: array ordered by step}} from a bag.
    A step recorded twice (e.g. a replayed bag) keeps its last message. The bag is decoded into
    arrays per field (hhbus_bringup.bag.read_columns), not into a message object per message; a
    field the bag's definitions lack (a bag recorded before it was added) is its sample default."""
    from dataclasses import MISSING

    columns = read_columns(path, list(TOPICS))
    if "/hhbus/plant/state" not in columns:
        raise BagError(f"{path}: the bag holds no /hhbus/plant/state message")
    out = {}
    for topic, (key, sample_type) in TOPICS.items():
        if topic not in columns:
            out[key] = {f.name: np.array([]) for f in fields(sample_type)}
            continue
        cols = columns.pop(topic)
        keep = last_of_each_step(cols["step"])
        # every step once and in order (a run's bag): the columns as read, no copy (bounded memory)
        whole = len(keep) == len(cols["step"]) and bool(np.all(keep[1:] > keep[:-1]))
        out[key] = {}
        for f in fields(sample_type):
            if f.name in cols:
                out[key][f.name] = cols.pop(f.name) if whole else cols.pop(f.name)[keep]
            elif f.default is not MISSING:
                out[key][f.name] = np.array([f.default] * len(keep))
            else:
                raise BagError(f"{path}: {topic} has no field {f.name}")
    return out


def last_of_each_step(steps: np.ndarray) -> np.ndarray:
    """Indices of the last occurrence of each step, in step order (a dict keyed by step, sorted)."""
    order = np.argsort(steps, kind="stable")
    ordered = steps[order]
    last = np.ones(len(order), dtype=bool)
    last[:-1] = ordered[1:] != ordered[:-1]
    return order[last]


def aligned(data, key, name, steps):
    """Field `name` of topic `key` at the plant steps `steps` (NaN where missing)."""
    source_steps = np.asarray(data[key]["step"], dtype=np.int64)
    values = np.asarray(data[key][name]).astype(float)
    steps = np.asarray(steps, dtype=np.int64)
    if not len(source_steps):
        return np.full(len(steps), math.nan)
    last = last_of_each_step(source_steps)  # a step held twice: its last row (as a dict by step keeps it)
    source_steps, values = source_steps[last], values[last]
    at = np.minimum(np.searchsorted(source_steps, steps), len(source_steps) - 1)
    return np.where(source_steps[at] == steps, values[at], math.nan)


def drawn(x, y, buckets: int):
    """The points of the line (x, y) that draw it: of each of `buckets` runs of consecutive
    samples its first, last, smallest and largest (the M4 aggregation of Jugel et al., "M4: a
    visualization-oriented time series data aggregation", VLDB 2014: with a bucket per pixel
    column it rasterises as the whole line does; finer buckets, not aligned to the pixels, leave
    anti-aliasing differences), and every NaN with its neighbours (the line's gaps). 82,000
    samples on a 1,100-pixel figure: ~9,000 points (tests/test_report_reading.py: < 0.5 % of the
    pixels differ by more than a quarter)."""
    y = np.asarray(y, dtype=float)
    n = len(y)
    if n <= 4 * buckets:
        return x, y
    size = -(-n // buckets)
    rows = -(-n // size)
    missing = np.isnan(y)
    low = np.full(rows * size, np.inf)
    low[:n] = np.where(missing, np.inf, y)
    high = np.full(rows * size, -np.inf)
    high[:n] = np.where(missing, -np.inf, y)
    start = np.arange(rows) * size
    nan_at = np.flatnonzero(missing)
    keep = np.concatenate([start, np.minimum(start + size - 1, n - 1),
                           start + np.argmin(low.reshape(rows, size), axis=1),
                           start + np.argmax(high.reshape(rows, size), axis=1),
                           nan_at, nan_at - 1, nan_at + 1])
    keep = np.unique(np.clip(keep, 0, n - 1))
    return np.asarray(x)[keep], y[keep]


def bag_summary(data, cycle: str = "", strategy: str = "", mode: str = "", rate_hz: float = math.nan,
                relief_pressure: float | None = None) -> dict:
    """summary.json metrics computed from the bag's data: state k+1 with the commands of step k;
    the control-quality keys too (issue 24; `relief_pressure`, Pa: the run's relief cracking pressure)."""
    state = data["state"]
    every = state["step"]
    after = every >= 1
    if len(every) < 2 or bool(np.all(every[1:] >= every[:-1])):  # ordered by step (load_bag_series):
        after = slice(int(np.searchsorted(every, 1)), None)      # a suffix, the columns as views (no copy)
    steps = state["step"][after]
    col = {name: state[name][after] for name in state}
    return summarize(
        cycle=cycle, strategy=strategy, mode=mode, rate_hz=rate_hz, time=col["time"],
        vehicle_speed=col["vehicle_speed"], reference_speed=aligned(data, "reference", "reference_speed", steps),
        distance=col["distance"], energy_electric=col["energy_electric"],
        energy_wheel_positive=col["energy_wheel_positive"], emotor_speed=col["emotor_speed"],
        optimal_emotor_speed=aligned(data, "hst", "reference_emotor_speed", steps - 1),
        tractive_torque=col["tractive_torque"], pressure=col["pressure"],
        limit_violations=col["limit_violations"], valve_mode=col["valve_mode"],
        control={**{name: col[name] for name in STATE_COLUMNS}, "relief_pressure": relief_pressure})


def cruise_zoom(plt, series, window: slice, summary: dict, title: str, save) -> None:
    """report_cruise_zoom.png: a window of steady cruise, sample by sample (issue 24): e-motor speed
    and the map's optimum, motor displacement (commanded and actual), electric power, line pressure;
    the run's cruise ripple figures in the titles."""
    t = series["time"][window]
    fmt = lambda key: "-" if not isinstance(summary.get(key), (int, float)) or not math.isfinite(summary[key]) else f"{summary[key]:.2f} %"  # noqa: E731
    fig, axes = plt.subplots(4, 1, figsize=(10, 8.5), sharex=True)
    axes[0].plot(t, series["reference_emotor_speed"][window] * RPM_PER_RAD_S, "k--", lw=1.0, label="ideal (map)")
    axes[0].plot(t, series["emotor_speed"][window] * RPM_PER_RAD_S, lw=1.0, label="actual")
    fig.suptitle(f"{title}: steady cruise, {t[0]:.1f}-{t[-1]:.1f} s at "
                 f"{np.nanmean(series['reference_speed'][window]) * 3.6:.1f} km/h (ripple: over all of the run's cruise)")
    axes[0].set(ylabel="e-motor speed (rpm)", title=f"e-motor speed ripple {fmt('em_speed_ripple_pct')}")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, series["commanded_motor_displacement"][window], "k:", lw=1.0, label="commanded Dm")
    axes[1].plot(t, series["motor_displacement_fraction"][window], lw=1.0, label="actual Dm")
    dp = [f"{f(series['pump_displacement_fraction'][window]):.2f}" for f in (np.nanmin, np.nanmax)]
    axes[1].set(ylabel="Dm fraction", title=f"motor displacement (pump displacement {'-'.join(dict.fromkeys(dp))})")
    axes[1].legend(fontsize=8)
    axes[2].plot(t, series["emotor_electric_power"][window] / 1e3, lw=1.0)
    axes[2].set(ylabel="electric power (kW)", title=f"power ripple {fmt('power_ripple_pct')}")
    axes[3].plot(t, series["pressure"][window] / 1e5, lw=1.0)
    axes[3].set(xlabel="time (s)", ylabel="pressure (bar)", title=f"pressure ripple {fmt('pressure_ripple_pct')}")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
    save(fig, "report_cruise_zoom.png")


def write_report(bag_path, out_dir, title: str | None = None, data: dict | None = None,
                 relief_pressure: float | None = None, fmt: str = "png", digest=None) -> dict:
    """Draw every figure of the run into `out_dir` (`fmt`: png | svg | pdf); returns {'figures': [...], 'summary': {...}}.
    `data`: the bag's load_bag_series, when the caller has read it already; `digest`: the bag's
    hhbus_bringup.report_stream.digest_bag (written with `out_dir`), the same from one pass in
    bounded memory; neither: the bag is streamed (read whole when it cannot be: steps twice or out
    of order). `relief_pressure` (Pa): the run's relief cracking pressure, for the summary and the
    cruise zoom (None: not known)."""
    plt = pyplot()
    out_dir = Path(out_dir)
    if data is None and digest is None:
        digest = streamed_digest(bag_path, out_dir, summary={"relief_pressure": relief_pressure})
        if digest is None:
            data = load_bag_series(bag_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    if title is None:
        bag = Path(bag_path).resolve()
        title = bag.parent.name if bag.name == "bag" else bag.name  # a run directory's name
    if digest is None:
        s = data["state"]
        t = s["time"]
        steps = s["step"]
        series = {"time": t, "vehicle_speed": s["vehicle_speed"], "emotor_speed": s["emotor_speed"],
                  "reference_speed": aligned(data, "reference", "reference_speed", steps),
                  "reference_emotor_speed": aligned(data, "hst", "reference_emotor_speed", steps - 1),
                  "accelerator_pedal": aligned(data, "driver", "accelerator_pedal", steps - 1),
                  "brake_pedal": aligned(data, "driver", "brake_pedal", steps - 1),
                  "motor_displacement_fraction": s["motor_displacement_fraction"],
                  "commanded_motor_displacement": aligned(data, "hst", "motor_displacement_fraction", steps - 1),
                  "pump_displacement_fraction": s["pump_displacement_fraction"],
                  "emotor_electric_power": s["emotor_electric_power"], "pressure": s["pressure"],
                  "total_efficiency": s["total_efficiency"], "hst_efficiency": s["hst_efficiency"],
                  "emotor_efficiency": s["emotor_efficiency"], "accumulator_pressure": s["accumulator_pressure"],
                  "accumulator_state_of_charge": s["accumulator_state_of_charge"], "valve_mode": s["valve_mode"]}
        valve_used = bool(np.any(series["valve_mode"] != 0))
    else:
        valve_used = digest.valve_used
    scales = {key: (name, scale) for key, name, scale in LINES}
    writer = FigureWriter(out_dir, fmt=fmt)
    figures = writer.paths

    full: list = []  # (line, y) of the open figure

    def plot(ax, key, *style, **kw):
        """The report line `key` (report_stream.LINES): streamed, the points that draw it; else
        ax.plot(t, y, ...) of the whole line, remembered to be thinned when the figure is saved."""
        if digest is not None:
            ax.plot(*digest.lines[key], *style, **kw)
            return
        name, scale = scales[key]
        y = series[name] * RPM_PER_RAD_S if scale is None else scale(series[name])
        full.extend((line, y) for line in ax.plot(t, y, *style, **kw))

    def save(fig, name):
        """Lay the figure out and place its legends with every sample drawn (matplotlib's "best"
        place counts the points it would cover), fix them there, then draw each solid line through
        the points that draw it (two buckets per pixel of the figure's width; a dashed or dotted
        line stays whole: its dashes follow the path's length)."""
        legends = [(ax, ax.get_legend()) for ax in fig.axes if ax.get_legend() is not None]
        for _ax, legend in legends:  # a legend inside its axes does not move the layout: not placed twice
            legend.set_in_layout(False)
        fig.tight_layout()
        dpi = fig.dpi
        fig.set_dpi(writer.dpi)  # the legends' places at the resolution savefig draws them
        renderer = fig.canvas.get_renderer()
        for ax, legend in legends:
            legend.set_loc(tuple(ax.transAxes.inverted().transform(legend.get_window_extent(renderer).p0)))
            legend.set_in_layout(True)
        fig.set_dpi(dpi)
        buckets = 2 * int(fig.get_figwidth() * writer.dpi)
        for line, y in full:
            if line.get_linestyle() == "-" and line.get_marker() in ("None", None, ""):
                line.set_data(*drawn(t, y, buckets))
        full.clear()
        writer.save(fig, name)

    fig, ax = plt.subplots(figsize=(10, 4))
    plot(ax, "speed.desired", "k--", lw=1.0, label="desired")
    plot(ax, "speed.actual", lw=1.0, label="actual")
    ax.set(xlabel="time (s)", ylabel="speed (km/h)", title=f"{title}: desired vs actual velocity (figs 8.1/8.3)")
    ax.legend()
    save(fig, "report_speed.png")

    fig, ax = plt.subplots(figsize=(10, 3.5))
    plot(ax, "pedals.accelerator", lw=0.9, label="accelerator")
    plot(ax, "pedals.brake", lw=0.9, label="brake (negative)")
    ax.set(xlabel="time (s)", ylabel="pedal compression (%)", title="pedal compression (figs 8.2/8.4)")
    ax.legend()
    save(fig, "report_pedals.png")

    fig, ax = plt.subplots(figsize=(10, 4))
    plot(ax, "emotor.ideal", "k--", lw=1.0, label="ideal (map)")
    plot(ax, "emotor.actual", lw=0.9, label="actual")
    ax.set(xlabel="time (s)", ylabel="e-motor speed (rpm)", title="ideal vs actual e-motor speed (figs 8.5/8.7)")
    ax.legend()
    save(fig, "report_emotor_speed.png")

    fig, ax = plt.subplots(figsize=(10, 3.5))
    plot(ax, "displacement.commanded", "k:", lw=1.0, label="commanded Dm")
    plot(ax, "displacement.actual", lw=1.0, label="actual Dm (rate limited)")
    plot(ax, "displacement.pump", lw=0.8, label="Dp")
    ax.set(xlabel="time (s)", ylabel="displacement fraction", title="hydraulic motor displacement (figs 8.6/8.8)")
    ax.legend()
    save(fig, "report_displacement.png")

    fig, ax = plt.subplots(figsize=(10, 3.5))
    plot(ax, "power", lw=0.8)
    ax.set(xlabel="time (s)", ylabel="electric power (kW)", title="power consumption (figs 8.9/8.10)")
    save(fig, "report_power.png")

    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    plot(axes[0], "pressure", lw=0.8)
    axes[0].set(ylabel="pressure (bar)", title="HST pressure and efficiencies")
    for key, label in (("efficiency.total", "total"), ("efficiency.hst", "HST (pump x motor)"),
                       ("efficiency.emotor", "e-motor")):
        plot(axes[1], key, lw=0.7, label=label)
    axes[1].set(xlabel="time (s)", ylabel="efficiency", ylim=(0, 1))
    axes[1].legend(fontsize=8)
    save(fig, "report_pressure_efficiency.png")

    if valve_used:
        fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
        plot(axes[0], "accumulator.pressure", lw=0.9)
        axes[0].set(ylabel="accumulator pressure (bar)", title="accumulator")
        plot(axes[1], "accumulator.soc", lw=0.9, label="state of charge")
        plot(axes[1], "accumulator.valve", lw=0.6, label="valve mode / 2")
        axes[1].set(xlabel="time (s)")
        axes[1].legend(fontsize=8)
        save(fig, "report_accumulator.png")

    if digest is None:
        summary = bag_summary(data, relief_pressure=relief_pressure)
        zoom = cruise_window(series["time"], series["reference_speed"])
        if zoom is not None:
            cruise_zoom(plt, series, zoom, summary, title, save)
        # uncompressed: 12 MB for 82,000 steps in 0.05 s (zlib: 4 MB in 0.9 s)
        np.savez(out_dir / "report_series.npz", **series)
    else:  # report_series.npz written as the rows came (report_stream.digest_bag)
        summary = {**digest.summary, "cycle": "", "strategy": "", "mode": "", "rate_hz": math.nan}
        if digest.zoom:
            cruise_zoom(plt, digest.zoom, slice(None), summary, title, save)
    summary = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
    (out_dir / "report_summary.json").write_text(json.dumps(summary, indent=2))
    return {"figures": figures, "summary": summary}


def streamed_digest(bag_path, out_dir=None, **options):
    """report_stream.digest_bag(bag_path, out_dir, **options), or None when the bag cannot be
    streamed (steps twice or out of order, a step that changes: the caller reads it whole)."""
    try:
        return digest_bag(bag_path, out_dir, **options)
    except (NotStreamable, StreamMismatch):
        return None
