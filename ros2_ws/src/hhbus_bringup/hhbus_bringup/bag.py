"""rosbag2 (MCAP storage) writing, reading and crash recovery for hhbus runs. No rclpy here.

Writing goes through ``rosbags.rosbag2.Writer`` (rosbag2 format version 9, MCAP storage), with
the message definitions (``ros2msg``) and the ROS type hashes (RIHS01) embedded, so rosbags, the
mcap library, ``ros2 bag info`` and Foxglove read the result; :class:`BagWriter` only keeps each
message in a list until its chunk closes (the same bytes, a quarter of the cost per message).
Reading for the report goes by arrays per field (:func:`read_columns`), not by message objects.

Chunking and the loss bound. rosbags' MCAP writer keeps the open chunk in memory and writes it
when it passes 1 MiB. :class:`BagWriter` closes the chunk earlier, whenever it holds
``chunk_bytes`` (default 64 KiB) or its first message is ``chunk_period_s`` (default 0.5 s, wall)
old, and then flushes the file to the OS. A recorder killed with SIGKILL therefore leaves an MCAP
file whose every complete chunk reads back; what is lost is the open chunk only: at most
``chunk_bytes`` of messages and at most ``chunk_period_s`` of wall time (plus the messages the
recorder had not yet taken from DDS). :func:`recover_bag` turns such a file (no summary, no
metadata.yaml) into a complete rosbag2 directory again.
"""
from __future__ import annotations

import os
import shutil
import struct
import time
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hhbus_common.errors import HhbusError

HHBUS_MSG_TYPES = ("CycleReference", "PlantState", "DriverCommand", "HstCommand")
DEFAULT_CHUNK_BYTES = 64 * 1024
DEFAULT_CHUNK_PERIOD_S = 0.5

#: the topics of a run and their types (same table as hhbus_node_shell.TOPIC_TYPES,
#: repeated here so this module needs no rclpy)
TOPIC_TYPES = {
    "/hhbus/cycle/reference": "hhbus_msgs/msg/CycleReference",
    "/hhbus/plant/state": "hhbus_msgs/msg/PlantState",
    "/hhbus/driver/command": "hhbus_msgs/msg/DriverCommand",
    "/hhbus/hst/command": "hhbus_msgs/msg/HstCommand",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


class BagError(HhbusError):
    """A bag directory is missing, unreadable or not an hhbus run."""


def _msg_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / "hhbus_msgs" / "msg")
    # the source tree (running from a checkout without the colcon install on the path)
    dirs.append(Path(__file__).resolve().parents[2] / "hhbus_msgs" / "msg")
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "ros2_ws" / "src" / "hhbus_msgs" / "msg"
        if cand.is_dir():
            dirs.append(cand)
            break
    return dirs


_TYPESTORE = None


def typestore():
    """rosbags typestore: ROS 2 Jazzy's standard types plus the hhbus_msgs definitions."""
    global _TYPESTORE
    if _TYPESTORE is not None:
        return _TYPESTORE
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in HHBUS_MSG_TYPES:
        for d in _msg_dirs():
            path = d / f"{name}.msg"
            if path.is_file():
                types.update(get_types_from_msg(path.read_text(), f"hhbus_msgs/msg/{name}"))
                break
        else:
            raise BagError(f"hhbus_msgs/msg/{name}.msg not found (looked in {', '.join(map(str, _msg_dirs()))})")
    store.register(types)
    _TYPESTORE = store
    return store


#: an MCAP Message record's head: opcode 0x05, record length, channel id, sequence, log time, publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_HEAD_FIXED = _MESSAGE_HEAD.size - 9  # the record's length counts the fields after its opcode and length
_MESSAGE_RECORD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                            ("log_time", "<u8"), ("publish_time", "<u8")])
#: rosbags' McapWriter closes a chunk itself once it passes 1 MiB
_ROSBAGS_CHUNK_LIMIT = 2**20


