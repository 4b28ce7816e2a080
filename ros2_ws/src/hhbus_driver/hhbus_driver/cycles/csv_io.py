"""The cycle CSV format: reading (`parse_cycle_csv`, `read_cycle_csv`) and writing
(`write_cycle_csv`).

``#`` comment lines and blank lines anywhere; one header line naming the columns;
comma-separated numbers, read by the stdlib csv module (a cell may be quoted: ``"1.5"``). Columns: ``time_s`` (required), exactly one of ``speed_kmh`` /
``speed_mps`` / ``speed_mph``, optionally one of ``grade_pct`` / ``grade_rad`` (positive uphill).
Time must start at or above 0 and strictly increase; it is shifted to start at 0. A uniformly
sampled file keeps its step unless ``dt`` is given; otherwise it is resampled (linear
interpolation, `cycle.resample_onto_step`) to ``dt`` or, by default, to its smallest time interval
bounded to [0.01, 1] s. Every error raises `hhbus_common.errors.CycleError` naming the file, the
line (1-based) and column.
"""
from __future__ import annotations

import csv
import math
import os
import re
from pathlib import Path
from typing import Iterable

import numpy as np

from hhbus_common.errors import CycleError
from hhbus_common.files import atomic_write
from hhbus_driver.cycles.cycle import (DEFAULT_MAX_SPEED, DT_MAX, KMH, MPH, DrivingCycle, central_acceleration,
                                       check_dt, check_max_speed, resample_onto_step)

MAX_ABS_ACCELERATION = 5.0  # m/s^2 between two samples: beyond any bus (and most cars)
MAX_GRADE_PCT = 30.0  # % (|grade| beyond this is not a road)
MAX_GRADE_RAD = math.atan(MAX_GRADE_PCT / 100.0)

SPEED_COLUMNS = {"speed_kmh": KMH, "speed_mps": 1.0, "speed_mph": MPH}
GRADE_COLUMNS = ("grade_pct", "grade_rad")
TIME_COLUMN = "time_s"
ALLOWED_COLUMNS = (TIME_COLUMN, *SPEED_COLUMNS, *GRADE_COLUMNS)

_NUMBER = re.compile(r"^[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?$")
_NOT_FINITE = re.compile(r"^[+-]?(?:nan|inf|infinity)$", re.IGNORECASE)
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


def _split_lines(text: str) -> list[str]:
    return _LINE_BREAK.split(text)


def _records(text: str, where: str, comments: list[str]):
    """(line number, cells) of each record of ``text`` through the stdlib csv module (quoted fields,
    a comma inside quotes, doubled quotes; strict: a stray quote is an error naming its line), with
    blank lines and ``#`` comment lines left out (those before the first record go to ``comments``);
    each cell stripped of surrounding blanks."""
    taken: list[int] = []

    def lines():
        for number, raw in enumerate(_split_lines(text), start=1):
            stripped = raw.strip()
            if not stripped:
                continue
            if stripped.startswith("#"):
                if not taken:
                    comments.append(stripped.lstrip("#").strip())
                continue
            taken.append(number)
            yield raw

    reader = csv.reader(lines(), skipinitialspace=True, strict=True)
    while True:
        start = len(taken)
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            line = taken[-1] if taken else 1
            raise CycleError(f"{where}, line {line}: not a CSV record ({exc})") from None
        yield taken[start] if start < len(taken) else taken[-1], [c.strip() for c in cells]


