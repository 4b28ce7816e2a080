"""Realtime at the rate of a HIL rig (issue 29; issue 30's "graph under load"): per rate and process form.

    tools/env.sh python bench/realtime.py [--rates 100,250,500,1000,2000] [--forms composed,separate]
                                          [--duration 20] [--cycle sort1] [--hog 0|1|2] [--out F.json]

For every rate (Hz) and process form (`composed`: the nodes in one process; `separate`: a process per
node) one `./hhbus run --mode realtime` (hhbus_bringup.launcher.launch, dynamic plant, no plots) of
--duration s, and from its summary.json (the plant's own statistics, hhbus_plant.plant_node.Realtime):

- missed deadlines (periods the plant did not step on time: skipped ticks + overruns),
- late commands (a period stepped with a command older than the state it answers) and whether the
  run ended in the safe state (stale commands: `stale_periods` periods old; the run then fails),
- period error p50/p99/max (the tick's lateness against its grid, monotonic clock),
- command latency p50/p99/max: from the publication of state k (its stamp) until both commands
  answering it (driver k and hst k) have reached the plant: the loop's round trip,
- the 1-minute load average before and after, and the mean over the run (sampled every second),
- the steal time over the run (/proc/stat: the share of the CPUs' time the hypervisor gave to other
  guests; on a virtual machine a stall no guest setting removes),
- first, per rate, the floor of the machine: the same period loop (hhbus_common.realtime, SCHED_FIFO
  where allowed) with no ROS and no work, for the same duration (`processes: no_ros`).

`--hog N`: N CPU hogs (busy loops, one pinned to each of cores 0..N-1) run during every run: the graph
under load (issue 30). Prints one line per run and the table, the JSON last (and into --out).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

KEYS = ("missed_deadlines", "late_commands", "overruns", "period_error_p50_ms", "period_error_p99_ms",
        "period_error_max_ms", "command_latency_p50_ms", "command_latency_p99_ms", "command_latency_max_ms",
        "work_p99_ms")


class LoadSampler(threading.Thread):
    """The 1-minute load average every second while a run goes."""

    def __init__(self):
        super().__init__(daemon=True)
        self.samples: list[float] = []
        self._halt = threading.Event()

    def run(self):
        while not self._halt.wait(1.0):
            self.samples.append(os.getloadavg()[0])

    def stop(self) -> float:
        self._halt.set()
        self.join()
        return sum(self.samples) / len(self.samples) if self.samples else os.getloadavg()[0]


def start_hogs(n: int) -> list[subprocess.Popen]:
    """n busy loops, hog i pinned to core i (a CPU hog on each of n cores)."""
    hogs = []
    for i in range(n):
        core = i % (os.cpu_count() or 1)
        hogs.append(subprocess.Popen([sys.executable, "-c",
                                      f"import os; os.sched_setaffinity(0, {{{core}}})\nwhile True: pass"]))
    return hogs


def cpu_times() -> list[int]:
    with open("/proc/stat") as f:
        return [int(x) for x in f.readline().split()[1:9]]  # user nice system idle iowait irq softirq steal


def steal_pct(before: list[int], after: list[int]) -> float:
    d = [b - a for a, b in zip(before, after)]
    return 100.0 * d[7] / max(1, sum(d))


def floor_loop(rate: float, duration: float, priority: int = 80) -> dict:
    """The period loop alone (no ROS, no work): what the OS and the hypervisor give a thread."""
    from hhbus_common.realtime import Histogram, apply_realtime_settings, wait_until
    import threading as th
    out: dict = {}

    def body():
        settings = apply_realtime_settings(priority, -1, False)
        dt, h, missed, i = 1.0 / rate, Histogram(), 0, 0
        t0 = time.monotonic()
        n = int(duration * rate)
        while i < n:
            i += 1
            deadline = t0 + i * dt
            err = wait_until(deadline, 150e-6) - deadline
            if err > dt:
                skipped = int(err // dt)
                missed += skipped
                i += skipped
                err -= skipped * dt
            h.add(err)
        out.update({"missed_deadlines": missed, "period_error_p50_ms": h.percentile(50) * 1e3,
                    "period_error_p99_ms": h.percentile(99) * 1e3, "period_error_max_ms": h.max * 1e3,
                    "realtime_settings": ", ".join(f"{k} {v}" for k, v in settings.items())})
    t = th.Thread(target=body)
    t.start()
    t.join()
    return out


def run_one(rate: float, form: str, duration: float, cycle: str, tmp: Path, stale_periods: float = 2.0) -> dict:
    from hhbus_common.errors import HhbusError
    from hhbus_bringup.launcher import RunConfig, launch

    row = {"rate_hz": rate, "processes": form, "load_before": os.getloadavg()[0]}
    sampler = LoadSampler()
    sampler.start()
    t0 = time.monotonic()
    cpu0 = cpu_times()
    if form == "no_ros":
        row.update(floor_loop(rate, duration))
        row.update({"result": "completed", "load_mean": sampler.stop(), "load_after": os.getloadavg()[0],
                    "steal_pct": steal_pct(cpu0, cpu_times()), "duration_s": duration})
        return row
    try:
        r = launch(RunConfig(cycle=cycle, mode="realtime", rate_hz=rate, processes=form, duration_s=duration,
                             stale_periods=stale_periods,
                             out=str(tmp / f"{form}-{rate:g}-{len(list(tmp.iterdir()))}"), progress=False, plots=False, plant_model="dynamic"))
    except HhbusError as exc:
        sampler.stop()
        row.update({"result": f"refused: {exc}"})
        return row
    row["load_mean"] = sampler.stop()
    row["steal_pct"] = steal_pct(cpu0, cpu_times())
    row["load_after"] = os.getloadavg()[0]
    row["wall_s"] = time.monotonic() - t0
    s = r.summary or {}
    row["result"] = "completed" if r.code == 0 else f"failed at {s.get('duration_s', 0):.2f} s: " + \
        r.message.splitlines()[0][:160]
    row["duration_s"] = s.get("duration_s")
    for key in KEYS:
        row[key] = s.get(key)
    row["realtime_settings"] = s.get("realtime_settings")
    return row


def _f(x, fmt="{:.3f}"):
    return "-" if x is None else fmt.format(x)


def table(rows: list[dict]) -> str:
    lines = ["| rate | processes | result | missed | late cmds | period err p50/p99/max ms | "
             "cmd latency p50/p99/max ms | load (mean) | steal |",
             "| ---: | --- | --- | ---: | ---: | --- | --- | ---: | ---: |"]
    for r in rows:
        lines.append(
            f"| {r['rate_hz']:g} Hz | {r['processes']} | {r['result']} | {_f(r.get('missed_deadlines'), '{:.0f}')} | "
            f"{_f(r.get('late_commands'), '{:.0f}')} | {_f(r.get('period_error_p50_ms'))} / "
            f"{_f(r.get('period_error_p99_ms'))} / {_f(r.get('period_error_max_ms'))} | "
            f"{_f(r.get('command_latency_p50_ms'))} / {_f(r.get('command_latency_p99_ms'))} / "
            f"{_f(r.get('command_latency_max_ms'))} | {_f(r.get('load_mean'), '{:.2f}')} | "
            f"{_f(r.get('steal_pct'), '{:.1f} %')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="100,250,500,1000,2000")
    ap.add_argument("--forms", default="no_ros,composed,separate",
                    help="no_ros (the bare period loop: the machine's floor), composed, separate")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--hog", type=int, default=0, help="CPU hogs, one pinned to each of cores 0..N-1")
    ap.add_argument("--stale-periods", type=float, default=2.0, help="the watchdog (default 2, the run's default)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    rates = [float(x) for x in args.rates.split(",") if x]
    forms = [x for x in args.forms.split(",") if x]
    tmp = Path(tempfile.mkdtemp(prefix="hhbus-bench-realtime-"))
    hogs = start_hogs(args.hog)
    rows = []
    try:
        for form in forms:
            for rate in rates:
                row = run_one(rate, form, args.duration, args.cycle, tmp, args.stale_periods)
                row["hogs"] = args.hog
                row["stale_periods"] = args.stale_periods
                rows.append(row)
                print(json.dumps(row), flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    print(f"\nrealtime bench, {args.cycle} {args.duration:g} s per run, {args.hog} CPU hog(s), "
          f"{os.cpu_count()} cores:")
    print(table(rows))
    result = {"cycle": args.cycle, "duration_s": args.duration, "hogs": args.hog,
              "stale_periods": args.stale_periods, "rows": rows}
    if args.out:
        from hhbus_common.files import write_json_atomic
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
