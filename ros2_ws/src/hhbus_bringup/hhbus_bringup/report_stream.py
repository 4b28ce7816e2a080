"""The report of a run in one pass over its bag, in bounded memory (issue 30).

:func:`digest_bag` streams the bag (hhbus_bringup.bag_stream.aligned_batches) once and keeps, whatever
the run's length:
- the summary (hhbus_analysis.metrics_stream.StreamingSummary: bag_summary's numbers);
- for every line of the report's figures, the points that draw it (:class:`LineEnvelope`: per bucket
  of consecutive samples its first, last, smallest and largest, the M4 aggregation that
  hhbus_bringup.report.drawn makes of a whole line, with the same buckets: two per pixel column, so a
  band stays a band and no spike is dropped) and the edges of its gaps (NaN);
- the longest steady cruise's window (hhbus_analysis.metrics_stream.CruiseFinder), read back sample
  by sample for report_cruise_zoom.png from report_series.npz, which is written as the rows go
  (:class:`NpyColumn`, one .npy per series, joined into the .npz at the end);
- the operating points (hhbus_analysis.run_plots.OperatingPoints), the energy breakdown
  (hhbus_analysis.run_plots.EnergyBreakdown) and, for several runs overlaid, their lines' envelopes.
A bag that cannot be streamed (NotStreamable, StreamMismatch) is the caller's to read whole.
"""
from __future__ import annotations

import math
import os
import zipfile
from pathlib import Path

import numpy as np

from hhbus_analysis.metrics_stream import COLUMNS, CruiseFinder, StreamingSummary, StreamMismatch
from hhbus_bringup.bag_stream import aligned_batches, open_source

FIGURE_WIDTH_IN = 10.0  # every time plot of the report (hhbus_bringup.report)
NAN_EDGES_PER_BUCKET = 8  # gap edges kept per bucket beyond its four points (a line broken more often: its first ones)


def buckets_for(width_in: float = FIGURE_WIDTH_IN, dpi: int = 110) -> int:
    """The report's buckets of a figure `width_in` wide: two per pixel column (hhbus_bringup.report)."""
    return 2 * int(width_in * dpi)