class BagWriter:
    """A rosbag2 (v9, MCAP) writer with bounded chunks; ``write`` takes the CDR bytes as received.

    rosbags' Writer opens the bag, adds the connections (schemas, channels), closes each chunk and
    writes the summary and metadata.yaml. The messages of the open chunk are only kept in a list
    by ``write`` (~0.5 us; rosbags' ``Writer.write`` built each record in a BytesIO, ~4 us) and
    handed to rosbags' pending chunk when it is closed, as the records its ``McapWriter.write``
    makes: the file is byte for byte the one rosbags writes message by message
    (tests/test_bag_writer.py)."""

    def __init__(self, path: str | os.PathLike, topics: dict[str, str],
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES, chunk_period_s: float = DEFAULT_CHUNK_PERIOD_S,
                 custom_data: dict[str, str] | None = None):
        store = typestore()
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.chunk_period_s = float(chunk_period_s)
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self.writer.set_custom_data(key, str(value))
        self.writer.open()
        # every connection (and with it every schema) is added before the first message, so
        # the first chunk carries all schemas and channels: any complete chunk prefix decodes
        self._channel = {topic: self.writer.add_connection(topic, msgtype, typestore=store).id
                         for topic, msgtype in topics.items()}
        self._written = {cid: 0 for cid in self._channel.values()}  # messages per channel in closed chunks
        self._pending: list[tuple[int, int, bytes]] = []  # (channel id, timestamp, data) of the open chunk
        # the open chunk's size as rosbags counts it (the first chunk holds the schemas and channels)
        self._pending_bytes = self.writer.storage.chunk.bio.tell()
        # a chunk closes at chunk_bytes, or where rosbags would close it itself (past 1 MiB)
        self._limit = min(self.chunk_bytes, _ROSBAGS_CHUNK_LIMIT + 1)
        self._chunk_opened: float | None = None
        self.chunks_written = 0
        self.closed = False

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._pending.append((self._channel[topic], timestamp_ns, data))
        if self._chunk_opened is None:
            self._chunk_opened = time.monotonic()
        self._pending_bytes += _MESSAGE_HEAD.size + len(data)
        if self._pending_bytes >= self._limit:
            if self._pending_bytes >= self.chunk_bytes:
                self._flush_chunk()
            else:  # past rosbags' own limit (chunk_bytes > 1 MiB): closed as rosbags closes it
                self._hand_over()
                self.writer.storage.close_chunk()
                self._pending_bytes = 0

    def tick(self) -> None:
        """Close the open chunk if it is older than ``chunk_period_s`` (call it from a timer)."""
        if (self._chunk_opened is not None and not self.closed
                and time.monotonic() - self._chunk_opened >= self.chunk_period_s):
            self._flush_chunk()

    def _hand_over(self) -> None:
        """The open chunk's messages into rosbags' pending chunk, its counts and time bounds, as
        ``McapWriter.write`` and ``Writer.write`` leave them message by message."""
        pending = self._pending
        if not pending:
            return
        writer = self.writer
        storage = writer.storage
        chunk = storage.chunk
        index = chunk.msgs
        offset = chunk.bio.tell()
        records = []
        pack = _MESSAGE_HEAD.pack
        written = self._written
        low, high = chunk.message_start_time, chunk.message_end_time
        for cid, stamp, data in pending:
            index[cid].append((stamp, offset))
            size = len(data)
            records.append(pack(0x05, _MESSAGE_HEAD_FIXED + size, cid, 0, stamp, stamp))
            records.append(data)
            offset += _MESSAGE_HEAD.size + size
            written[cid] += 1
            if stamp < low:
                low = stamp
            if stamp > high:
                high = stamp
        chunk.bio.write(b"".join(records))
        chunk.message_start_time, chunk.message_end_time = low, high
        storage.message_start_time = min(storage.message_start_time, low)
        storage.message_end_time = max(storage.message_end_time, high)
        writer.min_timestamp = min(writer.min_timestamp, low)
        writer.max_timestamp = max(writer.max_timestamp, high)
        for cid, count in written.items():
            storage.channel_stats[cid] = writer.counts[cid] = count
        pending.clear()

    def _flush_chunk(self) -> None:
        self._hand_over()
        storage = self.writer.storage
        if storage.chunk.msgs:  # only chunks holding messages (the first also holds the schemas)
            storage.close_chunk()
            self.chunks_written += 1
        storage.bio.flush()
        self._pending_bytes = storage.chunk.bio.tell()
        self._chunk_opened = None

    def counts(self) -> dict[str, int]:
        """Messages written per topic (the open chunk's included)."""
        pending: dict[int, int] = {}
        for cid, _stamp, _data in self._pending:
            pending[cid] = pending.get(cid, 0) + 1
        return {topic: self._written[cid] + pending.get(cid, 0) for topic, cid in self._channel.items()}

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._hand_over()
            self.writer.close()
            try:
                fd = os.open(self.path, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError:
                pass


# ---------------------------------------------------------------------------------- reading
def bag_dir(path: str | os.PathLike) -> Path:
    """The rosbag2 directory of ``path``: the directory itself or a run directory holding ``bag/``."""
    p = Path(path)
    if (p / "metadata.yaml").is_file():
        return p
    if (p / "bag" / "metadata.yaml").is_file():
        return p / "bag"
    if p.is_dir() and list(p.glob("*.mcap")):
        raise BagError(f"{p}: no metadata.yaml (the recorder did not finish); run `hhbus bag recover {p}` "
                       "or hhbus_bringup.bag.recover_bag")
    raise BagError(f"{p}: not a rosbag2 directory (no metadata.yaml)")


def read_raw(path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, timestamp_ns, cdr bytes) of every message, in timestamp order."""
    with Reader(bag_dir(path)) as reader:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, ts, data in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, ts, bytes(data)


def read_messages(path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
    """(topic, timestamp_ns, decoded message) of every message, in timestamp order, decoded by
    the definitions the bag carries (ours for a bag without them): a bag recorded before a field
    was added (HstCommand.emotor_enabled) decodes without it, and `msg_to_sample` gives the
    field its default."""
    with AnyReader([bag_dir(path)], default_typestore=typestore()) as reader:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, ts, data in reader.messages(connections=conns):
            yield conn.topic, ts, reader.deserialize(bytes(data), conn.msgtype)


#: numpy type of each primitive ROS field type, little-endian (its size is its CDR alignment)
_NUMPY_TYPES = {"bool": "?", "byte": "u1", "char": "u1", "octet": "u1", "uint8": "u1", "int8": "i1",
                "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4", "uint64": "<u8",
                "int64": "<i8", "float32": "<f4", "float64": "<f8"}
_HEADER_EMPTY_FRAME_ID_END = 13  # body offset after std_msgs/Header: stamp (8), frame_id length (4), its NUL


def _primitive_fields(store, msgtype: str) -> tuple[list[tuple[str, str]], bool]:
    """(name, ROS type) of the top-level primitive fields of ``msgtype``, in order (a leading
    std_msgs/Header not listed), and whether every other field is one."""
    _consts, defs = store.fielddefs[msgtype]
    out, complete = [], True
    for i, (name, (_kind, spec)) in enumerate(defs):
        if i == 0 and spec == "std_msgs/msg/Header":
            continue
        ros_type = spec[0] if isinstance(spec, tuple) else spec
        if ros_type in _NUMPY_TYPES:
            out.append((name, ros_type))
        else:
            complete = False
    return out, complete


def _fixed_layout(store, msgtype: str):
    """numpy dtype of the whole CDR message as the graph's nodes write it (little-endian, a
    std_msgs/Header with an empty frame_id, then primitive fields, each aligned to its own size
    from the body start; hhbus_node_shell.cdr), or None when ``msgtype`` is not of that shape.
    ``__encapsulation`` and ``__frame_id_length`` let the caller check that a message has it."""
    _consts, defs = store.fielddefs[msgtype]
    if not defs or defs[0][1][1] != "std_msgs/msg/Header":
        return None
    body, complete = _primitive_fields(store, msgtype)
    if not complete:
        return None
    names, formats, offsets = ["__encapsulation", "__frame_id_length"], ["u1", "<u4"], [1, 4 + 8]
    off = _HEADER_EMPTY_FRAME_ID_END
    for name, ros_type in body:
        size = np.dtype(_NUMPY_TYPES[ros_type]).itemsize
        off += -off % size
        names.append(name)
        formats.append(_NUMPY_TYPES[ros_type])
        offsets.append(4 + off)
        off += size
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": 4 + off})


def _as_decoded(column: np.ndarray) -> np.ndarray:
    """A column in the dtype numpy gives the deserialised values (Python int, float, bool):
    int64, float64, bool."""
    kind = column.dtype.kind
    if kind == "f":
        return column.astype(np.float64)
    if kind in "iu" and not (column.dtype == np.uint64 and column.size and column.max() >= 2**63):
        return column.astype(np.int64)
    return column.astype(column.dtype.newbyteorder("="))


def _decode_columns(store, msgtype: str, blobs: list) -> dict[str, np.ndarray]:
    """{field: array} of the primitive top-level fields of ``blobs`` (CDR bytes of ``msgtype``).
    One numpy call when every message has the graph's fixed layout (the recorder's bags: one
    frombuffer over the joined bytes), else message by message through rosbags."""
    layout = _fixed_layout(store, msgtype)
    if isinstance(blobs, np.ndarray):  # the messages as rows of bytes (_indexed_messages)
        rows = np.ascontiguousarray(blobs).reshape(-1).view(layout)
        if np.all(rows["__encapsulation"] == 1) and np.all(rows["__frame_id_length"] == 1):
            return {name: _as_decoded(rows[name]) for name in layout.names if not name.startswith("__")}
        blobs = [row.tobytes() for row in blobs]
    elif layout is not None and all(len(b) == layout.itemsize for b in blobs):
        rows = np.frombuffer(b"".join(blobs), dtype=layout)
        if np.all(rows["__encapsulation"] == 1) and np.all(rows["__frame_id_length"] == 1):
            return {name: _as_decoded(rows[name]) for name in layout.names if not name.startswith("__")}
    names = [name for name, _t in _primitive_fields(store, msgtype)[0]]
    messages = [store.deserialize_cdr(bytes(b), msgtype) for b in blobs]
    return {name: np.array([getattr(m, name) for m in messages]) for name in names}


def _indexed_messages(mcap_path: Path, topics: set[str]) -> dict[str, tuple[str, np.ndarray] | None] | None:
    """{topic: (msgtype, the messages' bytes as rows of a uint8 array)} of an MCAP file with
    uncompressed chunks (the recorder's bags), found through the file's own indexes (summary,
    chunk and message indexes) with numpy, in (log time, file position) order; a topic with no
    message is absent, one whose messages differ in length (or type) is None, and the whole
    answer None for another kind of file: read those through rosbags."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
        f.seek(0)
        raw = f.read()
    if summary is None or any(c.compression for c in summary.chunk_indexes):
        return None
    from numpy.lib.stride_tricks import sliding_window_view
    data = np.frombuffer(raw, dtype=np.uint8)
    channels = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
    found: dict[int, tuple[list, list]] = {cid: ([], []) for cid in channels}
    for chunk in summary.chunk_indexes:
        records = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size
        for cid, at in chunk.message_index_offsets.items():
            if cid in found:  # MessageIndex: opcode, length, channel id, pairs' length, (log time, offset) pairs
                count = int(np.frombuffer(raw, dtype="<u4", count=1, offset=at + 11)[0]) // 16
                pairs = np.frombuffer(raw, dtype="<u8", count=2 * count, offset=at + 15).reshape(-1, 2)
                found[cid][0].append(pairs[:, 0])
                found[cid][1].append(records + pairs[:, 1].astype(np.int64))
    out: dict[str, tuple[str, np.ndarray] | None] = {}
    per_topic: dict[str, list] = {}
    for cid, (stamps, positions) in found.items():
        if stamps:
            ch = channels[cid]
            per_topic.setdefault(ch.topic, []).append((summary.schemas[ch.schema_id].name, cid,
                                                       np.concatenate(stamps), np.concatenate(positions)))
    for topic, parts in per_topic.items():
        if len({msgtype for msgtype, *_ in parts}) > 1:
            out[topic] = None
            continue
        stamps = np.concatenate([p[2] for p in parts])
        positions = np.concatenate([p[3] for p in parts])
        ids = np.concatenate([np.full(len(p[3]), p[1]) for p in parts])
        order = np.lexsort((positions, stamps))
        positions, ids = positions[order], ids[order]
        # each Message record: opcode 0x05, length, channel id, sequence, log time, publish time, data
        # the records' bytes as rows: a window of the file at each record (a view; the rows copied once)
        head = sliding_window_view(data, _MESSAGE_HEAD.size)[positions].reshape(-1).view(_MESSAGE_RECORD)
        lengths = head["length"]
        if np.any(head["op"] != 0x05) or np.any(head["channel"] != ids) or np.any(head["log_time"] != stamps[order]):
            return None  # not the file its indexes describe
        if np.any(lengths != lengths[0]):
            out[topic] = None
            continue
        size = int(lengths[0]) - _MESSAGE_HEAD_FIXED
        out[topic] = (parts[0][0], sliding_window_view(data, size)[positions + _MESSAGE_HEAD.size])
    return out


def read_columns(path, topics: Iterable[str]) -> dict[str, dict[str, np.ndarray]]:
    """{topic: {field: array}}: every primitive top-level field of every message of ``topics``, in
    the bag's (timestamp) order, decoded by the definitions the bag carries (ours for a bag without
    them), in the dtypes numpy gives the deserialised values (int64, float64, bool): equal to
    ``np.array([getattr(m, field) for m in read_messages(...)])``, without a message object per
    message (82,000 steps: ~0.3 s instead of ~10 s; tests/test_report_reading.py). The recorder's
    bags are found through the MCAP's indexes and decoded in one numpy call per topic; any other
    bag goes through rosbags' reader. A topic with no message in the bag is absent."""
    wanted = set(topics)
    directory = bag_dir(path)
    with AnyReader([directory], default_typestore=typestore()) as reader:
        store = reader.typestore
        files = sorted(directory.glob("*.mcap"))
        indexed = _indexed_messages(files[0], wanted) if len(files) == 1 else None
        out = {}
        if indexed is not None:
            for topic, found in indexed.items():
                layout = None if found is None else _fixed_layout(store, found[0])
                if layout is not None and found[1].shape[1] == layout.itemsize:
                    out[topic] = _decode_columns(store, found[0], found[1])
            wanted = {t for t, found in indexed.items() if t not in out}  # the rest through rosbags
            if not wanted:
                return out
        conns = [c for c in reader.connections if c.topic in wanted]
        blobs: dict[tuple[str, str], list] = {}
        by_conn = {}
        for conn in conns:
            by_conn[conn.id] = blobs.setdefault((conn.topic, conn.msgtype), [])
        for conn, _ts, data in reader.messages(connections=conns):
            by_conn[conn.id].append(data)
        kinds: dict[str, list[str]] = {}
        for topic, msgtype in blobs:
            kinds.setdefault(topic, []).append(msgtype)
        for topic, msgtypes in kinds.items():
            if len(msgtypes) > 1:
                raise BagError(f"{path}: topic {topic} is recorded with several types ({', '.join(msgtypes)})")
            if blobs[(topic, msgtypes[0])]:
                out[topic] = _decode_columns(store, msgtypes[0], blobs[(topic, msgtypes[0])])
        return out


def topic_counts(path) -> dict[str, int]:
    with Reader(bag_dir(path)) as reader:
        out: dict[str, int] = {}
        for c in reader.connections:
            out[c.topic] = out.get(c.topic, 0) + c.msgcount
        return out


def read_mcap_prefix(mcap_path: str | os.PathLike):
    """Schemas, channels and messages of every complete record of a (possibly truncated) MCAP file.

    Returns (schemas {id: Schema}, channels {id: Channel}, messages [Message], complete: bool);
    ``complete`` is False when the file ends inside a record (the open chunk of a killed recorder).
    """
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages = {}, {}, []
    complete = True
    with open(mcap_path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except Exception:  # noqa: BLE001 - truncated tail (EndOfFile, short read, bad CRC)
            complete = False
    return schemas, channels, messages, complete


def recover_bag(path: str | os.PathLike) -> dict:
    """Rewrite the MCAP of an unfinished bag directory (recorder killed) into a complete rosbag2.

    Every message of every complete chunk is kept. Returns {"messages": n, "topics": {...}}.
    """
    p = Path(path)
    mcaps = sorted(p.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{p}: no .mcap file to recover")
    schemas, channels, messages, _complete = read_mcap_prefix(mcaps[0])
    store = typestore()
    tmp = p.with_name(p.name + ".recovering")
    if tmp.exists():
        shutil.rmtree(tmp)
    writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data("hhbus.recovered_from", mcaps[0].name)
    writer.open()
    conns = {}
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        msgtype = schema.name if schema else TOPIC_TYPES.get(ch.topic)
        try:
            conns[cid] = writer.add_connection(ch.topic, msgtype, typestore=store)
        except Exception:  # noqa: BLE001 - unknown type: keep its own definition
            conns[cid] = writer.add_connection(ch.topic, msgtype, msgdef=schema.data.decode(),
                                               rihs01="RIHS01_" + "0" * 64)
    counts: dict[str, int] = {}
    for m in sorted(messages, key=lambda m: (m.log_time, m.sequence)):
        conn = conns.get(m.channel_id)
        if conn is None:
            continue
        writer.write(conn, m.log_time, m.data)
        counts[conn.topic] = counts.get(conn.topic, 0) + 1
    writer.close()
    broken = p.with_name(p.name + ".unfinished")
    if broken.exists():
        shutil.rmtree(broken)
    p.rename(broken)
    tmp.rename(p)
    # keep the recovered file under the directory's own name and drop the unfinished copy
    produced = p / f"{tmp.name}.mcap"
    target = p / f"{p.name}.mcap"
    if produced.exists() and produced != target:
        produced.rename(target)
        meta = (p / "metadata.yaml").read_text().replace(produced.name, target.name)
        (p / "metadata.yaml").write_text(meta)
    shutil.rmtree(broken)
    return {"messages": sum(counts.values()), "topics": counts}
