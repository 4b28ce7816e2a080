"""A run's bag read in bounded memory (issue 30, "the report's memory grows with the run").

:func:`read_columns` (hhbus_bringup.bag) gives every field of a run as one array: memory in
proportion to the run (969 MB for the 8,072 s VECTO cycle). Here the same columns come as batches
of rows: a :class:`TopicCursor` per topic walks the MCAP file's chunks through its own indexes
(summary, chunk and message indexes; the recorder's bags) and decodes each batch with numpy in the
graph's fixed layout, or, for any other bag, takes the messages from rosbags' reader in timestamp
order; :func:`aligned_batches` joins the state of step k with the reference of step k and the
commands of step k - 1 (as hhbus_bringup.report.aligned does), batch by batch.

A batch holds at most a few chunks' worth of rows beyond ``rows``; the cursors share a small cache
of decompressed chunks (they walk the file side by side). The streamed order is the in-memory
order when every topic's steps rise strictly in the file's (log time, position) order, which is what
a run's bag is; a bag that is not so (a replay recorded over a run, steps twice) raises
:class:`NotStreamable`, and the caller reads it whole (hhbus_bringup.report.load_bag_series).
"""
from __future__ import annotations

import struct
from collections import OrderedDict
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Iterator

import numpy as np

from hhbus_common.errors import HhbusError
from hhbus_common.signals import PlantStateSample
from hhbus_bringup.bag import (_MESSAGE_HEAD, _MESSAGE_HEAD_FIXED, _MESSAGE_RECORD, BagError, _as_decoded,
                               _chunk_records, _decode_columns, _fixed_layout, reading, typestore)

ROWS = 4096  # rows per batch (~2.5 MB of PlantState columns; the batch's decoding holds a few times that)
CACHE_CHUNKS = 160  # decompressed chunks the cursors share (64 KiB each in the recorder's bags: 10 MiB)
AUX_ROWS = 1024  # rows per batch of the topics looked up by step (they stay close behind the states)


class NotStreamable(HhbusError):
    """The bag's messages are not one per step in rising order: read it whole instead."""


class _ChunkCache:
    """The decompressed records of recently read chunks of one MCAP file (LRU, CACHE_CHUNKS)."""

    def __init__(self, f, name):
        self.f, self.name = f, name
        self.cache: OrderedDict[int, tuple[bytes, bytes]] = OrderedDict()

    def get(self, number: int, chunk) -> tuple[bytes, bytes]:
        """(records, message indexes) of chunk `number` (a ChunkIndex `chunk`)."""
        hit = self.cache.get(number)
        if hit is not None:
            self.cache.move_to_end(number)
            return hit
        records = _chunk_records(self.f, chunk, self.name)
        self.f.seek(chunk.chunk_start_offset + chunk.chunk_length)
        indexes = self.f.read(chunk.message_index_length)
        self.cache[number] = (records, indexes)
        if len(self.cache) > CACHE_CHUNKS:
            self.cache.popitem(last=False)
        return records, indexes


class TopicCursor:
    """Batches of the columns of one topic, in the file's (log time, position) order: an iterator of
    {field: array} (numpy dtypes as read_columns gives them) of at least `rows` rows each but the last."""

    def __init__(self, source: "BagSource", topic: str, rows: int = ROWS):
        self.source, self.topic, self.rows = source, topic, rows
        self._it = source._batches(topic, rows)
        self.last = None  # (stamp, position) of the last row handed out
        self.done = False

    def next(self) -> dict[str, np.ndarray] | None:
        if self.done:
            return None
        try:
            return next(self._it)
        except StopIteration:
            self.done = True
            return None


