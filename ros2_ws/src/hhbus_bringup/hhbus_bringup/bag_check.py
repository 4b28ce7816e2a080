"""Checks of a rosbag2 (MCAP) directory before and while it is read (issue 30). No rclpy here.

- :func:`precheck`: what every reader calls first, cheap (metadata.yaml and a few KiB per file):
  metadata.yaml is YAML and a rosbag2 mapping; each .mcap is not empty, starts and ends with the
  MCAP magic (a file cut short has no end magic: ``hhbus bag recover`` it), its Footer points inside
  the file and its summary matches the summary CRC.
- :func:`verify_mcap`: what ``hhbus bag info`` runs: one pass over the whole file, record by record,
  with every chunk's CRC (its uncompressed records), the data section's CRC (DataEnd) and the
  summary's (Footer) checked where the file has them (0: none written), and with ``decode`` every
  message deserialised by its schema. Memory: one chunk at a time.

Every problem is a :class:`hhbus_bringup.bag_errors.BagError` (also ``hhbus_bringup.bag.BagError``) naming the file, what is wrong and where
(byte offset, chunk, topic and log time).
"""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import lz4.frame
import yaml
import zstandard

from hhbus_common.files import yaml_error_text
from hhbus_bringup.bag_errors import BagError

MAGIC = b"\x89MCAP0\r\n"
_FOOTER = struct.Struct("<BQQQI")  # opcode 0x02, length 20, summary start, summary offset start, summary CRC
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
#: a record longer than this is damage (the recorder's chunks are 64 KiB, rosbags' at most ~1 MiB)
_MAX_RECORD = 1 << 31


def _error(message: str):
    return BagError(message)


