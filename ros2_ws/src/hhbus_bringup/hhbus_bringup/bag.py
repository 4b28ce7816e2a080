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

import errno
import os
import shutil
import struct
import time
import zlib
from collections import defaultdict
from contextlib import contextmanager
from io import BytesIO
from pathlib import Path
from typing import Iterable, Iterator

import lz4.frame
import numpy as np
import zstandard
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from numpy.lib.stride_tricks import sliding_window_view
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hhbus_common.errors import HhbusError
from hhbus_bringup.bag_check import precheck, salvage
from hhbus_bringup.bag_errors import BagError  # noqa: F401 (hhbus_bringup.bag.BagError stays)

try:
    from compression import zstd  # Python >= 3.14
except ImportError:
    from backports import zstd

HHBUS_MSG_TYPES = ("CycleReference", "PlantState", "DriverCommand", "HstCommand")
DEFAULT_CHUNK_BYTES = 64 * 1024
DEFAULT_CHUNK_PERIOD_S = 0.5
#: MCAP chunk compression (rosbag2's MCAP storage offers both); the default from bench/bag_write.py
COMPRESSIONS = ("none", "zstd", "lz4")
DEFAULT_COMPRESSION = "zstd"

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


def _compressor(name: str):
    """The chunk compressor of ``name`` (``none``, ``zstd`` at level 1, ``lz4`` frames) and its MCAP
    compression string."""
    if name == "zstd":
        return "zstd", lambda data: zstd.compress(data, 1)
    if name == "lz4":
        return "lz4", lz4.frame.compress
    if name == "none":
        return "", bytes
    raise HhbusError(f"bag compression {name!r}: unknown (one of {', '.join(COMPRESSIONS)})")


_CHUNK_HEAD = struct.Struct("<QQQI")  # Chunk: message start and end time, uncompressed size, uncompressed CRC
_FOOTER = struct.Struct("<BQQQI")  # Footer record: opcode, length, summary start, summary offset start, summary CRC
_DATA_END_SIZE = 13  # DataEnd record: opcode, length, data section CRC


class _CheckedMcapWriter(McapWriter):
    """rosbags' MCAP storage writer with the CRCs rosbag2's MCAP writer writes (every chunk's CRC of
    its uncompressed records, the data section's CRC in DataEnd, the summary's in the Footer; rosbags
    writes 0 for each) and chunk compression ``none``, ``zstd`` or ``lz4`` (:meth:`use_compression`).
    The data section's CRC runs over the bytes as they are written; the Metadata record rosbags adds
    at ``close`` and the summary are read back from the file (a few KiB)."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, CompressionMode.NONE)
        self.bio.flush()
        head = self.path.read_bytes()  # magic and Header record
        self._crc: int | None = zlib.crc32(head)
        self._crc_end = len(head)
        self.use_compression("none")

    def use_compression(self, name: str) -> None:
        self.compression, self.compressor = _compressor(name)

    def close_chunk(self) -> None:
        """rosbags' ``close_chunk`` (Chunk, its MessageIndex records, the ChunkIndex kept for the
        summary) with the chunk's CRC and its compression."""
        chunk = self.chunk
        records = chunk.bio.getvalue()
        compressed = self.compressor(records)
        comp = self.compression.encode()
        body = b"".join((_CHUNK_HEAD.pack(chunk.message_start_time, chunk.message_end_time, len(records),
                                          zlib.crc32(records)),
                         struct.pack("<I", len(comp)), comp, struct.pack("<Q", len(compressed))))
        chunk_start = self.bio.tell()
        out = [struct.pack("<BQ", 0x06, len(body) + len(compressed)), body, compressed]
        offset = chunk_start + 9 + len(body) + len(compressed)
        chunk_end = offset
        index_offsets = []
        for cid, msgs in chunk.msgs.items():
            index_offsets.append(struct.pack("<HQ", cid, offset))
            pairs = np.asarray(msgs, dtype="<u8").tobytes()
            rec = struct.pack("<BQHI", 0x07, 6 + len(pairs), cid, len(pairs))
            out += (rec, pairs)
            offset += len(rec) + len(pairs)
        data = b"".join(out)
        if self._crc is not None:
            self._crc = zlib.crc32(data, self._crc) if chunk_start == self._crc_end else None
            self._crc_end = chunk_start + len(data)
        self.bio.write(data)
        offsets = b"".join(index_offsets)
        rec = BytesIO()
        rec.write(struct.pack("<QQQQI", chunk.message_start_time, chunk.message_end_time, chunk_start,
                              chunk_end - chunk_start, len(offsets)))
        rec.write(offsets)
        rec.write(struct.pack("<QI", offset - chunk_end, len(comp)) + comp
                  + struct.pack("<QQ", len(compressed), len(records)))
        self.chunks.append(rec)
        self.chunk = type(chunk)(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)
        with open(self.path, "r+b") as f:
            size = f.seek(0, os.SEEK_END)
            f.seek(size - 8 - _FOOTER.size)
            _op, _len, summary_start, _offsets, _crc = _FOOTER.unpack(f.read(_FOOTER.size))
            data_end = summary_start - _DATA_END_SIZE
            if self._crc is not None and data_end >= self._crc_end:
                f.seek(self._crc_end)
                crc = zlib.crc32(f.read(data_end - self._crc_end), self._crc)  # the Metadata record
                f.seek(data_end + 9)
                f.write(struct.pack("<I", crc))
            f.seek(summary_start)
            summary = f.read(size - 8 - 4 - summary_start)  # through the Footer's summary offset start
            f.write(struct.pack("<I", zlib.crc32(summary)))