class LinePoints:
    """drawn(x, y, buckets) of hhbus_bringup.report over a line given batch by batch, its length `n`
    known beforehand: the same points, but for a gap (NaN) longer than two samples, of which its two
    edges and their neighbours are kept (which draws the same), and at most NAN_EDGES_PER_BUCKET
    such points per bucket (a line broken more often than that in one pixel column)."""

    def __init__(self, n: int, buckets: int):
        self.n, self.buckets = n, buckets
        self.whole = n <= 4 * buckets
        self.seen = 0
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (index, x, y): whole, or gap edges
        self.pending = None  # (index, x, y, isnan, the sample before it NaN) of the last sample seen
        if not self.whole:
            self.size = -(-n // buckets)
            rows = -(-n // self.size)
            self.start = np.arange(rows) * self.size
            self.ext = {kind: {"v": np.full(rows, fill), "i": self.start.copy(), "x": np.full(rows, np.nan),
                               "y": np.full(rows, np.nan)} for kind, fill in (("lo", np.inf), ("hi", -np.inf))}
            self.first = np.full((rows, 2), np.nan)
            self.last = np.full((rows, 2), np.nan)
            self.edges = np.zeros(rows, dtype=np.int64)

    def add(self, x, y) -> None:
        y = np.asarray(y, dtype=float)
        x = np.asarray(x, dtype=float)
        m = y.size
        if not m:
            return
        g0 = self.seen
        idx = np.arange(g0, g0 + m)
        self.seen += m
        if self.whole:
            self.parts.append((idx, x, y))
            return
        nan = np.isnan(y)
        r = idx // self.size
        starts = np.concatenate(([0], np.flatnonzero(np.diff(r)) + 1))
        rows = r[starts]
        lengths = np.diff(np.concatenate((starts, [m])))
        for kind, values, reduce, better in (("lo", np.where(nan, np.inf, y), np.minimum, np.less),
                                             ("hi", np.where(nan, -np.inf, y), np.maximum, np.greater)):
            best = reduce.reduceat(values, starts)
            hit = np.flatnonzero(values == np.repeat(best, lengths))
            at = hit[np.unique(r[hit], return_index=True)[1]]  # each bucket's first extreme (np.argmin's)
            e = self.ext[kind]
            take = better(best, e["v"][rows])
            sel = rows[take]
            e["v"][sel], e["i"][sel], e["x"][sel], e["y"][sel] = best[take], idx[at[take]], x[at[take]], y[at[take]]
        firsts = np.flatnonzero(idx % self.size == 0)
        self.first[idx[firsts] // self.size] = np.column_stack((x[firsts], y[firsts]))
        lasts = np.flatnonzero((idx % self.size == self.size - 1) | (idx == self.n - 1))
        self.last[idx[lasts] // self.size] = np.column_stack((x[lasts], y[lasts]))
        # the gaps' edges and their neighbours, each sample decided when the next one is seen
        if self.pending is not None:
            pi, px, py, pnan, pbefore = self.pending
            ei, ex, ey, enan = (np.concatenate(([pi], idx)), np.concatenate(([px], x)),
                                np.concatenate(([py], y)), np.concatenate(([pnan], nan)))
            before0 = pbefore
        else:
            ei, ex, ey, enan, before0 = idx, x, y, nan, False
        before = np.concatenate(([before0], enan[:-1]))
        self.pending = (int(ei[-1]), float(ex[-1]), float(ey[-1]), bool(enan[-1]), bool(before[-1]))
        self._edges(ei[:-1], ex[:-1], ey[:-1], enan[:-1], before[:-1], enan[1:])

    def _edges(self, i, x, y, here, before, after) -> None:
        keep = (here & ~(before & after)) | (~here & (before | after))
        if not np.any(keep):
            return
        i, x, y = i[keep], x[keep], y[keep]
        rows = i // self.size
        room = np.ones(i.size, dtype=bool)
        for j, row in enumerate(rows.tolist()):  # few: the gaps' edges only
            room[j] = self.edges[row] < NAN_EDGES_PER_BUCKET
            self.edges[row] += 1
        self.parts.append((i[room], x[room], y[room]))

    def xy(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept points in order: drawn(x, y, buckets)'s answer."""
        if self.whole:
            if not self.parts:
                return np.empty(0), np.empty(0)
            return np.concatenate([p[1] for p in self.parts]), np.concatenate([p[2] for p in self.parts])
        if self.pending is not None:  # the last sample: nothing after it
            pi, px, py, pnan, pbefore = self.pending
            self._edges(np.array([pi]), np.array([px]), np.array([py]), np.array([pnan]), np.array([pbefore]),
                        np.array([False]))
            self.pending = None
        end = np.minimum(self.start + self.size - 1, self.n - 1)
        idx = [self.start, end]
        xs, ys = [self.first[:, 0], self.last[:, 0]], [self.first[:, 1], self.last[:, 1]]
        for kind in ("lo", "hi"):
            e = self.ext[kind]
            blank = ~np.isfinite(e["v"])  # a bucket of NaNs only: its extreme is its first sample
            idx.append(e["i"])
            xs.append(np.where(blank, self.first[:, 0], e["x"]))
            ys.append(np.where(blank, self.first[:, 1], e["y"]))
        for i, x, y in self.parts:
            idx.append(i)
            xs.append(x)
            ys.append(y)
        _, first = np.unique(np.concatenate(idx), return_index=True)
        return np.concatenate(xs)[first], np.concatenate(ys)[first]


class NpyColumn:
    """One series written to a .npy file as its rows come (its length known beforehand)."""

    def __init__(self, path: Path, n: int):
        self.path, self.n, self.f, self.written = path, n, None, 0

    def add(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values)
        if self.f is None:
            self.f = open(self.path, "wb")
            np.lib.format.write_array_header_1_0(
                self.f, {"descr": np.lib.format.dtype_to_descr(values.dtype), "fortran_order": False, "shape": (self.n,)})
            self.dtype = values.dtype
        self.f.write(values.astype(self.dtype, copy=False).tobytes())
        self.written += values.size

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def write_npz(path: Path, columns: dict[str, NpyColumn]) -> None:
    """The .npy files of `columns` joined into the .npz `path` (uncompressed, as np.savez), atomically."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, col in columns.items():
            zf.write(col.path, arcname=f"{name}.npy")
    os.replace(tmp, path)


#: the report's lines: (key, series, scale as the figure applies it)
LINES = (("speed.desired", "reference_speed", lambda v: v * 3.6), ("speed.actual", "vehicle_speed", lambda v: v * 3.6),
         ("pedals.accelerator", "accelerator_pedal", lambda v: 100 * v), ("pedals.brake", "brake_pedal", lambda v: -100 * v),
         ("emotor.ideal", "reference_emotor_speed", None), ("emotor.actual", "emotor_speed", None),
         ("displacement.commanded", "commanded_motor_displacement", lambda v: v),
         ("displacement.actual", "motor_displacement_fraction", lambda v: v),
         ("displacement.pump", "pump_displacement_fraction", lambda v: v),
         ("power", "emotor_electric_power", lambda v: v / 1e3), ("pressure", "pressure", lambda v: v / 1e5),
         ("efficiency.total", "total_efficiency", lambda v: v), ("efficiency.hst", "hst_efficiency", lambda v: v),
         ("efficiency.emotor", "emotor_efficiency", lambda v: v),
         ("accumulator.pressure", "accumulator_pressure", lambda v: v / 1e5),
         ("accumulator.soc", "accumulator_state_of_charge", lambda v: v),
         ("accumulator.valve", "valve_mode", lambda v: v / 2))


def report_series(b: dict) -> dict:
    """write_report's `series` of one aligned batch (hhbus_bringup.bag_stream.aligned_batches)."""
    return {"time": b["time"], "vehicle_speed": b["vehicle_speed"], "emotor_speed": b["emotor_speed"],
            "reference_speed": b["reference.reference_speed"],
            "reference_emotor_speed": b["hst.reference_emotor_speed"],
            "accelerator_pedal": b["driver.accelerator_pedal"], "brake_pedal": b["driver.brake_pedal"],
            "motor_displacement_fraction": b["motor_displacement_fraction"],
            "commanded_motor_displacement": b["hst.motor_displacement_fraction"],
            "pump_displacement_fraction": b["pump_displacement_fraction"],
            "emotor_electric_power": b["emotor_electric_power"], "pressure": b["pressure"],
            "total_efficiency": b["total_efficiency"], "hst_efficiency": b["hst_efficiency"],
            "emotor_efficiency": b["emotor_efficiency"], "accumulator_pressure": b["accumulator_pressure"],
            "accumulator_state_of_charge": b["accumulator_state_of_charge"], "valve_mode": b["valve_mode"]}


def summary_rows(b: dict) -> dict:
    """bag_summary's rows (step >= 1) of one aligned batch, the columns summarize takes, by its names."""
    keep = b["step"] >= 1
    whole = bool(keep.all())
    named = {"reference_speed": "reference.reference_speed", "optimal_emotor_speed": "hst.reference_emotor_speed"}
    return {name: b[named.get(name, name)] if whole else b[named.get(name, name)][keep] for name in COLUMNS}


class RunDigest:
    """What the report and summary.json need of a run, from one pass (digest_bag)."""

    summary: dict
    last: dict  # the last state's step, rejected_commands, plant_model
    rows: int
    lines: dict  # LINES key -> (x, y)
    overlay: dict  # run_plots.OVERLAY field -> (x, y), when asked
    zoom: dict | None  # the cruise window's series, sample by sample
    valve_used: bool
    points: object  # run_plots.OperatingPoints
    energy: dict  # run_plots.EnergyBreakdown's kWh
    series_npz: Path | None


def digest_bag(bag, out_dir=None, *, summary: dict | None = None, rpm_per_rad_s: float = 60.0 / (2.0 * math.pi),
               dpi: int = 110, overlay: bool = False, plots: bool = True) -> RunDigest:
    """One pass over `bag`; `summary`: StreamingSummary's arguments (cycle, strategy, mode, rate_hz,
    relief_pressure); `out_dir`: where report_series.npz goes (None: not written, no zoom series).
    Raises NotStreamable / StreamMismatch for a bag to read whole."""
    if plots:  # (the plant's models: 65 MB of imports)
        from hhbus_analysis.run_plots import OVERLAY, EnergyBreakdown, OperatingPoints

    digest = RunDigest()
    stream = StreamingSummary(**(summary or {}))
    with open_source(bag) as source:
        n = int(source.counts.get("/hhbus/plant/state", 0))
        buckets = buckets_for(FIGURE_WIDTH_IN, dpi)
        lines = {key: LinePoints(n, buckets) for key, _name, _scale in LINES} if plots else {}
        over = {name: LinePoints(n, buckets) for name, _s, _l in OVERLAY} if overlay and plots else {}
        cruise = CruiseFinder()
        columns: dict[str, NpyColumn] = {}
        scratch = None  # the series' .npy files until the pass is over (out_dir made only then: a
        if out_dir is not None and plots:  # bag found damaged half way leaves nothing behind)
            import tempfile
            out_dir = Path(out_dir)
            scratch = Path(tempfile.mkdtemp(prefix="hhbus-report-series."))
        points, energy = (OperatingPoints(), EnergyBreakdown()) if plots else (None, None)
        valve_used, rows, last = False, 0, {}
        try:
            for b in aligned_batches(source):
                rows += b["time"].size
                stream.add(summary_rows(b))
                last = {"step": b["step"][-1], "rejected_commands": b["rejected_commands"][-1],
                        "plant_model": b["plant_model"][-1]}
                if not plots:
                    continue
                series = report_series(b)
                t = series["time"]
                cruise.add(t, series["reference_speed"])
                for key, name, scale in LINES:
                    y = series[name] * rpm_per_rad_s if scale is None else scale(series[name])
                    lines[key].add(t, y)
                for name, line in over.items():
                    line.add(t, b[name])
                valve_used = valve_used or bool(np.any(series["valve_mode"] != 0))
                points.add(b)
                energy.add(b)
                if out_dir is not None:
                    for name, values in series.items():
                        if name not in columns:
                            columns[name] = NpyColumn(scratch / f"{name}.npy", n)
                        columns[name].add(values)
            if rows != n:
                raise StreamMismatch(f"{bag}: {rows} states streamed, the bag's index counts {n}")
            digest.summary = stream.result()
            digest.last, digest.rows = last, rows
            digest.lines = {k: v.xy() for k, v in lines.items()}
            digest.overlay = {k: v.xy() for k, v in over.items()}
            digest.valve_used, digest.points, digest.energy = valve_used, points, energy.result() if plots else {}
            digest.zoom, digest.series_npz = None, None
            if plots:
                window = cruise.window()
                for col in columns.values():
                    col.close()
                if columns:
                    if window is not None:
                        digest.zoom = {name: np.load(col.path, mmap_mode="r")[window].copy()
                                       for name, col in columns.items()}
                    out_dir.mkdir(parents=True, exist_ok=True)
                    digest.series_npz = out_dir / "report_series.npz"
                    write_npz(digest.series_npz, columns)
                elif window is not None:
                    digest.zoom = {}
        finally:
            for col in columns.values():
                col.close()
                col.path.unlink(missing_ok=True)
            if scratch is not None:
                scratch.rmdir()
    return digest