class BagSource:
    """An open rosbag2 directory to stream from (inside hhbus_bringup.bag.reading)."""

    def __init__(self, directory: Path, reader):
        self.directory, self.reader = directory, reader
        self.store = reader.typestore
        files = sorted(directory.glob("*.mcap"))
        self.mcap = files[0] if len(files) == 1 else None
        self.f = None
        self.summary = None
        if self.mcap is not None:
            from mcap.reader import make_reader
            self.f = open(self.mcap, "rb")
            self.summary = make_reader(self.f).get_summary()
            self.cache = _ChunkCache(self.f, self.mcap)
        self.counts: dict[str, int] = {}
        for c in reader.connections:
            self.counts[c.topic] = self.counts.get(c.topic, 0) + c.msgcount
        self.msgtypes = {c.topic: c.msgtype for c in reader.connections}

    def close(self):
        if self.f is not None:
            self.f.close()

    def cursor(self, topic: str, rows: int = ROWS) -> TopicCursor:
        return TopicCursor(self, topic, rows)

    # ------------------------------------------------------------------ the batches of one topic
    def _batches(self, topic: str, rows: int) -> Iterator[dict[str, np.ndarray]]:
        if topic not in self.msgtypes:
            return
        indexed = self._indexed_layout(topic)
        it = self._indexed(topic, rows, *indexed) if indexed is not None else self._through_rosbags(topic, rows)
        last = None
        for stamps, positions, cols in it:
            order = None
            if stamps.size > 1:
                ok = (stamps[1:] > stamps[:-1]) | ((stamps[1:] == stamps[:-1]) & (positions[1:] > positions[:-1]))
                if not bool(np.all(ok)):
                    order = np.lexsort((positions, stamps))
                    stamps, positions = stamps[order], positions[order]
            if last is not None and stamps.size and (int(stamps[0]), int(positions[0])) < last:
                raise NotStreamable(f"{self.directory}: {topic}'s chunks overlap in time")
            if stamps.size:
                last = (int(stamps[-1]), int(positions[-1]))
            yield {k: _as_decoded(v if order is None else v[order]) for k, v in cols.items()}

    def _indexed_layout(self, topic: str):
        """(channel ids, layout) when the topic can be read through the MCAP indexes in the fixed layout."""
        s = self.summary
        if s is None:
            return None
        cids = [cid for cid, ch in s.channels.items() if ch.topic == topic]
        kinds = {s.schemas[s.channels[c].schema_id].name if s.channels[c].schema_id in s.schemas else None for c in cids}
        if len(kinds) != 1:
            return None
        msgtype = kinds.pop()
        layout = _fixed_layout(self.store, msgtype) if msgtype in self.store.fielddefs else None
        return None if layout is None else (set(cids), layout)

    def _indexed(self, topic, rows, cids, layout):
        """The topic's rows, chunk after chunk, decoded with numpy a batch of chunks at a time."""
        names = [n for n in layout.names if not n.startswith("__")]
        batch: list[bytes] = []  # the records of the chunks of this batch
        found: list = []  # (channel, log times, offsets in the batch, positions in the file)
        held = count_held = 0
        for number, chunk in enumerate(self.summary.chunk_indexes):
            wanted = {cid: at for cid, at in chunk.message_index_offsets.items() if cid in cids}
            if not wanted:
                continue
            records, indexes = self.cache.get(number, chunk)
            index_start = chunk.chunk_start_offset + chunk.chunk_length
            for cid, at in wanted.items():
                at -= index_start
                count = struct.unpack_from("<I", indexes, at + 11)[0] // 16
                if not count:
                    continue
                pairs = np.frombuffer(indexes, dtype="<u8", count=2 * count, offset=at + 15).reshape(-1, 2)
                offsets = pairs[:, 1].astype(np.int64)
                found.append((cid, pairs[:, 0], held + offsets, (number << 32) + offsets))
                count_held += count
            batch.append(records)
            held += len(records)
            if count_held >= rows:
                yield self._decode(topic, layout, names, batch, found)
                batch, found, held, count_held = [], [], 0, 0
        if found:
            yield self._decode(topic, layout, names, batch, found)

    def _decode(self, topic, layout, names, batch, found):
        """(log times, positions, {field: column}) of the messages `found` in the records `batch`."""
        from numpy.lib.stride_tricks import sliding_window_view

        data = np.frombuffer(b"".join(batch), dtype=np.uint8)
        channel = np.concatenate([np.full(f[1].size, f[0], dtype=np.int64) for f in found])
        stamps = np.concatenate([f[1] for f in found])
        offsets = np.concatenate([f[2] for f in found])
        positions = np.concatenate([f[3] for f in found])
        if offsets.max() + _MESSAGE_HEAD.size + layout.itemsize > data.size:
            raise BagError(f"{self.mcap}: a chunk's message index points past the chunk (the file is "
                           "damaged; `hhbus bag info` checks it)")
        head = sliding_window_view(data, _MESSAGE_HEAD.size)[offsets].reshape(-1).view(_MESSAGE_RECORD)
        if np.any(head["op"] != 0x05) or np.any(head["channel"] != channel) or np.any(head["log_time"] != stamps):
            raise BagError(f"{self.mcap}: a chunk's message index does not match its records (the file "
                           "is damaged; `hhbus bag info` checks it)")
        if np.any(head["length"] != _MESSAGE_HEAD_FIXED + layout.itemsize):
            raise NotStreamable(f"{self.mcap}: {topic} is not in the graph's fixed layout")
        block = np.ascontiguousarray(sliding_window_view(data, layout.itemsize)[offsets + _MESSAGE_HEAD.size])
        block = block.reshape(-1).view(layout)
        if np.any(block["__encapsulation"] != 1) or np.any(block["__frame_id_length"] != 1):
            raise NotStreamable(f"{self.mcap}: {topic} is not in the graph's fixed layout")
        return stamps, positions, {n: block[n] for n in names}

    def _through_rosbags(self, topic, rows):
        conns = [c for c in self.reader.connections if c.topic == topic]
        if len({c.msgtype for c in conns}) > 1:
            raise BagError(f"{self.directory}: topic {topic} is recorded with several types")
        blobs, stamps, first = [], [], 0
        for conn, ts, data in self.reader.messages(connections=conns):
            blobs.append(bytes(data))
            stamps.append(ts)
            if len(blobs) >= rows:
                yield self._decoded(conns[0].msgtype, blobs, stamps, first)
                first += len(blobs)
                blobs, stamps = [], []
        if blobs:
            yield self._decoded(conns[0].msgtype, blobs, stamps, first)

    def _decoded(self, msgtype, blobs, stamps, first):
        """(stamps, positions: the order rosbags gave, columns) of one batch of messages."""
        cols = _decode_columns(self.store, msgtype, blobs)
        return np.asarray(stamps, dtype=np.uint64), np.arange(first, first + len(blobs), dtype=np.int64), cols