def check_metadata(directory: Path) -> dict:
    """metadata.yaml of ``directory`` parsed, or a BagError naming its line and column."""

    path = directory / "metadata.yaml"
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise _error(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise _error(f"{path}: unreadable ({exc.strerror})") from None
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise _error(f"{path}: not YAML: {yaml_error_text(exc)}") from None
    info = meta.get("rosbag2_bagfile_information") if isinstance(meta, dict) else None
    if not isinstance(info, dict):
        raise _error(f"{path}: not rosbag2 metadata (no rosbag2_bagfile_information mapping)")
    files = info.get("relative_file_paths")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise _error(f"{path}: rosbag2_bagfile_information.relative_file_paths: not a list of file names")
    for name in files:
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise _error(f"{path}: rosbag2_bagfile_information.relative_file_paths: {name!r} is outside the bag")
    return info


def precheck(directory: str | os.PathLike) -> None:
    """The cheap checks every reader runs first (module docstring); BagError on the first problem."""
    directory = Path(directory)
    info = check_metadata(directory)
    names = info["relative_file_paths"]
    if not names:
        raise _error(f"{directory / 'metadata.yaml'}: names no storage file")
    for name in names:
        path = directory / name
        if not path.is_file():
            raise _error(f"{path}: missing (named in {directory / 'metadata.yaml'})")
        if path.suffix == ".mcap":
            check_mcap_ends(path)


def check_mcap_ends(path: Path) -> None:
    """The magic at both ends, the Footer and the summary CRC of the MCAP file ``path``."""
    size = path.stat().st_size
    recover = f"(run `hhbus bag recover {path.parent}` for the messages up to the last intact chunk)"
    if size == 0:
        raise _error(f"{path}: empty file (0 bytes)")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise _error(f"{path}: not an MCAP file (byte 0: no MCAP magic)")
        if size < 2 * len(MAGIC) + _FOOTER.size:
            raise _error(f"{path}: cut short at byte {size} (no Footer) {recover}")
        f.seek(size - len(MAGIC) - _FOOTER.size)
        tail = f.read(_FOOTER.size + len(MAGIC))
        if tail[-len(MAGIC):] != MAGIC:
            raise _error(f"{path}: cut short or damaged at its end (byte {size - len(MAGIC)}: no MCAP end magic) "
                         f"{recover}")
        op, length, summary_start, summary_offset_start, summary_crc = _FOOTER.unpack(tail[:_FOOTER.size])
        footer_at = size - len(MAGIC) - _FOOTER.size
        if op != 0x02 or length != 20 or summary_start > footer_at or summary_offset_start > footer_at \
                or (summary_offset_start and summary_offset_start < summary_start):
            raise _error(f"{path}: damaged Footer (byte {footer_at}) {recover}")
        if summary_start and summary_crc:
            f.seek(summary_start)
            summary = f.read(size - len(MAGIC) - 4 - summary_start)
            if zlib.crc32(summary) != summary_crc:
                raise _error(f"{path}: summary CRC mismatch (bytes {summary_start}-{size - len(MAGIC) - 4}: "
                             f"the index is damaged) {recover}")


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstandard.decompress(data, size)
    if compression == "lz4":
        return lz4.frame.decompress(data)
    raise ValueError(f"unknown compression {compression!r}")


def verify_mcap(path: str | os.PathLike, decode: bool = False, store=None) -> dict:
    """One pass over the MCAP file ``path`` (module docstring). Returns {"chunks", "chunk_crcs"
    (how many chunks carry a CRC), "data_crc" ("ok" or "absent"), "summary_crc", "messages", "decoded"};
    raises BagError on the first problem, naming the byte offset (and topic and log time)."""
    path = Path(path)
    check_mcap_ends(path)
    size = path.stat().st_size
    facts = {"chunks": 0, "chunk_crcs": 0, "data_crc": "absent", "messages": 0, "decoded": 0}
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    with open(path, "rb") as f:
        f.seek(0)
        crc = zlib.crc32(f.read(len(MAGIC)))
        at = len(MAGIC)
        while True:
            head = f.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                raise _error(f"{path}: cut short at byte {at} (no DataEnd record)")
            op, length = _RECORD_HEAD.unpack(head)
            if length > _MAX_RECORD or at + _RECORD_HEAD.size + length > size:
                raise _error(f"{path}: damaged record at byte {at} (opcode 0x{op:02x}, length {length} "
                             f"past the end of the file)")
            body = f.read(length)
            if op == 0x0F:  # DataEnd
                (expected,) = struct.unpack_from("<I", body, 0) if length >= 4 else (0,)
                if expected:
                    if expected != crc:
                        raise _error(f"{path}: data section CRC mismatch (bytes 0-{at}: some record before "
                                     "DataEnd is damaged)")
                    facts["data_crc"] = "ok"
                break
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            try:
                if op == 0x06:
                    _chunk(path, at, body, facts, schemas, channels, decode, store)
                else:
                    _record(op, body, schemas, channels)
            except Exception as exc:  # noqa: BLE001 - a damaged record: name where
                if isinstance(exc, BagError):
                    raise
                raise _error(f"{path}: damaged record at byte {at} (opcode 0x{op:02x}): "
                             f"{type(exc).__name__}: {exc}") from None
            at += _RECORD_HEAD.size + length
    return facts


def _record(op: int, body: bytes, schemas: dict, channels: dict) -> None:
    """Schema (0x03) and Channel (0x04) records: kept for decoding."""
    if op == 0x03:
        (sid,) = struct.unpack_from("<H", body, 0)
        (n,) = struct.unpack_from("<I", body, 2)
        schemas[sid] = body[6:6 + n].decode()
    elif op == 0x04:
        cid, sid = struct.unpack_from("<HH", body, 0)
        (n,) = struct.unpack_from("<I", body, 4)
        channels[cid] = (body[8:8 + n].decode(), sid)


def _chunk(path, at, body, facts, schemas, channels, decode, store) -> None:
    _start, _end, size, chunk_crc = _CHUNK_HEAD.unpack_from(body, 0)
    (n,) = struct.unpack_from("<I", body, 28)
    compression = body[32:32 + n].decode()
    (compressed_size,) = struct.unpack_from("<Q", body, 32 + n)
    data = body[40 + n:40 + n + compressed_size]
    where = f"{path}: chunk at byte {at}"
    if len(data) != compressed_size:
        raise _error(f"{where}: its records run past the chunk")
    try:
        records = _decompress(compression, data, size)
    except Exception as exc:  # noqa: BLE001 - damaged compressed bytes
        raise _error(f"{where}: {compression or 'its'} data does not decompress ({exc})") from None
    if len(records) != size:
        raise _error(f"{where}: {len(records)} bytes of records, the chunk says {size}")
    if chunk_crc:
        if zlib.crc32(records) != chunk_crc:
            raise _error(f"{where}: CRC mismatch (the chunk is damaged)")
        facts["chunk_crcs"] += 1
    facts["chunks"] += 1
    pos = 0
    while pos < size:
        if pos + 9 > size:
            raise _error(f"{where}: a record cut short at byte {pos} of its records")
        op, length = _RECORD_HEAD.unpack_from(records, pos)
        record = records[pos + 9:pos + 9 + length]
        if len(record) != length:
            raise _error(f"{where}: a record (opcode 0x{op:02x}) runs past the chunk at byte {pos} of its records")
        if op == 0x05:
            facts["messages"] += 1
            if decode:
                cid, _seq, log_time = struct.unpack_from("<HIQ", record, 0)
                topic, sid = channels.get(cid, (None, None))
                if topic is None:
                    raise _error(f"{where}: a message on channel {cid}, which no Channel record names")
                msgtype = schemas.get(sid)
                try:
                    store.deserialize_cdr(record[22:], msgtype)
                except Exception as exc:  # noqa: BLE001 - the deserialiser's own error
                    raise _error(f"{where}: message on {topic} at log time {log_time} ns does not decode as "
                                 f"{msgtype} ({type(exc).__name__}: {exc})") from None
                facts["decoded"] += 1
        else:
            _record(op, record, schemas, channels)
        pos += 9 + length


# ----------------------------------------------------------------------------------- salvage
#: top-level record opcodes of an MCAP data section and the longest such record (not a chunk) we trust
_DATA_OPS = {0x01, 0x03, 0x04, 0x05, 0x07, 0x09, 0x0C}
_MAX_SMALL_RECORD = 2**20


def _parse_schema(body: bytes):
    (sid, n) = struct.unpack_from("<HI", body, 0)
    name = body[6:6 + n].decode()
    at = 6 + n
    (n,) = struct.unpack_from("<I", body, at)
    encoding = body[at + 4:at + 4 + n].decode()
    at += 4 + n
    (n,) = struct.unpack_from("<I", body, at)
    data = body[at + 4:at + 4 + n]
    if len(data) != n:
        raise ValueError("schema data cut short")
    return sid, (name, encoding, bytes(data))


def _parse_channel(body: bytes):
    cid, sid, n = struct.unpack_from("<HHI", body, 0)
    topic = body[8:8 + n].decode()
    if len(topic) != n:
        raise ValueError("topic cut short")
    return cid, (topic, sid)


def _summary_definitions(f, size: int) -> tuple[dict, dict, list[int]]:
    """Schemas, channels and chunk offsets the summary holds, if its end and records parse (each
    record parsed alone: a damaged one is skipped)."""
    schemas, channels, chunks = {}, {}, []
    try:
        f.seek(size - len(MAGIC) - _FOOTER.size)
        op, length, start, _offsets, _crc = _FOOTER.unpack(f.read(_FOOTER.size))
        footer_at = size - len(MAGIC) - _FOOTER.size
        if op != 0x02 or length != 20 or not 0 < start < footer_at:
            return schemas, channels, chunks
        f.seek(start)
        summary = f.read(footer_at - start)
    except (OSError, struct.error, ValueError):
        return schemas, channels, chunks
    at = 0
    while at + 9 <= len(summary):
        op, length = _RECORD_HEAD.unpack_from(summary, at)
        body = summary[at + 9:at + 9 + length]
        try:
            if op == 0x03:
                sid, schema = _parse_schema(body)
                schemas[sid] = schema
            elif op == 0x04:
                cid, channel = _parse_channel(body)
                channels[cid] = channel
            elif op == 0x08:
                chunks.append(struct.unpack_from("<Q", body, 16)[0])
        except (struct.error, UnicodeDecodeError, ValueError):
            pass
        at += 9 + length
    return schemas, channels, sorted(chunks)


def _chunk_at(f, at: int, size: int):
    """The records of a valid chunk starting at byte ``at`` (CRC matching, or with no CRC
    decompressing to its stated size and parsing record by record), with the chunk record's length;
    None if there is none there."""
    f.seek(at)
    head = f.read(9 + 40)
    if len(head) < 9 + 40 or head[0] != 0x06:
        return None
    (length,) = struct.unpack_from("<Q", head, 1)
    _s, _e, usize, crc = _CHUNK_HEAD.unpack_from(head, 9)
    (n,) = struct.unpack_from("<I", head, 9 + 28)
    if length > _MAX_RECORD or at + 9 + length > size or usize > _MAX_RECORD or n > 16:
        return None
    f.seek(at + 9)
    body = f.read(length)
    try:
        compression = body[32:32 + n].decode("ascii")
        (csize,) = struct.unpack_from("<Q", body, 32 + n)
        if 40 + n + csize != length:
            return None
        records = _decompress(compression, body[40 + n:], usize)
    except Exception:  # noqa: BLE001 - not a chunk, or a damaged one
        return None
    if len(records) != usize or (crc and zlib.crc32(records) != crc):
        return None
    return records, length


def _inner_records(records: bytes):
    pos = 0
    out = []
    while pos + 9 <= len(records):
        op, length = _RECORD_HEAD.unpack_from(records, pos)
        body = records[pos + 9:pos + 9 + length]
        if len(body) != length:
            raise ValueError("a record runs past its chunk")
        out.append((op, body))
        pos += 9 + length
    if pos != len(records):
        raise ValueError("the chunk ends inside a record")
    return out


def salvage(path: str | os.PathLike, stats: dict | None = None):
    """The schemas, channels and messages of every intact chunk of the MCAP file ``path``, in file
    order, however it is damaged: a file cut short, flipped or zeroed bytes anywhere, no summary.
    The file is walked record by record; a chunk counts when its CRC matches (a bag without CRCs:
    when it decompresses and parses); after a damaged record the walk goes on at the next chunk the
    summary lists, or at the next byte where a valid chunk starts. Schemas and channels come from
    the chunks and from the summary (when it parses). Yields ("schema", id, (name, encoding, data)),
    ("channel", id, (topic, schema id)) and ("message", channel id, log time, data); ``stats`` gets
    chunks_kept, chunks_lost (damaged stretches skipped) and bytes_skipped."""
    path = Path(path)
    stats = {} if stats is None else stats
    stats.update(chunks_kept=0, chunks_lost=0, bytes_skipped=0)
    size = path.stat().st_size
    with open(path, "rb") as f:
        schemas, channels, listed = _summary_definitions(f, size)
        for sid, schema in schemas.items():
            yield ("schema", sid, schema)
        for cid, channel in channels.items():
            yield ("channel", cid, channel)
        pos = len(MAGIC)
        while pos + 9 <= size:
            f.seek(pos)
            op, length = _RECORD_HEAD.unpack(f.read(9))
            if op == 0x0F and length == 4:  # DataEnd: the data section is over
                break
            found = _chunk_at(f, pos, size) if op == 0x06 else None
            if found is not None:
                records, length = found
                try:
                    inner = _inner_records(records)
                except ValueError:
                    inner = None
                if inner is not None:
                    stats["chunks_kept"] += 1
                    for iop, body in inner:
                        try:
                            if iop == 0x03:
                                yield ("schema",) + _parse_schema(body)
                            elif iop == 0x04:
                                yield ("channel",) + _parse_channel(body)
                            elif iop == 0x05:
                                cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
                                yield ("message", cid, log_time, body[22:])
                        except (struct.error, UnicodeDecodeError, ValueError):
                            pass
                    pos += 9 + length
                    continue
            elif op in _DATA_OPS and pos + 9 + length < size and length <= _MAX_SMALL_RECORD:
                consistent = op != 0x07 or (length >= 6 and struct.unpack(
                    "<I", (f.seek(pos + 11), f.read(4))[1])[0] == length - 6)
                f.seek(pos + 9 + length)
                if consistent and f.read(1)[0] in _DATA_OPS | {0x06, 0x0F}:  # a record follows it
                    pos += 9 + length  # a message index, header, metadata: skipped
                    continue
            # damage at pos: on at the next chunk the summary lists, else the next valid chunk start
            stats["chunks_lost"] += 1
            nxt = next((c for c in listed if c > pos and _chunk_at(f, c, size) is not None), None)
            if nxt is None:
                nxt = _scan_for_chunk(f, pos + 1, size)
            stats["bytes_skipped"] += (nxt if nxt is not None else size) - pos
            if nxt is None:
                break
            pos = nxt


def _scan_for_chunk(f, start: int, size: int, block: int = 4 * 2**20) -> int | None:
    """The first byte at or after ``start`` where a valid chunk starts (a Chunk opcode whose record
    checks out), or None."""
    at = start
    while at < size:
        f.seek(at)
        data = f.read(block + 8)
        i = data.find(b"\x06")
        while 0 <= i < block:
            if _chunk_at(f, at + i, size) is not None:
                return at + i
            i = data.find(b"\x06", i + 1)
        at += block
    return None
