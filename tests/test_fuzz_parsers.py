"""Property tests over every parser and decoder a user's input reaches (issue 30, "Fuzzing"): the
cycle CSV, the parameter YAMLs, the MATLAB .fis, the sweep spec, the bench's CAN frames (DBC decode)
and damaged MCAP bags (bag info, bag recover, the report's reading).

The only outcomes allowed: a valid result, or the parser's HhbusError whose message names the file
(and, for the line-oriented formats, the line; for the YAMLs, the key). Any other exception, a hang
(hypothesis' deadline is off on this shared machine; each parser is bounded by its input size) or a
half-written output is a failure. The inputs are mutations of the real files in maps/ (a value
replaced by any YAML value, a key dropped or added, lines dropped, duplicated or cut, characters
replaced) and raw generated text, so most of them get past the first check.

The number of examples per test is its EXAMPLES entry times $HHBUS_FUZZ_SCALE (default 1; the suite
stays within ~30 s); bench/fuzz.py runs the same tests with a large scale and tallies the outcomes.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import string
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hhbus_common.errors import HhbusError

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"
SCALE = float(os.environ.get("HHBUS_FUZZ_SCALE", "1"))
REPORT = os.environ.get("HHBUS_FUZZ_REPORT")  # bench/fuzz.py: one JSON line of outcome counts per test
EXAMPLES = {"csv": 300, "csv_text": 200, "params": 80, "fis": 250, "spec": 60, "can": 1000, "mcap": 30}


def fuzz(name: str):
    return settings(max_examples=max(1, int(EXAMPLES[name] * SCALE)), deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large, HealthCheck.filter_too_much])


class Tally:
    """Outcome counts of one test (valid results, errors per leading phrase), for bench/fuzz.py."""

    def __init__(self, name: str):
        self.name, self.valid, self.errors = name, 0, {}

    def ok(self):
        self.valid += 1

    def error(self, exc: Exception):
        text = str(exc)
        kind = re.sub(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?", "N", text.split(": ", 1)[-1])[:60]
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def write(self):
        if REPORT:
            with open(REPORT, "a") as f:
                f.write(json.dumps({"test": self.name, "valid": self.valid, "errors": sum(self.errors.values()),
                                    "kinds": len(self.errors),
                                    "top": sorted(self.errors.items(), key=lambda kv: -kv[1])[:5]}) + "\n")


@pytest.fixture
def tally(request):
    t = Tally(request.node.name)
    yield t
    t.write()


# ---------------------------------------------------------------------------------- generators
yaml_scalars = (st.none() | st.booleans() | st.integers(-10**12, 10**12)
                | st.floats(allow_nan=True, allow_infinity=True) | st.text(string.printable, max_size=12))
yaml_values = st.recursive(yaml_scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(string.ascii_letters + "_.", max_size=10), inner, max_size=3),
                           max_leaves=8)


def paths_of(data, prefix=()):
    """Every (path of keys/indexes) into a YAML document."""
    out = [prefix]
    if isinstance(data, dict):
        for k, v in data.items():
            out += paths_of(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += paths_of(v, prefix + (i,))
    return out


@st.composite
def mutated_document(draw, document):
    """`document` with 1-3 edits: a value replaced by any YAML value, a key dropped, a key added."""
    import copy
    doc = copy.deepcopy(document)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in paths_of(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["replace", "replace", "replace", "drop", "add", "scale"]))
        if action == "replace":
            parent[path[-1]] = draw(yaml_values)
        elif action == "drop":
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(string.ascii_lowercase + "_", min_size=1, max_size=10))] = draw(yaml_values)
        elif action == "scale" and isinstance(parent[path[-1]], (int, float)) and not isinstance(parent[path[-1]], bool):
            parent[path[-1]] = parent[path[-1]] * draw(st.sampled_from([-1, 0, 1e-9, 0.5, 2, 1e9]))
    return doc


@st.composite
def mutated_text(draw, text: str):
    """`text` with 1-4 line or character edits (dropped, duplicated, swapped, cut, a character
    replaced or inserted, non-ASCII included)."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            lines = [""]
        i = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["drop", "dup", "swap", "cut", "char", "char", "insert", "truncate"]))
        if action == "drop":
            del lines[i]
        elif action == "dup":
            lines.insert(i, lines[i])
        elif action == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif action == "cut":
            lines[i] = lines[i][:draw(st.integers(0, max(0, len(lines[i]))))]
        elif action in ("char", "insert") and lines[i]:
            k = draw(st.integers(0, len(lines[i]) - 1))
            c = draw(st.characters(codec="utf-8") | st.sampled_from(list(",;'\"[]{}:#%=()-.e0123456789 \t")))
            lines[i] = lines[i][:k] + c + lines[i][k + (action == "char"):]
        elif action == "truncate":
            lines = lines[:i]
    return "\n".join(lines) + draw(st.sampled_from(["", "\n", "\r\n"]))


