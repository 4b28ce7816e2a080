"""The node graph in realtime mode for a few seconds: wall-clock stepping, timing statistics on
/diagnostics, every published message in the bag."""
from __future__ import annotations

import shutil
import warnings

import pytest

from graph_support import hhbus_run, read_json, requires_ros, sent_counts

pytestmark = requires_ros


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("realtime") / "run"
    args = ("--cycle", "square", "--duration", "3", "--mode", "realtime", "--rate", "100", "--no-plots")
    proc = hhbus_run(out, *args)
    if proc.returncode != 0 and "killed by SIGSEGV" in proc.stderr and "cycle finished" in proc.stderr:
        # once in many runs the composed graph died at its teardown, the cycle run and recorded: said
        # (the log now carries faulthandler's stacks) and run once more; any other failure fails here
        warnings.warn(f"realtime run crashed at its teardown, run again:\n{proc.stderr[-3000:]}")
        shutil.rmtree(out, ignore_errors=True)
        proc = hhbus_run(out, *args)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return out


def test_realtime_bag_and_counts(run_dir):
    from hhbus_bringup.bag import read_messages, topic_counts
    counts = topic_counts(run_dir / "bag")
    assert counts == sent_counts(run_dir)
    assert "/clock" not in counts or counts["/clock"] == 0  # no /clock in realtime
    # the plant steps until the reference flagged `finished`: one state per period
    n = 301
    assert n <= counts["/hhbus/plant/state"] <= n + 5
    steps = [int(m.step) for _t, _ts, m in read_messages(run_dir / "bag", ["/hhbus/plant/state"])]
    # state 0 may be published again while the plant waits for the first commands (the resend
    # of docs/plant_contract.md); apart from that, one state per step, in order
    unique = [s for i, s in enumerate(steps) if i == 0 or s != steps[i - 1]]
    assert unique == list(range(len(unique)))
    assert all(s == 0 for i, s in enumerate(steps) if i > 0 and s == steps[i - 1])


def test_realtime_timing_statistics_reported(run_dir):
    from hhbus_bringup.run_summary import plant_diagnostics
    s = read_json(run_dir / "summary.json")
    assert s["mode"] == "realtime"
    for key in ("period_error_p50_ms", "period_error_p99_ms", "missed_deadlines", "late_commands",
                "command_latency_p50_ms", "command_latency_p99_ms", "command_latency_max_ms"):
        assert s[key] is not None and s[key] >= 0, key
    assert s["command_latency_p50_ms"] <= s["command_latency_p99_ms"] <= s["command_latency_max_ms"]
    assert "period_thread.sched" in s["realtime_settings"]  # what the OS granted, or refused
    values = plant_diagnostics(run_dir / "bag")["values"]
    assert float(values["period_error_p99_ms"]) == pytest.approx(s["period_error_p99_ms"])
    # the first rt_warmup_s (0.5 s: 50 steps) go at the pace of the answers, then the period ticks
    assert int(values["warmup_steps"]) == 50
    assert int(values["ticks"]) + int(values["warmup_steps"]) >= 300