class _CheckedWriter(Writer):
    """rosbags' rosbag2 Writer on :class:`_CheckedMcapWriter`."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CheckedMcapWriter}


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
                 custom_data: dict[str, str] | None = None, compression: str = DEFAULT_COMPRESSION,
                 crcs: bool = True, definitions: dict[str, str] | None = None):
        store = typestore()
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.chunk_period_s = float(chunk_period_s)
        _compressor(compression)  # an unknown name refused before the directory is made
        self.writer = (_CheckedWriter if crcs else Writer)(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self.writer.set_custom_data(key, str(value))
        self.writer.open()
        if crcs:
            self.writer.storage.use_compression(compression)
        elif compression != "none":
            raise HhbusError("bag compression without CRCs: not offered (rosbags' own writer)")
        # every connection (and with it every schema) is added before the first message, so
        # the first chunk carries all schemas and channels: any complete chunk prefix decodes
        definitions = definitions or {}
        self._channel = {topic: (self.writer.add_connection(topic, msgtype, typestore=store)
                                 if msgtype in store.fielddefs or topic not in definitions else
                                 # a type we do not know (a recovered bag's): its own definition
                                 self.writer.add_connection(topic, msgtype, msgdef=definitions[topic],
                                                            rihs01="RIHS01_" + "0" * 64)).id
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
        self.failed: str | None = None

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Take one message; a failed write (disk full) raises BagError once (``failed`` holds it),
        and the messages after it are dropped."""
        if self.failed:
            return
        self._pending.append((self._channel[topic], timestamp_ns, data))
        if self._chunk_opened is None:
            self._chunk_opened = time.monotonic()
        self._pending_bytes += _MESSAGE_HEAD.size + len(data)
        if self._pending_bytes >= self._limit:
            try:
                if self._pending_bytes >= self.chunk_bytes:
                    self._flush_chunk()
                else:  # past rosbags' own limit (chunk_bytes > 1 MiB): closed as rosbags closes it
                    self._hand_over()
                    self.writer.storage.close_chunk()
                    self._pending_bytes = 0
            except OSError as exc:
                self._io_failed(exc)

    def tick(self) -> None:
        """Close the open chunk if it is older than ``chunk_period_s`` (call it from a timer)."""
        if (self._chunk_opened is not None and not self.closed and not self.failed
                and time.monotonic() - self._chunk_opened >= self.chunk_period_s):
            try:
                self._flush_chunk()
            except OSError as exc:
                self._io_failed(exc)

    def _io_failed(self, exc: OSError) -> None:
        """A write the OS refused (ENOSPC, EFBIG past RLIMIT_FSIZE, EIO): the file keeps the chunks
        closed before it; no summary and no metadata.yaml are written (``hhbus bag recover``)."""
        mcap = self.writer.storage.path
        try:
            size = mcap.stat().st_size
        except OSError:
            size = -1
        name = errno.errorcode.get(exc.errno or 0, "")
        self.failed = (f"{mcap}: writing the bag failed at byte {size}: {exc.strerror or exc}"
                       f"{f' ({name})' if name else ''}; the {self.chunks_written} chunks closed before it "
                       f"read back with `hhbus bag recover {self.path}`")
        try:
            self.writer.storage.bio.close()
        except OSError:
            pass  # its buffer could not be flushed either: that is the open chunk, lost
        raise BagError(self.failed) from None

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
        closed = bool(storage.chunk.msgs)
        if closed:  # only chunks holding messages (the first also holds the schemas)
            storage.close_chunk()
        storage.bio.flush()
        self.chunks_written += closed  # counted once it is in the file (a full disk fails the flush)
        self._pending_bytes = storage.chunk.bio.tell()
        self._chunk_opened = None

    def counts(self) -> dict[str, int]:
        """Messages written per topic (the open chunk's included)."""
        pending: dict[int, int] = {}
        for cid, _stamp, _data in self._pending:
            pending[cid] = pending.get(cid, 0) + 1
        return {topic: self._written[cid] + pending.get(cid, 0) for topic, cid in self._channel.items()}

    def close(self) -> None:
        """Write the summary and metadata.yaml (rosbags' close); after a failed write only the file
        is closed. A close the OS refuses raises BagError with no metadata.yaml left behind."""
        if not self.closed:
            self.closed = True
            if self.failed:
                return
            self._hand_over()
            try:
                self.writer.close()
            except OSError as exc:
                (self.path / "metadata.yaml").unlink(missing_ok=True)  # never a half-written one
                self._io_failed(exc)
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