def assert_named(exc: Exception, path, line: bool = False, key: bool = False):
    """An HhbusError naming the file (and a line / a key where the input has one)."""
    text = str(exc)
    assert isinstance(exc, HhbusError), f"{type(exc).__name__}: {text}"
    assert "\n" not in text.strip(), text
    assert str(path) in text, text
    if line:
        assert re.search(r"line \d+|:\d+:", text) or re.search(
            r"empty file|no data rows|only 1 data row|not UTF-8|not found|cannot read|a cycle needs|no header", text), text
    if key:
        assert re.search(r"key '|section '|not valid YAML|expected a mapping|top level|not found", text), text


# ---------------------------------------------------------------------------------- cycle CSV
GOOD_CSV = ("# a cycle\n"
            "time_s,speed_kmh,grade_pct\n" + "".join(f"{t},{min(40.0, 3.0 * t):g},{(t % 7) - 3}\n" for t in range(30)))
csv_cells = st.one_of(st.floats(-1e3, 1e3).map(lambda v: f"{v:g}"), st.integers(-5, 200).map(str),
                      st.sampled_from(["", " ", "nan", "inf", "1e400", "-0", "1.5.2", "\"3\"", "\"1,5\"", "'4'",
                                       "\"\"", "\"a\"\"b\"", "0x10", "١٢", "1_000", "\"5"]),
                      st.text(max_size=6))


@st.composite
def csv_tables(draw):
    """A header (mostly valid names, sometimes not) and rows of generated cells, joined by commas."""
    header = draw(st.lists(st.sampled_from(["time_s", "speed_kmh", "speed_mps", "speed_mph", "grade_pct",
                                            "grade_rad", "Time_s", "speed", "\"time_s\"", " speed_kmh ", ""]),
                           min_size=1, max_size=4))
    n = len(header)
    rows = draw(st.lists(st.lists(csv_cells, min_size=max(1, n - 1), max_size=n + 1), max_size=12))
    sep = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    body = [",".join(header)] + [",".join(r) for r in rows]
    if draw(st.booleans()):
        body.insert(draw(st.integers(0, len(body))), draw(st.sampled_from(["# comment", "", "  ", "#\"x"])))
    return sep.join(body)


def check_cycle_csv(text: str, tally: Tally):
    from hhbus_driver.cycles.csv_io import parse_cycle_csv
    try:
        cycle = parse_cycle_csv(text, filename="fuzz.csv")
    except HhbusError as exc:
        assert_named(exc, "fuzz.csv", line=True)
        tally.error(exc)
        return
    import numpy as np
    assert len(cycle.time) >= 2 and np.all(np.isfinite(cycle.speed)) and np.all(cycle.speed >= 0)
    assert np.all(np.diff(cycle.time) > 0) and cycle.time[0] == 0.0
    tally.ok()


@fuzz("csv")
@given(text=mutated_text(GOOD_CSV) | csv_tables())
def test_cycle_csv(text, tally):
    check_cycle_csv(text, tally)


@fuzz("csv_text")
@given(text=st.text(st.characters(codec="utf-8") | st.sampled_from(list("0123456789,.\n\"#-e ")), max_size=200))
def test_cycle_csv_any_text(text, tally):
    check_cycle_csv(text, tally)


def test_cycle_csv_quoted_fields_and_todays_errors():
    """The stdlib csv module reads quoted cells (a comma inside quotes is one cell); the errors name
    the line and column as before."""
    from hhbus_driver.cycles.csv_io import parse_cycle_csv
    a = parse_cycle_csv('"time_s","speed_kmh"\n"0","0"\n1, "3.6"\n2,"7.2"\n', filename="q.csv")
    assert list(a.speed[:3]) == pytest.approx([0.0, 1.0, 2.0])
    with pytest.raises(HhbusError, match=r"q.csv, line 3, column 2 \(speed_kmh\): '1,5' is not a number"):
        parse_cycle_csv('time_s,speed_kmh\n0,0\n1,"1,5"\n', filename="q.csv")
    with pytest.raises(HhbusError, match=r"q.csv, line 3: not a CSV record"):
        parse_cycle_csv('time_s,speed_kmh\n0,0\n1,"2"x\n', filename="q.csv")
    with pytest.raises(HhbusError, match=r"q.csv, line 2, column 2 \(speed_kmh\): empty cell"):
        parse_cycle_csv("time_s,speed_kmh\n0,\n1,2\n", filename="q.csv")


