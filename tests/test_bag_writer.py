"""BagWriter's data path (issue 15): the bag is byte for byte the one rosbags' Writer makes message by
message (the writer as it was, commit 25ce698, kept here as the oracle), with the same chunks, and the
mcap library and rosbags read it message for message."""
from __future__ import annotations

import os
import random
import time
import types
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import Reader, StoragePlugin, Writer

import hhbus_bringup.bag as bagmod
from hhbus_bringup.bag import TOPIC_TYPES, BagWriter, typestore


class OracleBagWriter:
    """BagWriter as it was: every message through rosbags' Writer.write, chunks closed at
    chunk_bytes or chunk_period_s."""

    def __init__(self, path, topics, chunk_bytes, chunk_period_s, custom_data=None):
        store = typestore()
        self.path = Path(path)
        self.chunk_bytes, self.chunk_period_s = int(chunk_bytes), float(chunk_period_s)
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self.writer.set_custom_data(key, str(value))
        self.writer.open()
        self.conns = {t: [self.writer.add_connection(t, m, typestore=store), 0] for t, m in topics.items()}
        self._chunk_opened = None
        self.chunks_written = 0
        self.closed = False

    def write(self, topic, timestamp_ns, data):
        conn = self.conns[topic]
        self.writer.write(conn[0], timestamp_ns, data)
        conn[1] += 1
        if self._chunk_opened is None:
            self._chunk_opened = bagmod.time.monotonic()
        if self.writer.storage.chunk.bio.tell() >= self.chunk_bytes:
            self._flush_chunk()

    def tick(self):
        if (self._chunk_opened is not None and not self.closed
                and bagmod.time.monotonic() - self._chunk_opened >= self.chunk_period_s):
            self._flush_chunk()

    def _flush_chunk(self):
        storage = self.writer.storage
        if storage.chunk.msgs:
            storage.close_chunk()
            self.chunks_written += 1
        storage.bio.flush()
        self._chunk_opened = None

    def counts(self):
        return {t: c[1] for t, c in self.conns.items()}

    def close(self):
        self.closed = True
        self.writer.close()


