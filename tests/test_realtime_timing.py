"""hhbus_common.realtime (issue 29): the fixed-bin histogram of the plant's timing statistics, the
period wait, and the OS settings (what they report when the OS refuses them)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from hhbus_common.realtime import Histogram, apply_realtime_settings, raise_process_threads, wait_until


def test_histogram_percentiles_match_the_sorted_values_within_one_bin():
    rng = np.random.default_rng(0)
    values = rng.exponential(2e-4, 20_000)  # s: a period error's shape
    h = Histogram(resolution_s=1e-6, limit_s=0.05)
    for v in values:
        h.add(float(v))
    ordered = np.sort(values)
    for q in (50, 90, 99, 99.9):
        exact = ordered[int(math.ceil(q / 100 * len(values))) - 1]  # nearest rank, as plant_node had
        assert exact <= h.percentile(q) <= exact + 1e-6, q
    assert h.max == ordered[-1] and h.count == len(values)


def test_histogram_overflow_gives_the_maximum_and_empty_gives_nan():
    h = Histogram(resolution_s=1e-6, limit_s=1e-3)
    assert math.isnan(h.percentile(50)) and math.isnan(h.max)
    for v in (1e-5, 0.5, 0.25, 0.75):
        h.add(v)
    assert h.percentile(99) == 0.75 and h.max == 0.75  # beyond the last bin: the exact maximum
    assert h.percentile(25) == pytest.approx(1.1e-5)  # the upper edge of its 1 us bin
    h.add(-1e-6)  # a negative value lands in the first bin (and is no maximum)
    assert h.counts[0] == 1 and h.max == 0.75


def test_wait_until_reaches_the_deadline_and_no_earlier():
    for spin in (0.0, 2e-4):
        deadline = time.monotonic() + 3e-3
        reached = wait_until(deadline, spin)
        assert reached >= deadline and time.monotonic() >= deadline
    past = time.monotonic() - 1.0
    assert wait_until(past, 1e-4) >= past  # a deadline already gone returns at once


def _thread_settings_in_child(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}).stdout.strip()


def test_settings_say_what_they_did():
    # in a child process: SCHED_FIFO and mlockall must not leak into the test process
    out = _thread_settings_in_child(
        "import json, os\nfrom hhbus_common.realtime import apply_realtime_settings as a\n"
        "s = a(10, 0, True)\nprint(json.dumps([s, os.sched_getscheduler(0) == os.SCHED_FIFO, "
        "sorted(os.sched_getaffinity(0))]))")
    import json
    settings, fifo, cpus = json.loads(out)
    assert set(settings) == {"sched", "affinity", "mlockall", "timer_slack"}
    assert settings["sched"] == "SCHED_FIFO 10" if fifo else settings["sched"].startswith("refused: SCHED_FIFO 10")
    assert settings["affinity"] == "cpu 0" and cpus == [0]
    assert settings["mlockall"] == "on" or settings["mlockall"].startswith("refused")
    assert apply_realtime_settings(0, -1, False)["sched"] == "off"  # nothing asked, nothing done


def test_raise_process_threads_of_another_process():
    child = subprocess.Popen([sys.executable, "-c", "import threading, time\n"
                              "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
                              "time.sleep(30)"])
    try:
        time.sleep(0.3)
        text = raise_process_threads(5, child.pid)
        tids = os.listdir(f"/proc/{child.pid}/task")
        policies = {os.sched_getscheduler(int(t)) for t in tids}
        if "refused" in text:  # no CAP_SYS_NICE: said so, nothing changed
            assert policies == {os.SCHED_OTHER}
        else:
            assert text == f"SCHED_FIFO 5: {len(tids)} threads" and policies == {os.SCHED_FIFO}
    finally:
        child.kill()
        child.wait()
    assert raise_process_threads(5, 2 ** 22 + 7).startswith("refused")  # no such process


def test_can_rate_beyond_the_bus_is_refused_before_anything_starts(tmp_path):
    from hhbus_common.errors import ArgumentError
    from hhbus_bringup.launcher import RunConfig, validate
    with pytest.raises(ArgumentError, match=r"argument --rate: over CAN .*500 Hz.*6 frames.*at most 463 Hz"):
        validate(RunConfig(plant="can", rate_hz=500.0, out=str(tmp_path / "run")))
    validate(RunConfig(plant="can", rate_hz=460.0, cycle="square", duration_s=1.0))  # within the bus
    assert not (tmp_path / "run").exists()


def test_realtime_runs_composed_by_default():
    from hhbus_bringup.launcher import RunConfig, process_form, validate
    validate(RunConfig(mode="realtime", processes="composed", cycle="square", duration_s=1.0))
    assert process_form(RunConfig(mode="realtime")) == "composed"
    assert process_form(RunConfig(mode="realtime", without=("driver",))) == "separate"
