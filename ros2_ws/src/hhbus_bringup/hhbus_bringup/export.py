"""Exports of a recorded run (``./hhbus export RUN_OR_BAG --format mf4|parquet|csv``; docs/exports.md).

Every topic of the bag becomes a table: its messages' log times (``timestamp``, s: simulated time
in lockstep, wall time in realtime and on /diagnostics) and one channel per field, with the field's
unit. The units are those of the message definitions themselves (the comment after each field in
``hhbus_msgs/msg/*.msg``, :func:`message_units`), the one table the plant contract
(docs/plant_contract.md) refers to; fields without a unit (step, counters, flags, modes) get none,
dimensionless fractions and efficiencies ``1``.

- the hhbus topics: every primitive field, read as columns (``hhbus_bringup.bag.read_columns``);
- /clock: ``clock`` (s);
- /diagnostics: per status name N, ``N.level`` and ``N.<key>`` for every value that is a number or a
  boolean (texts are not channels), NaN in the messages that lack it; a key's unit is its suffix
  (``silent_ms`` -> ms, ``_pct`` -> %, ...).

Formats: MF4 (ASAM MDF 4.10 through asammdf, one channel group per topic with its own time
channel, the topic as the group's acquisition name), Parquet (pyarrow, one file per topic, the unit
of each column in its field metadata ``unit`` and the topic and type in the schema metadata), CSV (one
file per topic, ``name [unit]`` in the header, written by pyarrow's CSV writer). An export is
atomic: written beside its target under a temporary name and moved into place at the end, so an
error leaves nothing half-written (and an older export of the same name as it was).
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hhbus_common.errors import HhbusError

FORMATS = ("mf4", "parquet", "csv")
_DEFAULT_NAMES = {"mf4": "export.mf4", "parquet": "export_parquet", "csv": "export_csv"}
#: a unit in a .msg comment: the text before its first comma when it is one token (m/s, N*m, 1, ...)
_UNIT = re.compile(r"^[A-Za-z0-9/^*.\-]+$")
#: unit of a /diagnostics key by its suffix
_KEY_SUFFIX_UNITS = (("_ms", "ms"), ("_us", "us"), ("_pct", "%"), ("_hz", "Hz"), ("_s", "s"), ("_bar", "bar"),
                     ("_kwh", "kWh"), ("_km", "km"), ("_mb", "MB"), ("_bytes", "B"))


class ExportError(HhbusError):
    """A bag cannot be exported (not a bag, an unknown topic, an unwritable output)."""


@dataclass
class TopicTable:
    """One topic's messages as columns: log times (s) and {channel: (values, unit)}."""
    topic: str
    msgtype: str
    timestamps: np.ndarray
    channels: dict[str, tuple[np.ndarray, str]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.timestamps)


def message_units() -> dict[str, dict[str, str]]:
    """{'hhbus_msgs/msg/X': {field: unit}} from the comments of the message definitions (the unit is
    the comment's first comma-separated part when that is a single token: ``# m/s``, ``# 1, ...``)."""
    from hhbus_bringup.bag import TOPIC_TYPES, _msg_dirs  # the bag's own topic table (no node shell here)

    out: dict[str, dict[str, str]] = {}
    names = {t.split("/")[-1] for t in TOPIC_TYPES.values() if t.startswith("hhbus_msgs/")}
    for name in sorted(names):
        for d in _msg_dirs():
            path = d / f"{name}.msg"
            if path.is_file():
                out[f"hhbus_msgs/msg/{name}"] = _units_of_definition(path.read_text())
                break
    return out


def _units_of_definition(text: str) -> dict[str, str]:
    units = {}
    for line in text.splitlines():
        body, _, comment = line.partition("#")
        parts = body.split()
        if len(parts) < 2 or "=" in body:
            continue  # a comment line or a constant
        name = parts[1]
        first = comment.split(",")[0].strip()
        units[name] = first if first and _UNIT.match(first) else ""
    return units


def key_unit(key: str) -> str:
    for suffix, unit in _KEY_SUFFIX_UNITS:
        if key.endswith(suffix):
            return unit
    return ""