@contextmanager
def reading(path):
    """The rosbag2 directory of ``path``, checked (hhbus_bringup.bag_check.precheck: metadata.yaml,
    the files' ends, the summary CRC) before it is read; an error of the readers inside the block
    (rosbags, mcap, numpy on a damaged file) becomes a BagError naming the directory."""
    directory = bag_dir(path)
    precheck(directory)
    try:
        yield directory
    except HhbusError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged file the CRCs did not catch (a bag without them)
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise BagError(f"{directory}: unreadable bag ({type(exc).__name__}: {first}); "
                       f"`hhbus bag info {directory}` checks it") from None


def read_raw(path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, timestamp_ns, cdr bytes) of every message, in timestamp order."""
    with reading(path) as directory, Reader(directory) as reader:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, ts, data in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, ts, bytes(data)


def read_messages(path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
    """(topic, timestamp_ns, decoded message) of every message, in timestamp order, decoded by
    the definitions the bag carries (ours for a bag without them): a bag recorded before a field
    was added (HstCommand.emotor_enabled) decodes without it, and `msg_to_sample` gives the
    field its default."""
    with reading(path) as directory, AnyReader([directory], default_typestore=typestore()) as reader:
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
        return column.astype(np.float64, copy=False)
    if kind in "iu" and not (column.dtype == np.uint64 and column.size and column.max() >= 2**63):
        return column.astype(np.int64, copy=False)
    return column.astype(column.dtype.newbyteorder("="), copy=False)


def _decode_columns(store, msgtype: str, blobs: list) -> dict[str, np.ndarray]:
    """{field: array} of the primitive top-level fields of ``blobs`` (CDR bytes of ``msgtype``).
    One numpy call when every message has the graph's fixed layout (the recorder's bags: one
    frombuffer over the joined bytes), else message by message through rosbags."""
    layout = _fixed_layout(store, msgtype)
    if layout is not None and all(len(b) == layout.itemsize for b in blobs):
        rows = np.frombuffer(b"".join(blobs), dtype=layout)
        if np.all(rows["__encapsulation"] == 1) and np.all(rows["__frame_id_length"] == 1):
            return {name: _as_decoded(rows[name]) for name in layout.names if not name.startswith("__")}
    names = [name for name, _t in _primitive_fields(store, msgtype)[0]]
    messages = [store.deserialize_cdr(bytes(b), msgtype) for b in blobs]
    return {name: np.array([getattr(m, name) for m in messages]) for name in names}


_BATCH_BYTES = 8 * 2**20  # chunk records decoded together by read_columns


def _chunk_records(f, chunk, name) -> bytes:
    """The uncompressed records of the chunk at ``chunk`` (a ChunkIndex) of the open MCAP file ``f``,
    their CRC checked when the file has one; a damaged chunk is a BagError naming file and offset."""
    f.seek(chunk.chunk_start_offset)
    record = f.read(chunk.chunk_length)
    where = f"{name}: chunk at byte {chunk.chunk_start_offset}"
    if len(record) != chunk.chunk_length or record[0] != 0x06:
        raise BagError(f"{where}: not a chunk record (the file is damaged; `hhbus bag info` checks it)")
    _start, _end, size, crc = _CHUNK_HEAD.unpack_from(record, 9)
    comp_len = struct.unpack_from("<I", record, 37)[0]
    comp = record[41:41 + comp_len].decode("ascii", "replace")
    at = 41 + comp_len + 8
    payload = record[at:]
    try:
        if comp == "zstd":
            data = zstandard.decompress(payload, size)
        elif comp == "lz4":
            data = lz4.frame.decompress(payload)
        elif comp == "":
            data = payload
        else:
            raise BagError(f"{where}: unknown compression {comp!r}")
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - the decompressor's own error on damaged bytes
        raise BagError(f"{where}: {comp} data does not decompress ({exc})") from None
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise BagError(f"{where}: CRC mismatch (the chunk is damaged; `hhbus bag info` checks the file)")
    return data


def _indexed_columns(mcap_path: Path, topics: set[str], store) -> dict[str, dict[str, np.ndarray] | None] | None:
    """{topic: {field: array}} of an MCAP file with a summary (the recorder's bags, chunks compressed
    or not), read chunk by chunk through the file's own indexes (summary, chunk and message indexes)
    and decoded with numpy, in (log time, file position) order. One chunk's records are in memory at a
    time besides the columns. A topic with no message is absent; one whose messages are not all of
    the graph's fixed layout (hhbus_node_shell.cdr) is None, and the whole answer None for a file
    without a summary: read those through rosbags."""
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
        if summary is None:
            return None
        channels = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
        layouts = {}
        for cid, ch in channels.items():
            schema = summary.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else None
            layouts[cid] = (msgtype, _fixed_layout(store, msgtype) if msgtype in store.fielddefs else None)
        types_of: dict[str, set] = {}
        for cid, ch in channels.items():
            types_of.setdefault(ch.topic, set()).add(layouts[cid][0])
        counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}
        capacity: dict[str, int] = {}
        for cid, ch in channels.items():
            capacity[ch.topic] = capacity.get(ch.topic, 0) + int(counts.get(cid, 0))
        sinks: dict[str, _ColumnSink] = {}  # topic: its columns, filled batch by batch
        bad: set[str] = {t for t, kinds in types_of.items() if len(kinds) > 1}
        batch: list[bytes] = []  # the records of consecutive chunks, decoded together (~_BATCH_BYTES)
        index: dict[int, list] = {}  # channel: [(log times, offsets in the batch, positions in the file)]
        held = 0

        def decode_batch():
            data = np.frombuffer(b"".join(batch), dtype=np.uint8)
            for cid, found in index.items():
                topic = channels[cid].topic
                msgtype, layout = layouts[cid]
                if layout is None or topic in bad:
                    bad.add(topic)
                    continue
                stamps = np.concatenate([x[0] for x in found])
                offsets = np.concatenate([x[1] for x in found])
                if offsets.size and offsets.max() + _MESSAGE_HEAD.size + layout.itemsize > data.size:
                    raise BagError(f"{mcap_path}: a chunk's message index points past the chunk (the file is "
                                   "damaged; `hhbus bag info` checks it)")
                head = sliding_window_view(data, _MESSAGE_HEAD.size)[offsets].reshape(-1).view(_MESSAGE_RECORD)
                if np.any(head["op"] != 0x05) or np.any(head["channel"] != cid) or np.any(head["log_time"] != stamps):
                    raise BagError(f"{mcap_path}: a chunk's message index does not match its records (the file "
                                   "is damaged; `hhbus bag info` checks it)")
                if np.any(head["length"] != _MESSAGE_HEAD_FIXED + layout.itemsize):
                    bad.add(topic)
                    continue
                rows = sliding_window_view(data, layout.itemsize)[offsets + _MESSAGE_HEAD.size]
                rows = np.ascontiguousarray(rows).reshape(-1).view(layout)
                if np.any(rows["__encapsulation"] != 1) or np.any(rows["__frame_id_length"] != 1):
                    bad.add(topic)
                    continue
                if topic not in sinks:
                    sinks[topic] = _ColumnSink(layout, capacity.get(topic, 0))
                sinks[topic].add(stamps, np.concatenate([x[2] for x in found]), rows)
            batch.clear()
            index.clear()

        for number, chunk in enumerate(summary.chunk_indexes):
            wanted = {cid: at for cid, at in chunk.message_index_offsets.items()
                      if cid in channels and channels[cid].topic not in bad}
            if not wanted:
                continue
            records = _chunk_records(f, chunk, mcap_path)
            index_start = chunk.chunk_start_offset + chunk.chunk_length
            f.seek(index_start)
            indexes = f.read(chunk.message_index_length)
            for cid, at in wanted.items():
                at -= index_start  # MessageIndex: opcode, length, channel id, pairs' length, (log time, offset) pairs
                count = struct.unpack_from("<I", indexes, at + 11)[0] // 16
                pairs = np.frombuffer(indexes, dtype="<u8", count=2 * count, offset=at + 15).reshape(-1, 2)
                offsets = pairs[:, 1].astype(np.int64)
                index.setdefault(cid, []).append((pairs[:, 0], held + offsets, (number << 32) + offsets))
            batch.append(records)
            held += len(records)
            if held >= _BATCH_BYTES:
                decode_batch()
                held = 0
        if batch:
            decode_batch()
    out: dict[str, dict[str, np.ndarray] | None] = {t: None for t in bad}
    for topic in list(sinks):
        sink = sinks.pop(topic)
        if topic not in bad:
            out[topic] = sink.finish()
    return out


def _decoded_dtype(dtype: np.dtype) -> np.dtype:
    """The dtype :func:`_as_decoded` gives a column of ``dtype`` (uint64 kept until its values are seen)."""
    if dtype.kind == "f":
        return np.dtype(np.float64)
    if dtype.kind == "u" and dtype.itemsize == 8:
        return np.dtype(np.uint64)
    if dtype.kind in "iu":
        return np.dtype(np.int64)
    return dtype.newbyteorder("=")


class _ColumnSink:
    """The columns of one topic, allocated once at the message count the summary gives (grown if the
    count was short) and filled batch by batch: memory is the columns, not the columns twice."""

    def __init__(self, layout: np.dtype, capacity: int):
        self.names = [n for n in layout.names if not n.startswith("__")]
        self.capacity = max(int(capacity), 1)
        self.cols = {n: np.empty(self.capacity, dtype=_decoded_dtype(layout.fields[n][0])) for n in self.names}
        self.stamps = np.empty(self.capacity, dtype=np.uint64)
        self.positions = np.empty(self.capacity, dtype=np.int64)
        self.n = 0

    def _grow(self, need: int) -> None:
        self.capacity = max(need, 2 * self.capacity)
        for name in ("stamps", "positions"):
            setattr(self, name, np.resize(getattr(self, name), self.capacity))
        self.cols = {n: np.resize(c, self.capacity) for n, c in self.cols.items()}

    def add(self, stamps: np.ndarray, positions: np.ndarray, rows: np.ndarray) -> None:
        end = self.n + len(stamps)
        if end > self.capacity:
            self._grow(end)
        self.stamps[self.n:end] = stamps
        self.positions[self.n:end] = positions
        for n in self.names:
            self.cols[n][self.n:end] = rows[n]
        self.n = end

    def finish(self) -> dict[str, np.ndarray]:
        """The columns in (log time, file position) order (reordered field by field only when the
        bag is not in that order already, as the recorder's bags are)."""
        n = self.n
        stamps, positions = self.stamps[:n], self.positions[:n]
        in_order = bool(np.all((stamps[1:] > stamps[:-1]) | ((stamps[1:] == stamps[:-1])
                                                               & (positions[1:] > positions[:-1]))))
        order = None if in_order else np.lexsort((positions, stamps))
        self.stamps = self.positions = None
        out = {}
        for name in self.names:
            column = self.cols.pop(name)[:n]
            out[name] = _as_decoded(column if order is None else column[order])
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
    with reading(path) as directory, AnyReader([directory], default_typestore=typestore()) as reader:
        store = reader.typestore
        files = sorted(directory.glob("*.mcap"))
        indexed = _indexed_columns(files[0], wanted, store) if len(files) == 1 else None
        out = {}
        if indexed is not None:
            out = {topic: cols for topic, cols in indexed.items() if cols is not None}
            wanted = {t for t, cols in indexed.items() if cols is None}  # the rest through rosbags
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
    with reading(path) as directory, Reader(directory) as reader:
        out: dict[str, int] = {}
        for c in reader.connections:
            out[c.topic] = out.get(c.topic, 0) + c.msgcount
        return out


def read_mcap_prefix(mcap_path: str | os.PathLike):
    """Schemas, channels and messages of every complete record of a (possibly truncated) MCAP file.

    Returns (schemas {id: Schema}, channels {id: Channel}, messages [Message], complete: bool);
    ``complete`` is False when the file ends inside a record (the open chunk of a killed recorder).
    """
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
    """Rewrite the MCAP of an unfinished bag directory (recorder killed, disk full) or of a damaged
    one (cut short, a chunk whose CRC does not match, metadata.yaml lost or not YAML) into a complete
    rosbag2 directory, with CRCs and the default compression.

    Every message of every intact chunk is kept, in file order, one chunk at a time in memory
    (hhbus_bringup.bag_check.salvage: a damaged stretch is skipped up to the next valid chunk). The new bag is written beside the old one and replaces it in two
    renames; a damaged file that had metadata.yaml (a complete bag once) is kept in the directory as
    ``<name>.mcap.damaged``. Returns {"messages": n, "topics": {...}, "kept": name or None}."""
    p = Path(path)
    mcaps = sorted(p.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{p}: no .mcap file to recover")
    if len(mcaps) > 1:
        raise BagError(f"{p}: {len(mcaps)} .mcap files; recover one bag file at a time")
    source = mcaps[0]
    damaged = (p / "metadata.yaml").is_file()  # a bag that was complete once: keep its file

    tmp = p.with_name(p.name + ".recovering")
    if tmp.exists():
        shutil.rmtree(tmp)
    schemas, channels, counts = {}, {}, {}
    writer = None
    topics_of: dict[int, str] = {}

    def open_writer():
        """The recovered bag, with the channels named before its first message (the summary's, when
        it parses, and the recorder's first chunk name them all)."""
        types, definitions = {}, {}
        for cid, (topic, sid) in sorted(channels.items()):
            schema = schemas.get(sid)
            msgtype = schema[0] if schema else TOPIC_TYPES.get(topic)
            if msgtype is None or topic in types:
                continue  # no type known, or a second channel of the topic: not recovered
            types[topic] = msgtype
            if schema is not None:
                definitions[topic] = schema[2].decode(errors="replace")
            topics_of[cid] = topic
        return BagWriter(tmp, types, custom_data={"hhbus.recovered_from": source.name}, definitions=definitions)

    stats: dict = {}
    try:
        for record in salvage(source, stats):
            if record[0] == "schema":
                schemas.setdefault(record[1], record[2])
            elif record[0] == "channel":
                channels.setdefault(record[1], record[2])  # one named after the first message is not recovered
            else:
                if writer is None:
                    writer = open_writer()
                topic = topics_of.get(record[1])
                if topic is not None:
                    writer.write(topic, record[2], record[3])
                    counts[topic] = counts.get(topic, 0) + 1
        if writer is None:
            if not channels:
                raise BagError(f"{source}: nothing to recover (no intact chunk and no readable summary: "
                               "not even the channels)")
            writer = open_writer()
        writer.close()
    except BaseException as exc:
        if writer is not None and not writer.closed:
            writer.closed = True
        shutil.rmtree(tmp, ignore_errors=True)
        if writer is not None and writer.failed:
            raise BagError(f"{p}: recovery failed, the bag is left as it was: {writer.failed}") from None
        if isinstance(exc, (HhbusError, KeyboardInterrupt)):
            raise
        if isinstance(exc, OSError):
            raise BagError(f"{tmp}: recovery failed writing the new bag: {exc.strerror or exc}; "
                           f"{p} is left as it was") from None
        raise
    produced = tmp / f"{tmp.name}.mcap"
    target = tmp / f"{p.name}.mcap"
    produced.rename(target)
    meta = tmp / "metadata.yaml"
    meta.write_text(meta.read_text().replace(produced.name, target.name))
    kept = None
    if damaged:
        kept = f"{source.name}.damaged"
        source.rename(tmp / kept)
    broken = p.with_name(p.name + ".unfinished")
    if broken.exists():
        shutil.rmtree(broken)
    p.rename(broken)
    tmp.rename(p)
    shutil.rmtree(broken)
    return {"messages": sum(counts.values()), "topics": counts, "kept": kept,
            "chunks_kept": stats["chunks_kept"], "chunks_lost": stats["chunks_lost"],
            "bytes_skipped": stats["bytes_skipped"]}