def _with_defaults(cols: dict, sample_type, where: str, n: int) -> dict:
    """The sample's fields of `cols` (a field the bag's definitions lack: its default, as load_bag_series)."""
    out = {}
    for f in fields(sample_type):
        if f.name in cols:
            out[f.name] = cols[f.name]
        elif f.default is not MISSING:
            out[f.name] = np.array([f.default] * n)
        else:
            raise BagError(f"{where} has no field {f.name}")
    return out


class _Aux:
    """The rows of one topic looked up by step, the cursor pulled only as far as the steps asked."""

    def __init__(self, cursor: TopicCursor | None, names):
        self.cursor, self.names = cursor, names
        self.steps = np.empty(0, dtype=np.int64)
        self.values = {n: np.empty(0) for n in names}
        self.last_step = None

    def _pull(self) -> bool:
        batch = None if self.cursor is None else self.cursor.next()
        if batch is None:
            return False
        steps = np.asarray(batch["step"], dtype=np.int64)
        if steps.size and ((steps.size > 1 and not bool(np.all(steps[1:] > steps[:-1])))
                           or (self.last_step is not None and steps[0] <= self.last_step)):
            raise NotStreamable(f"{self.cursor.topic}: the steps do not rise strictly")
        if steps.size:
            self.last_step = int(steps[-1])
        self.steps = np.concatenate([self.steps, steps])
        for n in self.names:
            self.values[n] = np.concatenate([self.values[n], np.asarray(batch[n]).astype(float)])
        return True

    def at(self, needed: np.ndarray) -> dict[str, np.ndarray]:
        """{name: values at the steps `needed` (rising)}, NaN where the topic has no such step."""
        if not needed.size:
            return {n: np.empty(0) for n in self.names}
        while (not self.steps.size or self.steps[-1] < needed[-1]) and self._pull():
            pass
        out = {}
        if self.steps.size:
            at = np.minimum(np.searchsorted(self.steps, needed), self.steps.size - 1)
            hit = self.steps[at] == needed
            for n in self.names:
                out[n] = np.where(hit, self.values[n][at], np.nan)
            keep = self.steps > needed[-1]
            self.steps = self.steps[keep]
            self.values = {n: v[keep] for n, v in self.values.items()}
        else:
            out = {n: np.full(needed.size, np.nan) for n in self.names}
        return out