def parse_cycle_csv(text: str, filename: str = "<string>", name: str | None = None,
                    dt: float | None = None, max_speed: float = DEFAULT_MAX_SPEED) -> DrivingCycle:
    """Parse cycle CSV text (format in the module docstring); errors name `filename` and the line."""
    max_speed = check_max_speed(max_speed)
    if dt is not None:
        dt = check_dt(dt)
    where = str(filename)
    name = name if name is not None else Path(where).stem or "cycle"
    if text.startswith("\ufeff"):
        text = text[1:]

    comments: list[str] = []
    header: list[str] | None = None
    header_line = 0
    rows: list[tuple[int, list[str]]] = []
    for number, cells in _records(text, where, comments):
        if header is None:
            header, header_line = cells, number
        else:
            rows.append((number, cells))

    if header is None:
        raise CycleError(f"{where}: no header and no data rows (empty file); expected a header "
                         f"line such as 'time_s,speed_kmh'")
    columns = _check_header(header, where, header_line)
    if not rows:
        raise CycleError(f"{where}: no data rows after the header on line {header_line}")

    n_cols = len(header)
    values = np.empty((len(rows), n_cols), dtype=float)
    lines = np.empty(len(rows), dtype=int)
    for r, (number, cells) in enumerate(rows):
        if len(cells) != n_cols:
            raise CycleError(f"{where}, line {number}: {len(cells)} fields, but the header on line "
                             f"{header_line} has {n_cols} ({', '.join(header)})")
        for c, cell in enumerate(cells):
            label = f"{where}, line {number}, column {c + 1} ({header[c]})"
            if _NOT_FINITE.match(cell):
                raise CycleError(f"{label}: {cell!r} is not a finite number (NaN and infinity are not allowed)")
            if not _NUMBER.match(cell):
                shown = cell if len(cell) <= 40 else cell[:37] + "..."
                raise CycleError(f"{label}: {shown!r} is not a number" if cell else f"{label}: empty cell")
            number_value = float(cell)
            if not math.isfinite(number_value):
                raise CycleError(f"{label}: {cell!r} overflows a double-precision number")
            values[r, c] = number_value
        lines[r] = number

    time = values[:, columns[TIME_COLUMN]]
    speed_name = next(k for k in SPEED_COLUMNS if k in columns)
    speed = values[:, columns[speed_name]] * SPEED_COLUMNS[speed_name]
    grade_name = next((k for k in GRADE_COLUMNS if k in columns), None)
    if grade_name == "grade_pct":
        grade_raw = values[:, columns[grade_name]]
        grade = np.arctan(grade_raw / 100.0)
    elif grade_name == "grade_rad":
        grade_raw = values[:, columns[grade_name]]
        grade = grade_raw.copy()
    else:
        grade_raw = grade = np.zeros_like(time)

    if time.size < 2:
        raise CycleError(f"{where}: only 1 data row (line {lines[0]}); a cycle needs at least 2 samples")
    _check_rows(where, lines, header, columns, speed_name, grade_name, time, speed, grade, grade_raw,
                values, max_speed)

    t0 = float(time[0])
    time = time - t0
    steps = np.diff(time)
    uniform = bool(np.allclose(steps, steps[0], rtol=1e-6, atol=1e-9))
    source_parts = [" ".join(comments) if comments else f"CSV file {where}"]
    if t0 != 0.0:
        source_parts.append(f"time shifted by {-t0:g} s to start at 0")
    if uniform:
        native_dt = float(time[-1]) / (time.size - 1)
    if uniform and native_dt <= DT_MAX:
        cycle = DrivingCycle(name=name, source="; ".join(source_parts), time=np.arange(time.size) * native_dt,
                             speed=speed, acceleration=central_acceleration(speed, native_dt), grade=grade,
                             dt=native_dt)
        if dt is not None and not math.isclose(dt, native_dt, rel_tol=1e-9):
            cycle = cycle.resample(dt)
        return cycle
    target = dt if dt is not None else min(max(float(steps.min()), 0.01), 1.0)
    source_parts.append("non-uniform time steps" if not uniform else f"time step {native_dt:g} s > {DT_MAX:g} s")
    grid, speed_out, grade_out = resample_onto_step(time, speed, grade, target, where)
    source_parts.append(f"resampled (linear) to dt = {target:g} s")
    return DrivingCycle(name=name, source="; ".join(source_parts), time=grid, speed=speed_out,
                        acceleration=central_acceleration(speed_out, target), grade=grade_out, dt=target)


def _check_header(header: list[str], where: str, line: int) -> dict[str, int]:
    allowed = (f"allowed columns: {TIME_COLUMN} (required), exactly one of "
               f"{', '.join(SPEED_COLUMNS)}, optionally one of {', '.join(GRADE_COLUMNS)}")
    columns: dict[str, int] = {}
    for index, label in enumerate(header):
        at = f"{where}, line {line}, column {index + 1}"
        if not label:
            raise CycleError(f"{at}: empty column name in the header; {allowed}")
        if label in columns:
            raise CycleError(f"{at}: column {label!r} appears twice (first as column {columns[label] + 1})")
        if label not in ALLOWED_COLUMNS:
            hint = ""
            if len(header) == 1 and any(sep in label for sep in ";\t|"):
                hint = " (columns must be separated by commas)"
            elif label.lower() in ALLOWED_COLUMNS:
                hint = f" (names are case-sensitive: did you mean {label.lower()!r}?)"
            elif _NUMBER.match(label):
                hint = " (the first non-comment line must be the header naming the columns)"
            raise CycleError(f"{at}: unknown column {label!r}{hint}; {allowed}")
        columns[label] = index
    if TIME_COLUMN not in columns:
        raise CycleError(f"{where}, line {line}: missing the time column {TIME_COLUMN!r}; {allowed}")
    speeds = [k for k in SPEED_COLUMNS if k in columns]
    if not speeds:
        raise CycleError(f"{where}, line {line}: no speed column; {allowed}")
    if len(speeds) > 1:
        raise CycleError(f"{where}, line {line}: two speed columns ({', '.join(speeds)}); give exactly one")
    grades = [k for k in GRADE_COLUMNS if k in columns]
    if len(grades) > 1:
        raise CycleError(f"{where}, line {line}: two grade columns ({', '.join(grades)}); give at most one")
    return columns


