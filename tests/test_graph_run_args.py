"""./hhbus run validates every argument before it starts a node or creates a directory (issue 8)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from graph_support import graph_env, requires_ros, unique_domain_id

pytestmark = requires_ros


@pytest.mark.parametrize("args, text", [
    (["--rate", "5"], "argument --rate: 5 Hz is outside 10..2000 Hz"),
    (["--rate", "2500"], "outside 10..2000 Hz"),
    (["--rate", "fast"], "argument --rate: 'fast' is not a number"),
    (["--strategy", "magic"], "unknown strategy 'magic'"),
    (["--mode", "turbo"], "argument --mode: 'turbo'"),
    (["--without", "recorder"], "argument --without: 'recorder'"),
    (["--cycle", "/nonexistent/cycle.csv"], "/nonexistent/cycle.csv"),
    (["--maps", "/nonexistent/maps"], "/nonexistent/maps: data directory not found"),
])
def test_bad_argument_exits_2_and_creates_nothing(tmp_path, args, text):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), *args],
                          env=graph_env(unique_domain_id()), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert text in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert list(tmp_path.iterdir()) == []  # no run directory, no temporary directory


def test_existing_output_directory_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out)],
                          env=graph_env(unique_domain_id()), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "exists already" in proc.stderr
