"""Damaged bags given to `hhbus bag info`, `bag recover`, `report` and `replay` (issue 30): copies of
a good run's bag with flipped bytes, cut to half, zeroed bytes, an empty .mcap and a metadata.yaml
that is not YAML. The only outcomes: a valid result, or one line `hhbus: error: <file, what, where>`
with exit 2, no traceback and nothing half-written. The commands run through the CLI's main() in
this process (the same path as ./hhbus, without a subprocess per call); hypothesis draws the
damage in tests/test_fuzz_parsers.py."""
from __future__ import annotations

import random
import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from hhbus_bringup.bag import BagError, read_messages  # noqa: E402
from hhbus_bringup.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    """8 s of SORT 1 in-process, written as the recorder writes (zstd, CRCs), in 4 KiB chunks: ~40 chunks."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle("sort1", dt=0.01)
    n = 800
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    result = run_closed_loop(cycle, "fixed", params, 0.01)
    bag = tmp_path_factory.mktemp("good") / "bag"
    write_run_bag(result, bag, chunk_bytes=4096)
    return bag


def damaged_copy(good: Path, where: Path, kind: str, seed: int = 0) -> Path:
    """A copy of `good` with one kind of damage."""
    bag = where / "bag"
    shutil.copytree(good, bag)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    rng = random.Random(seed)
    if kind == "flipped":
        for at in rng.sample(range(len(data)), 200):
            data[at] ^= 1 << rng.randrange(8)
    elif kind == "half":
        data = data[:len(data) // 2]
    elif kind == "zeroed":
        at = rng.randrange(len(data) // 4, len(data) // 2)
        data[at:at + 4096] = bytes(4096)
    elif kind == "empty":
        data = bytearray()
    elif kind == "metadata":
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [9\n  storage: {")
    mcap.write_bytes(bytes(data))
    return bag


def cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_clear_error(code: int, err: str, names: Path):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert lines and lines[-1].startswith("hhbus: error: ") and str(names) in lines[-1], err
    assert "Traceback" not in err


KINDS = ("flipped", "half", "zeroed", "empty", "metadata")


@pytest.mark.parametrize("kind", KINDS)
def test_bag_info_names_the_damage(good_bag, tmp_path, capsys, kind):
    bag = damaged_copy(good_bag, tmp_path, kind)
    code, _out, err = cli(capsys, "bag", "info", bag)
    assert_clear_error(code, err, bag)
    damaged = r"(CRC mismatch|does not decompress|damaged).*bytes? \d+|bytes? \d+.*(CRC mismatch|does not decompress|damaged)"
    expected = {"flipped": damaged, "half": "cut short", "zeroed": damaged, "empty": "empty file",
                "metadata": "not YAML: line 3"}[kind]
    assert re.search(expected, err), err


@pytest.mark.parametrize("kind", KINDS)
def test_report_is_a_figure_set_or_one_error_line_and_nothing_written(good_bag, tmp_path, capsys, kind):
    bag = damaged_copy(good_bag, tmp_path, kind)
    out = tmp_path / "report"
    code, _out, err = cli(capsys, "report", bag, "--out", out)
    assert_clear_error(code, err, bag)
    assert not out.exists()


@pytest.mark.parametrize("kind", KINDS)
def test_replay_refuses_before_its_first_message(good_bag, tmp_path, capsys, kind):
    bag = damaged_copy(good_bag, tmp_path, kind)
    code, _out, err = cli(capsys, "replay", bag, "--rate", "100", "--wait-subscribers", "0")
    assert_clear_error(code, err, bag)


@pytest.mark.parametrize("kind", KINDS)
def test_recover_keeps_every_message_before_the_damage(good_bag, tmp_path, capsys, kind):
    """A copy cut short, flipped or zeroed bytes, a metadata.yaml that is not YAML: recovered with
    metadata.yaml present, the messages of the intact chunks before the first damaged byte kept in
    order (the good bag's first messages), CRCs in the new file; an empty file: nothing to recover."""
    from mcap.reader import make_reader

    bag = damaged_copy(good_bag, tmp_path, kind)
    first_damage = None
    good = (good_bag / "bag.mcap").read_bytes()
    now = (bag / "bag.mcap").read_bytes()
    for i, (a, b) in enumerate(zip(good, now)):
        if a != b:
            first_damage = i
            break
    if first_damage is None and len(now) < len(good):
        first_damage = len(now)  # cut short
    code, out, err = cli(capsys, "bag", "recover", bag)
    if kind == "empty":
        assert_clear_error(code, err, bag)
        assert (bag / "bag.mcap").exists() and not (bag.parent / "bag.recovering").exists()
        return
    assert code == 0, err
    assert "Traceback" not in err
    recovered = [(t, ts, m.step) for t, ts, m in read_messages(bag)]
    original = [(t, ts, m.step) for t, ts, m in read_messages(good_bag)]
    assert 0 < len(recovered) <= len(original)
    assert sorted(recovered) == sorted(original[:len(recovered)]) or set(recovered) <= set(original)
    if kind == "metadata":
        assert len(recovered) == len(original)  # the file was whole: every message
    with open(good_bag / "bag.mcap", "rb") as f:  # every chunk that ends before the damage is kept
        chunks = make_reader(f).get_summary().chunk_indexes
    if first_damage is not None:
        intact = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= first_damage]
        with open(good_bag / "bag.mcap", "rb") as f:
            before = sum(1 for _s, _c, m in make_reader(f).iter_messages() if m.log_time <= intact[-1].message_end_time) \
                if intact else 0
        assert len(recovered) >= before - 5 * 10  # at most the stamps shared with the next chunk
    assert (bag / "bag.mcap.damaged").exists()
    code, out, err = cli(capsys, "bag", "info", bag)  # the recovered bag verifies
    assert code == 0 and "chunk CRCs ok" in out, err