def _numeric(text: str):
    if text in ("True", "true"):
        return 1.0
    if text in ("False", "false"):
        return 0.0
    try:
        return float(text)
    except ValueError:
        return None


def load_tables(path, topics=None) -> list[TopicTable]:
    """The tables of ``topics`` (default: every topic of the bag), in the bag's topic order."""
    # deferred: rosbags and mcap (hhbus_bringup.bag); ./hhbus --help imports this module for FORMATS
    from hhbus_bringup.bag import BagError, bag_dir, read_columns, read_messages, read_raw, topic_counts

    try:
        directory = bag_dir(path)
        counts = topic_counts(directory)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 -- rosbags/mcap raise their own types on a damaged bag
        raise ExportError(f"{path}: cannot read the bag: {exc}") from None
    if topics:
        unknown = [t for t in topics if t not in counts]
        if unknown:
            raise ExportError(f"argument --topics: {', '.join(unknown)} not in {directory} "
                              f"(it holds {', '.join(sorted(counts))})")
        wanted = list(dict.fromkeys(topics))
    else:
        wanted = [t for t in counts if counts[t]]
    units = message_units()
    try:
        stamps: dict[str, list] = {t: [] for t in wanted}
        types: dict[str, str] = {}
        for topic, msgtype, ts, _data in read_raw(directory, wanted):
            stamps[topic].append(ts)
            types[topic] = msgtype
        columns = read_columns(directory, wanted)
        tables = []
        for topic in wanted:
            if not stamps[topic]:
                continue
            ts = np.asarray(stamps[topic], dtype=np.int64)
            table = TopicTable(topic, types[topic], ts * 1e-9)
            cols = columns.get(topic) or {}
            if cols:
                field_units = units.get(types[topic], {})
                for name, values in cols.items():
                    table.channels[name] = (values, field_units.get(name, ""))
            else:
                _decoded_channels(table, read_messages(directory, [topic]))
            tables.append(table)
    except HhbusError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise ExportError(f"{path}: cannot read the bag: {exc}") from None
    return tables


def _decoded_channels(table: TopicTable, messages) -> None:
    """Channels of a topic with nested fields: /clock's time, /diagnostics' key/values, else the
    numeric leaves of each message (dotted names)."""
    rows: list[dict[str, float]] = []
    for _topic, _ts, msg in messages:
        rows.append(_flatten(msg))
    names = list(dict.fromkeys(k for row in rows for k in row))
    for name in names:
        values = np.array([row.get(name, np.nan) for row in rows], dtype=np.float64)
        unit = "s" if table.msgtype == "rosgraph_msgs/msg/Clock" else key_unit(name.rpartition(".")[2])
        table.channels[name] = (values, unit)


def _flatten(msg) -> dict[str, float]:
    if getattr(msg, "__msgtype__", "") == "diagnostic_msgs/msg/DiagnosticArray":
        out = {}
        for status in msg.status:
            out[f"{status.name}.level"] = float(status.level)
            for kv in status.values:
                value = _numeric(kv.value)
                if value is not None:
                    out[f"{status.name}.{kv.key}"] = value
        return out
    out = {}
    _leaves(msg, "", out)
    return out


def _leaves(obj, prefix: str, out: dict) -> None:
    if getattr(obj, "__msgtype__", "") in ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"):
        out[prefix.rstrip(".") or "time"] = obj.sec + obj.nanosec * 1e-9
        return
    for name in getattr(obj, "__dataclass_fields__", {}):
        if name.startswith("__"):
            continue
        value = getattr(obj, name)
        if isinstance(value, (bool, int, float, np.integer, np.floating)):
            out[prefix + name] = float(value)
        elif hasattr(value, "__dataclass_fields__"):
            _leaves(value, f"{prefix}{name}.", out)


# ------------------------------------------------------------------------------------ writers
def _file_name(topic: str) -> str:
    return topic.strip("/").replace("/", ".") or "root"


def _plain(values: np.ndarray) -> np.ndarray:
    return values.astype(np.uint8) if values.dtype == np.bool_ else values