# ---------------------------------------------------------------------------------- parameter YAML
PARAMETER_FILES = sorted(p.name for p in MAPS.glob("*.yaml"))


@pytest.fixture(scope="module")
def maps_copy(tmp_path_factory):
    """A data directory: the YAMLs copied, the other input files linked (not parsed here)."""
    d = tmp_path_factory.mktemp("maps")
    for p in MAPS.iterdir():
        if p.is_file():
            (d / p.name).symlink_to(p) if p.suffix != ".yaml" else shutil.copy(p, d / p.name)
    return d


@fuzz("params")
@given(data=st.data())
def test_parameter_yaml(maps_copy, data, tally):
    from hhbus_plant.params import load_parameters

    name = data.draw(st.sampled_from(PARAMETER_FILES))
    original = (MAPS / name).read_text()
    if data.draw(st.booleans()):
        text = yaml.safe_dump(data.draw(mutated_document(yaml.safe_load(original))), sort_keys=False)
    else:
        text = data.draw(mutated_text(original))
    target = maps_copy / name
    target.write_text(text, encoding="utf-8")
    try:
        params = load_parameters(maps_copy)
    except HhbusError as exc:
        assert_named(exc, maps_copy, key=False)
        tally.error(exc)
    else:
        assert params.vehicle.mass > 0
        tally.ok()
    finally:
        target.write_text(original)


# ---------------------------------------------------------------------------------- .fis
FIS_FILES = ["driver.fis", "hst_controller.fis", "driver_thesis.fis", "hst_controller_thesis.fis"]


@fuzz("fis")
@given(data=st.data())
def test_fis(tmp_path_factory, data, tally):
    import numpy as np

    from hhbus_fuzzy.fis import read_fis

    name = data.draw(st.sampled_from(FIS_FILES))
    text = data.draw(mutated_text((MAPS / name).read_text()))
    path = Path(tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp())) / name
    path.write_text(text, encoding="utf-8")
    try:
        system = read_fis(path)
    except HhbusError as exc:
        assert_named(exc, path, line=True)
        tally.error(exc)
        return
    # a system that parses evaluates at a point inside and one outside its ranges, both engine paths
    for where in (0.5, 1.7):
        x = [v.lo + where * (v.hi - v.lo) for v in system.inputs]
        compiled = system.evaluate(x)
        reference = system.evaluate(x, path="reference")
        assert compiled.shape == (len(system.outputs),) and np.all(np.isfinite(compiled))
        np.testing.assert_allclose(compiled, reference, rtol=1e-9, atol=1e-9)
    tally.ok()


# ---------------------------------------------------------------------------------- sweep spec
@pytest.fixture(scope="module")
def catalogue():
    from hhbus_analysis.catalogue import load_catalogue
    return load_catalogue()


@fuzz("spec")
@given(data=st.data())
def test_sweep_spec(tmp_path_factory, catalogue, data, tally):
    from hhbus_analysis.sweep import load_spec

    original = (MAPS / "studies" / "sensitivity.yaml").read_text()
    if data.draw(st.booleans()):
        text = yaml.safe_dump(data.draw(mutated_document(yaml.safe_load(original))), sort_keys=False)
    else:
        text = data.draw(mutated_text(original))
    directory = Path(tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp()))
    path = directory / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        spec = load_spec(path, catalogue=catalogue)
    except HhbusError as exc:
        assert_named(exc, path, key=True)
        tally.error(exc)
    else:
        assert spec.parameters and spec.cycles
        tally.ok()
    assert sorted(p.name for p in directory.iterdir()) == ["spec.yaml"]  # nothing written


# ---------------------------------------------------------------------------------- CAN frames
@pytest.fixture(scope="module")
def protocol():
    from hhbus_can_bench.protocol import BenchProtocol
    return BenchProtocol()