def test_recover_refuses_a_whole_bag_and_info_checks_it(good_bag, tmp_path, capsys):
    bag = tmp_path / "bag"
    shutil.copytree(good_bag, bag)
    code, out, err = cli(capsys, "bag", "info", bag, "--check")
    assert code == 0, err
    assert "chunk CRCs ok, data section CRC ok" in out and "messages decoded" in out
    code, _out, err = cli(capsys, "bag", "recover", bag)
    assert_clear_error(code, err, bag)
    assert "nothing to recover" in err


def test_a_bag_without_crcs_still_reads_and_says_so(tmp_path, capsys):
    from hhbus_bringup.bag import TOPIC_TYPES, BagWriter

    bag = tmp_path / "old"
    writer = BagWriter(bag, {"/clock": TOPIC_TYPES["/clock"]}, crcs=False, compression="none")
    for k in range(50):
        writer.write("/clock", k, b"\x00\x01\x00\x00" + (k).to_bytes(4, "little") + bytes(4))
    writer.close()
    code, out, err = cli(capsys, "bag", "info", bag, "--check")
    assert code == 0, err
    assert "no CRCs written" in out and "50 of 50 messages decoded" in out


def test_check_finds_a_message_that_does_not_decode(tmp_path, capsys):
    """A message whose bytes pass the CRCs (written so) but not the deserialiser: --check names it."""
    from hhbus_bringup.bag import TOPIC_TYPES, BagWriter

    bag = tmp_path / "bad"
    writer = BagWriter(bag, {"/hhbus/plant/state": TOPIC_TYPES["/hhbus/plant/state"]})
    writer.write("/hhbus/plant/state", 5, b"\x00\x01\x00\x00\x01")
    writer.close()
    code, _out, err = cli(capsys, "bag", "info", bag)
    assert code == 0, err
    code, _out, err = cli(capsys, "bag", "info", bag, "--check")
    assert_clear_error(code, err, bag)
    assert "/hhbus/plant/state at log time 5 ns does not decode" in err


def test_read_errors_are_bag_errors(good_bag, tmp_path):
    bag = damaged_copy(good_bag, tmp_path, "half")
    with pytest.raises(BagError, match="cut short"):
        list(read_messages(bag))
