"""Disk full while recording (issue 30): the file-size limit (RLIMIT_FSIZE, set in the child only:
the kernel refuses the write past it with EFBIG, as a full disk refuses it with ENOSPC). The writer
stops with one error naming the file and the byte, leaves no metadata.yaml, and the bag up to its
last closed chunk reads back with `hhbus bag recover`; a whole run ends non-zero with that error."""
from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from graph_support import graph_env, requires_ros, unique_domain_id  # noqa: E402

LIMIT = 300_000

WRITER = r"""
import json, resource, sys
sys.path.insert(0, "tests")
from test_bag_writer import _stream
from hhbus_bringup.bag import BagError, BagWriter, TOPIC_TYPES
writer = BagWriter(sys.argv[1], TOPIC_TYPES, chunk_bytes=8192)
taken = 0
error = None
for topic, ns, data in _stream(4000, seed=7):
    try:
        writer.write(topic, ns, data)
    except BagError as exc:
        error = str(exc)
        break
    taken += 1
writer.write("/clock", 0, b"")  # after the failure: dropped, no second error
writer.close()
print(json.dumps({"error": error, "taken": taken, "chunks": writer.chunks_written}))
"""


def limited(limit: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_writer_stops_with_one_error_and_the_closed_chunks_recover(tmp_path):
    from mcap.reader import make_reader

    from hhbus_bringup.bag import read_messages, recover_bag

    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-c", WRITER, str(bag)], capture_output=True, text=True, timeout=120,
                       preexec_fn=limited(LIMIT), cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["error"] and str(bag / "bag.mcap") in out["error"] and "EFBIG" in out["error"]
    assert f"byte {LIMIT}" in out["error"] and "hhbus bag recover" in out["error"]
    assert not (bag / "metadata.yaml").exists()  # nothing half-written
    assert (bag / "bag.mcap").stat().st_size == LIMIT
    info = recover_bag(bag)
    assert info["chunks_kept"] == out["chunks"] > 5
    with open(bag / "bag.mcap", "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert len(summary.chunk_indexes) >= 1
    recovered = list(read_messages(bag))
    # what was lost: the open chunk when the write failed (at most chunk_bytes of messages)
    assert info["messages"] == len(recovered) and out["taken"] - 8192 // 60 <= len(recovered) <= out["taken"]


@requires_ros
def test_a_run_on_a_full_disk_ends_non_zero_and_its_bag_recovers(tmp_path):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", "--cycle", "sort1",
            "--duration", "60", "--no-plots"]
    r = subprocess.run(argv, env=graph_env(unique_domain_id()), capture_output=True, text=True, timeout=240,
                       preexec_fn=limited(LIMIT))
    assert r.returncode != 0
    assert "recording stopped" in r.stderr and "EFBIG" in r.stderr and "hhbus bag recover" in r.stderr
    assert "Traceback" not in r.stderr
    bag = out / "bag"
    assert bag.is_dir() and not (bag / "metadata.yaml").exists() and not (out / "summary.json").exists()
    r = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "bag", "recover", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "bag", "info", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "chunk CRCs ok" in r.stdout, r.stderr
    states = int(next(line.split()[2] for line in r.stdout.splitlines() if "/hhbus/plant/state" in line))
    assert states > 100