@fuzz("can")
@given(data=st.data())
def test_can_frames(protocol, data, tally):
    """Frames of the DBC's identifiers (and others) with any payload: a valid checksum on half of
    them, so the decoder itself is reached. Outcomes: decoded finite values, None (another
    identifier, an error or remote frame), or BadFrame (counted)."""
    import can

    from hhbus_can_bench.protocol import BadFrame, Endpoint, _crc

    ids = sorted(protocol.by_id)
    frame_id = data.draw(st.sampled_from(ids) | st.integers(0, 0x7FF))
    frame = protocol.by_id.get(frame_id)
    length = frame.length if frame is not None and data.draw(st.booleans()) else data.draw(
        st.sampled_from([0, 1, 7, 8, 12, 16, 20, 24, 32, 48, 64]))
    payload = bytearray(data.draw(st.binary(min_size=length, max_size=length)))
    if payload and data.draw(st.booleans()):
        payload[0] = _crc(frame_id, bytes(payload))
    msg = can.Message(arbitration_id=frame_id, data=bytes(payload), is_extended_id=False, is_fd=True,
                      is_error_frame=data.draw(st.booleans()) and data.draw(st.booleans()))
    end = Endpoint(protocol)
    if data.draw(st.booleans()):  # a counter seen before: repeats and losses counted
        end.rx_counter[frame_id] = data.draw(st.integers(0, 15))
    try:
        result = end.unpack(msg)
    except BadFrame as exc:
        assert end.counters.bad_frames == 1 and str(exc)
        tally.error(exc)
        return
    if result is None:
        assert end.counters.ignored_frames == 1
        tally.ok()
        return
    name, values = result
    assert name == frame.message.name and all(math.isfinite(v) for v in values.values())
    assert end.counters.bad_frames == 0 and frame_id in end.rx_counter  # the alive counter taken
    tally.ok()


# ---------------------------------------------------------------------------------- damaged MCAPs
@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """3 s of a closed loop in 2 KiB chunks (~30 chunks), zstd and CRCs as the recorder writes it."""
    from dataclasses import replace

    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle("sort1", dt=0.01)
    n = 300
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    result = run_closed_loop(cycle, "fixed", params, 0.01)
    bag = tmp_path_factory.mktemp("small") / "bag"
    write_run_bag(result, bag, chunk_bytes=2048)
    return bag


@st.composite
def damage(draw, size: int):
    kind = draw(st.sampled_from(["flip", "zero", "truncate", "random", "flip+truncate"]))
    edits = []
    if "flip" in kind:
        edits += [("flip", draw(st.integers(0, size - 1)), draw(st.integers(1, 255)))
                  for _ in range(draw(st.integers(1, 200)))]
    if kind == "zero":
        at = draw(st.integers(0, size - 1))
        edits.append(("zero", at, draw(st.integers(1, 8192))))
    if kind == "random":
        at = draw(st.integers(0, size - 1))
        edits.append(("bytes", at, draw(st.binary(min_size=1, max_size=64))))
    if "truncate" in kind:
        edits.append(("truncate", draw(st.integers(0, size)), 0))
    return edits


def apply_damage(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for kind, at, arg in edits:
        if kind == "flip" and at < len(out):
            out[at] ^= arg
        elif kind == "zero":
            out[at:at + arg] = bytes(len(out[at:at + arg]))
        elif kind == "bytes":
            out[at:at + len(arg)] = arg
        elif kind == "truncate":
            del out[at:]
    return bytes(out)


@fuzz("mcap")
@given(data=st.data())
def test_damaged_bags(small_bag, tmp_path_factory, data, tally):
    """bag info (CRCs), the report's reading and bag recover on a damaged copy: each a valid result
    or a BagError naming the bag; a recovered bag reads back and its messages are the good bag's."""
    from hhbus_bringup.bag import read_messages, recover_bag
    from hhbus_bringup.commands.bag import bag_info
    from hhbus_bringup.report import load_bag_series

    good = (small_bag / "bag.mcap").read_bytes()
    edits = data.draw(damage(len(good)))
    bag = Path(tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp())) / "bag"
    shutil.copytree(small_bag, bag)
    (bag / "bag.mcap").write_bytes(apply_damage(good, edits))
    check = data.draw(st.integers(0, 3)) == 0  # decoding every message too, one case in four
    for step in (lambda: bag_info(bag, check=check), lambda: load_bag_series(bag)):
        try:
            step()
        except HhbusError as exc:
            assert_named(exc, bag)
            tally.error(exc)
        else:
            tally.ok()
    try:
        info = recover_bag(bag)
    except HhbusError as exc:
        assert_named(exc, bag)
        assert (bag / "bag.mcap").exists() and not bag.with_name("bag.recovering").exists()
        tally.error(exc)
        return
    original = {(t, ts, m.step) for t, ts, m in read_messages(small_bag)}
    recovered = [(t, ts, m.step) for t, ts, m in read_messages(bag)]
    assert len(recovered) == info["messages"] and set(recovered) <= original
    tally.ok()