def _stream(n_steps: int, seed: int, big: bool = False):
    """(topic, timestamp, bytes) of a lockstep run's messages: per step a state, /clock, the reference
    and both commands, /diagnostics now and then (its length varies), stamps out of order at times."""
    store = typestore()
    types_ = store.types
    rng = random.Random(seed)

    def header(ns):
        return types_["std_msgs/msg/Header"](stamp=types_["builtin_interfaces/msg/Time"](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")

    def primitive(msgtype, ns, k):
        values = {}
        for name, (_kind, spec) in store.fielddefs[msgtype][1][1:]:
            ros_type = spec[0]
            values[name] = (k if name == "step" else rng.random() < 0.5 if ros_type == "bool"
                            else rng.randrange(3) if ros_type.startswith(("uint", "int"))
                            else rng.uniform(-1e3, 1e3))
        msg = types_[msgtype](header=header(ns), **values)
        data = bytes(store.serialize_cdr(msg, msgtype))
        return data + os.urandom(rng.randrange(20_000, 60_000)) if big else data

    out = []
    for k in range(n_steps):
        ns = k * 10_000_000 + (rng.randrange(-3, 3) * 1_000_000 if k % 97 == 0 and k else 0)
        for topic in ("/hhbus/plant/state", "/hhbus/cycle/reference", "/hhbus/driver/command", "/hhbus/hst/command"):
            out.append((topic, ns, primitive(TOPIC_TYPES[topic], ns, k)))
        clock = types_["rosgraph_msgs/msg/Clock"](clock=header(ns).stamp)
        out.append(("/clock", ns, bytes(store.serialize_cdr(clock, "rosgraph_msgs/msg/Clock"))))
        if k % 100 == 0:
            status = types_["diagnostic_msgs/msg/DiagnosticStatus"](
                level=0, name="plant_node", message="x" * rng.randrange(40), hardware_id="",
                values=[types_["diagnostic_msgs/msg/KeyValue"](key="step", value=str(k))])
            diag = types_["diagnostic_msgs/msg/DiagnosticArray"](header=header(ns), status=[status])
            out.append(("/diagnostics", ns, bytes(store.serialize_cdr(diag, "diagnostic_msgs/msg/DiagnosticArray"))))
    return out


def _write(cls, path, stream, chunk_bytes, monkeypatch, tick_every=None, **options):
    """Write `stream` with `cls`; the clock advances 0.1 ms per message, tick() every `tick_every`."""
    clock = [0.0]
    monkeypatch.setattr(bagmod, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))
    writer = cls(path, TOPIC_TYPES, chunk_bytes, 0.05, custom_data={"hhbus.test": "1"}, **options)
    counts_seen = []
    for i, (topic, ns, data) in enumerate(stream):
        writer.write(topic, ns, data)
        clock[0] += 1e-4
        if tick_every and i % tick_every == 0:
            writer.tick()
            counts_seen.append(writer.counts())
    counts = writer.counts()
    writer.close()
    monkeypatch.setattr(bagmod, "time", time)
    return writer, counts, counts_seen


@pytest.mark.parametrize("chunk_bytes, tick_every, big", [(64 * 1024, None, False), (4096, 37, False),
                                                          (64 * 1024, 211, False), (2 * 2**20, None, True)])
def test_bag_is_byte_for_byte_rosbags_own(tmp_path, monkeypatch, chunk_bytes, tick_every, big):
    stream = _stream(60 if big else 1500, seed=chunk_bytes, big=big)
    new, new_counts, new_seen = _write(BagWriter, tmp_path / "new", stream, chunk_bytes, monkeypatch, tick_every,
                                       crcs=False, compression="none")
    old, old_counts, old_seen = _write(OracleBagWriter, tmp_path / "old", stream, chunk_bytes, monkeypatch, tick_every)
    assert new_counts == old_counts and new_seen == old_seen
    assert new.chunks_written == old.chunks_written
    from mcap.reader import make_reader
    with open(tmp_path / "new" / "new.mcap", "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 3  # chunks closed at chunk_bytes or at 1 MiB
    # the one difference: the file's own name, in metadata.yaml and in the MCAP's copy of it
    assert ((tmp_path / "new" / "new.mcap").read_bytes().replace(b"new.mcap", b"old.mcap")
            == (tmp_path / "old" / "old.mcap").read_bytes())
    assert ((tmp_path / "new" / "metadata.yaml").read_text().replace("new.mcap", "old.mcap")
            == (tmp_path / "old" / "metadata.yaml").read_text())


def test_the_mcap_library_and_rosbags_read_it_message_for_message(tmp_path, monkeypatch):
    from mcap.reader import make_reader

    stream = _stream(800, seed=5)
    _write(BagWriter, tmp_path / "bag", stream, 8192, monkeypatch, tick_every=53)
    expected = list(stream)
    with open(tmp_path / "bag" / "bag.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == set(TOPIC_TYPES.values())
        assert all(s.encoding == "ros2msg" and s.data for s in summary.schemas.values())
        got = [(ch.topic, m.log_time, m.data) for _s, ch, m in reader.iter_messages(log_time_order=True)]
    assert sorted(got) == sorted(expected)
    with Reader(tmp_path / "bag") as reader:
        got = [(c.topic, ts, bytes(d)) for c, ts, d in reader.messages()]
        assert reader.message_count == len(stream)
    assert sorted(got) == sorted(expected)
    assert [ns for _t, ns, _d in got] == sorted(ns for _t, ns, _d in got)


def test_counts_include_the_open_chunk(tmp_path):
    writer = BagWriter(tmp_path / "bag", {"/clock": TOPIC_TYPES["/clock"]}, chunk_bytes=10**6)
    for k in range(10):
        writer.write("/clock", k, b"\x00\x01\x00\x00" + bytes(8))
    assert writer.counts() == {"/clock": 10} and writer.chunks_written == 0
    writer.close()
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 10


def _crc_fields_zeroed(mcap: bytes) -> bytes:
    """The file with every CRC field set to 0 (chunks, DataEnd, Footer), found by walking its records."""
    out = bytearray(mcap)
    at = 8
    while at < len(out) - 8:
        op, length = out[at], int.from_bytes(out[at + 1:at + 9], "little")
        if op == 0x06:  # Chunk: start, end, uncompressed size, uncompressed CRC
            out[at + 9 + 24:at + 9 + 28] = bytes(4)
        elif op in (0x0F, 0x02):  # DataEnd's data section CRC, Footer's summary CRC: the record's last 4 bytes
            out[at + 9 + length - 4:at + 9 + length] = bytes(4)
        at += 9 + length
    return bytes(out)


def test_the_crcs_are_rosbags_file_with_its_zeros_filled_in(tmp_path, monkeypatch):
    """With CRCs (the default) the file is rosbags' own but for the CRC fields, and every CRC (chunks,
    data section, summary) is the one the mcap library computes and checks."""
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    stream = _stream(1500, seed=2)
    _write(BagWriter, tmp_path / "plain", stream, 8192, monkeypatch, 97, crcs=False, compression="none")
    _write(BagWriter, tmp_path / "crc00", stream, 8192, monkeypatch, 97, compression="none")
    crc = (tmp_path / "crc00" / "crc00.mcap").read_bytes()
    plain = (tmp_path / "plain" / "plain.mcap").read_bytes().replace(b"plain.mcap", b"crc00.mcap")
    assert crc != plain and _crc_fields_zeroed(crc) == _crc_fields_zeroed(plain) == plain
    records = list(StreamReader(str(tmp_path / "crc00" / "crc00.mcap"), validate_crcs=True).records)
    data_end = [r for r in records if type(r).__name__ == "DataEnd"][0]
    assert data_end.data_section_crc == __import__("zlib").crc32(crc[:crc.index(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")])
    with open(tmp_path / "crc00" / "crc00.mcap", "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert all(c.compression == "" for c in summary.chunk_indexes)
    footer = crc[-8 - 29:-8]
    start = int.from_bytes(footer[9:17], "little")
    assert int.from_bytes(footer[-4:], "little") == __import__("zlib").crc32(crc[start:len(crc) - 12])


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_compressed_bags_read_message_for_message(tmp_path, monkeypatch, compression):
    """zstd and lz4 chunks: the mcap library (CRCs checked), rosbags and read_columns give the messages
    of the uncompressed bag; the chunks close at the same uncompressed size (the loss bound holds)."""
    from mcap.reader import make_reader

    stream = _stream(900, seed=3)
    plain, _c, _s = _write(BagWriter, tmp_path / "plain", stream, 8192, monkeypatch, 61, compression="none")
    packed, _c, _s = _write(BagWriter, tmp_path / "packed", stream, 8192, monkeypatch, 61, compression=compression)
    assert packed.chunks_written == plain.chunks_written
    with open(tmp_path / "packed" / "packed.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        chunks = reader.get_summary().chunk_indexes
        got = sorted((ch.topic, m.log_time, m.data) for _s, ch, m in reader.iter_messages())
    assert {c.compression for c in chunks} == {compression}
    assert sum(c.compressed_size for c in chunks) < sum(c.uncompressed_size for c in chunks)
    assert got == sorted(stream)
    with Reader(tmp_path / "packed") as reader:
        assert sorted((c.topic, ts, bytes(d)) for c, ts, d in reader.messages()) == got
    from hhbus_bringup.bag import read_columns
    topics = ["/hhbus/plant/state", "/hhbus/hst/command", "/clock"]
    a, b = read_columns(tmp_path / "plain", topics), read_columns(tmp_path / "packed", topics)
    assert a.keys() == b.keys() == set(topics)
    for topic in topics:
        for name in a[topic]:
            assert a[topic][name].dtype == b[topic][name].dtype
            assert a[topic][name].tobytes() == b[topic][name].tobytes()