def _check_rows(where, lines, header, columns, speed_name, grade_name, time, speed, grade, grade_raw,
                values, max_speed) -> None:
    """Physical checks on the raw samples, each naming the first offending line."""
    def at(i: int, column: str) -> str:
        return f"{where}, line {lines[i]}, column {columns[column] + 1} ({column})"

    bad = np.flatnonzero(time < 0.0)
    if bad.size:
        i = bad[0]
        raise CycleError(f"{at(i, TIME_COLUMN)}: negative time {values[i, columns[TIME_COLUMN]]:g} s")
    bad = np.flatnonzero(np.diff(time) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        kind = "repeats" if time[i] == time[i - 1] else "goes back from"
        raise CycleError(f"{at(i, TIME_COLUMN)}: time {time[i]:g} s {kind} {time[i - 1]:g} s on line "
                         f"{lines[i - 1]}; time must strictly increase")
    bad = np.flatnonzero(speed < 0.0)
    if bad.size:
        i = bad[0]
        raise CycleError(f"{at(i, speed_name)}: negative speed {values[i, columns[speed_name]]:g}")
    bad = np.flatnonzero(speed > max_speed * (1.0 + 1e-12))
    if bad.size:
        i = bad[0]
        raise CycleError(f"{at(i, speed_name)}: speed {speed[i] * 3.6:.1f} km/h ({speed[i]:.2f} m/s) is above "
                         f"the speed limit {max_speed * 3.6:.1f} km/h ({max_speed:.2f} m/s) (max_speed; by default a data "
                         f"sanity limit above any bus)")
    if grade_name is not None:
        bad = np.flatnonzero(np.abs(grade) > MAX_GRADE_RAD * (1.0 + 1e-9))
        if bad.size:
            i = bad[0]
            raise CycleError(f"{at(i, grade_name)}: grade {grade_raw[i]:g} "
                             f"({math.tan(grade[i]) * 100.0:.1f} %) is beyond +-{MAX_GRADE_PCT:g} %")
    accel = np.diff(speed) / np.diff(time)
    bad = np.flatnonzero(~(np.abs(accel) <= MAX_ABS_ACCELERATION))
    if bad.size:
        i = bad[0] + 1
        raise CycleError(f"{at(i, speed_name)}: acceleration {accel[i - 1]:.3g} m/s^2 between line {lines[i - 1]} "
                         f"(t = {time[i - 1]:g} s) and line {lines[i]} (t = {time[i]:g} s) is beyond "
                         f"+-{MAX_ABS_ACCELERATION:g} m/s^2")


def write_cycle_csv(cycle: DrivingCycle, path: str | os.PathLike, comment: str | Iterable[str] | None = None,
                    speed_unit: str = "kmh", grade_unit: str | None = "pct", decimals: int | None = None) -> Path:
    """Write a cycle as CSV (atomically: temporary file, then rename); returns the path.

    speed_unit: 'kmh', 'mps' or 'mph'; grade_unit: 'pct', 'rad' or None (no grade column).
    decimals: fixed decimals for speed and grade (None: round-trip precision).
    """
    column = f"speed_{speed_unit}"
    if column not in SPEED_COLUMNS:
        raise CycleError(f"argument speed_unit={speed_unit!r}: must be one of kmh, mps, mph")
    if grade_unit not in (None, "pct", "rad"):
        raise CycleError(f"argument grade_unit={grade_unit!r}: must be 'pct', 'rad' or None")
    path = Path(path)
    speed = cycle.speed / SPEED_COLUMNS[column]
    header = [TIME_COLUMN, column]
    data = [cycle.time, speed]
    if grade_unit == "pct":
        header.append("grade_pct")
        data.append(np.tan(cycle.grade) * 100.0)
    elif grade_unit == "rad":
        header.append("grade_rad")
        data.append(cycle.grade)
    fmt = "{:.17g}" if decimals is None else "{:.%df}" % decimals
    time_fmt = "{:.10g}"
    lines = []
    if comment is not None:
        for text in ([comment] if isinstance(comment, str) else comment):
            lines.extend(f"# {part}".rstrip() for part in str(text).splitlines())
    lines.append(",".join(header))
    for k in range(len(cycle)):
        cells = [time_fmt.format(cycle.time[k])]
        for series in data[1:]:
            value = fmt.format(series[k] + 0.0)
            cells.append("0" if float(value) == 0.0 else value)
        lines.append(",".join(cells))
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, "\n".join(lines) + "\n")


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CycleError(f"{path}: cycle file not found") from None
    except IsADirectoryError:
        raise CycleError(f"{path}: is a directory, not a cycle CSV file") from None
    except OSError as exc:
        raise CycleError(f"{path}: cannot read the cycle file ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise CycleError(f"{path}, line {line}, column {column}: not UTF-8 text ({exc.reason}); "
                         f"save the CSV as UTF-8") from None


def read_cycle_csv(path: str | os.PathLike, name: str | None = None, dt: float | None = None,
                   max_speed: float = DEFAULT_MAX_SPEED) -> DrivingCycle:
    """Read and parse a cycle CSV file (UTF-8); errors name the file, line and column."""
    path = Path(path)
    return parse_cycle_csv(_read_text(path), filename=str(path), name=name, dt=dt, max_speed=max_speed)