def write_mf4(tables: list[TopicTable], target: Path, source: str = "") -> None:
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    try:
        for table in tables:
            signals = [Signal(samples=_plain(values), timestamps=table.timestamps, name=name, unit=unit,
                              comment=f"{table.topic} {table.msgtype}.{name}",
                              master_metadata=("timestamp", 1))  # the time channel (PlantState has a 'time')
                       for name, (values, unit) in table.channels.items()]
            if signals:
                mdf.append(signals, acq_name=table.topic, comment=f"{table.topic} ({table.msgtype}) {source}".strip())
        mdf.save(target, overwrite=True)
    finally:
        mdf.close()


def _arrow_table(table: TopicTable, csv_names: bool = False):
    import pyarrow as pa

    def column_name(name, unit):
        return f"{name} [{unit}]" if csv_names and unit else name

    arrays = [pa.array(table.timestamps)]
    schema_fields = [pa.field(column_name("timestamp", "s"), pa.float64(), metadata={"unit": "s"})]
    for name, (values, unit) in table.channels.items():
        array = pa.array(values)
        arrays.append(array)
        schema_fields.append(pa.field(column_name(name, unit), array.type, metadata={"unit": unit}))
    schema = pa.schema(schema_fields, metadata={"topic": table.topic, "msgtype": table.msgtype})
    return pa.Table.from_arrays(arrays, schema=schema)


def write_parquet(tables: list[TopicTable], target: Path, source: str = "") -> None:
    import pyarrow.parquet as pq

    target.mkdir()
    for table in tables:
        pq.write_table(_arrow_table(table), target / f"{_file_name(table.topic)}.parquet")


def write_csv(tables: list[TopicTable], target: Path, source: str = "") -> None:
    import pyarrow.csv as pcsv

    target.mkdir()
    for table in tables:
        pcsv.write_csv(_arrow_table(table, csv_names=True), target / f"{_file_name(table.topic)}.csv")


WRITERS = {"mf4": write_mf4, "parquet": write_parquet, "csv": write_csv}


def default_output(path, fmt: str) -> Path:
    """Beside the bag: RUN/export.mf4, RUN/export_parquet/, RUN/export_csv/."""
    from hhbus_bringup.bag import bag_dir  # deferred: as in load_tables

    return bag_dir(path).parent / _DEFAULT_NAMES[fmt]


def export(path, fmt: str, out=None, topics=None) -> tuple[Path, list[TopicTable]]:
    """Export the bag of ``path`` (a run directory or a bag directory) to ``out``; (path, tables)."""
    if fmt not in FORMATS:
        raise ExportError(f"argument --format: {fmt!r} is not one of {', '.join(FORMATS)}")
    tables = load_tables(path, topics)
    if not tables:
        raise ExportError(f"{path}: the bag holds no message to export")
    target = Path(out) if out else default_output(path, fmt)
    if not target.parent.is_dir():
        raise ExportError(f"argument --out: {target.parent} is not a directory")
    write_atomic(target, lambda tmp: WRITERS[fmt](tables, tmp, source=str(path)), fmt == "mf4")
    return target, tables


def write_atomic(target: Path, write, is_file: bool) -> None:
    """``write(tmp)`` into a temporary name beside ``target`` (a file or a new directory), then moved
    into place; on any error the temporary is removed and ``target`` is left as it was."""
    parent = target.parent
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise ExportError(f"argument --out: cannot write in {parent}: {exc.strerror or exc}") from None
    tmp = work / ("out" + target.suffix if is_file else "out")
    old = None
    try:
        write(tmp)
        if target.is_dir() and not target.is_symlink():
            if is_file:
                raise ExportError(f"argument --out: {target} is a directory")
            old = work / "previous"
            os.replace(target, old)
        elif target.exists() and not is_file:
            raise ExportError(f"argument --out: {target} exists and is not a directory")
        os.replace(tmp, target)
    except OSError as exc:
        if old is not None and not target.exists():
            os.replace(old, target)
        raise ExportError(f"argument --out: cannot write {target}: {exc.strerror or exc}") from None
    except BaseException:
        if old is not None and not target.exists():
            os.replace(old, target)
        raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