#: what the report pairs with state k: (topic, key prefix, step offset, fields)
AUX = (("/hhbus/cycle/reference", "reference", 0, ("reference_speed",)),
       ("/hhbus/hst/command", "hst", -1, ("reference_emotor_speed", "motor_displacement_fraction")),
       ("/hhbus/driver/command", "driver", -1, ("accelerator_pedal", "brake_pedal")))


def aligned_batches(source: BagSource, rows: int = ROWS) -> Iterator[dict[str, np.ndarray]]:
    """Batches of the run's plant states by rising step, every PlantState field and, per AUX entry,
    `<key>.<field>` at step k + offset (NaN where missing), as floats (hhbus_bringup.report.aligned).
    Raises NotStreamable when a topic's steps do not rise strictly, BagError without states."""
    if "/hhbus/plant/state" not in source.msgtypes or not source.counts.get("/hhbus/plant/state"):
        raise BagError(f"{source.directory}: the bag holds no /hhbus/plant/state message")
    states = source.cursor("/hhbus/plant/state", rows)
    aux = [(key, offset, _Aux(source.cursor(topic, min(rows, AUX_ROWS)) if topic in source.msgtypes else None, names))
           for topic, key, offset, names in AUX]
    last = None
    while True:
        batch = states.next()
        if batch is None:
            return
        steps = np.asarray(batch["step"], dtype=np.int64)
        if not steps.size:
            continue
        if (steps.size > 1 and not bool(np.all(steps[1:] > steps[:-1]))) or (last is not None and steps[0] <= last):
            raise NotStreamable(f"{source.directory}: /hhbus/plant/state's steps do not rise strictly")
        last = int(steps[-1])
        out = _with_defaults(batch, PlantStateSample, f"{source.directory}: /hhbus/plant/state", steps.size)
        for key, offset, table in aux:
            for name, values in table.at(steps + offset).items():
                out[f"{key}.{name}"] = values
        yield out


class open_source:
    """``with open_source(path) as source``: the bag checked (hhbus_bringup.bag.reading) and open to stream."""

    def __init__(self, path):
        self.path = path

    def __enter__(self) -> BagSource:
        from rosbags.highlevel import AnyReader

        self._reading = reading(self.path)
        directory = self._reading.__enter__()
        try:
            self._reader = AnyReader([directory], default_typestore=typestore())
            self._reader.__enter__()
            self.source = BagSource(directory, self._reader)
        except BaseException as exc:
            self._reading.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self.source

    def __exit__(self, *exc):
        self.source.close()
        self._reader.__exit__(*exc)
        return self._reading.__exit__(*exc)
