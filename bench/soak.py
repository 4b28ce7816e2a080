"""Soak (issue 30): ten back-to-back bogota_urban cycles in lockstep, and 10 min of realtime at 100 Hz.

    tools/env.sh python bench/soak.py [--repeat 10] [--realtime-s 600] [--skip-lockstep] [--skip-realtime]
                                      [--out bench/results/soak.json]

1. lockstep: the cycle `bogota_urban` repeated --repeat times back to back (a CSV of the repeats,
   about 8,200 s simulated for ten), the default graph (composed, dynamic plant) at 100 Hz. While it
   runs, the resident memory (VmRSS, /proc/<pid>/status) of every process of the run (pids.json) is
   sampled every 2 s. Reported: RSS at the end of the first cycle (after the warm-up) and at the end,
   the growth between them (target < 5 %), the peak; the bag complete (metadata.yaml written, not
   recovered) and the counts: every topic's count in the bag equals what its publisher sent, and the
   plant's states are one per step (steps + 1, state 0 included);
2. realtime: --realtime-s of the same repeated cycle at 100 Hz (the default realtime graph, the watchdog
   at --stale-periods), with the
   same RSS sampling and the plant's timing statistics (missed deadlines, late commands, period error,
   command latency), the load average and the steal time over the run.
Prints a line per phase and the JSON last (and into --out).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from realtime import LoadSampler, cpu_times, steal_pct  # noqa: E402  (bench/realtime.py)


def repeated_cycle_csv(name: str, repeat: int, path: Path) -> float:
    """`name` repeated `repeat` times back to back as a cycle CSV (the 1 Hz source samples; each
    repeat starts where the last ended); returns the duration."""
    from hhbus_driver.cycles import load_cycle
    c = load_cycle(name)
    t, v, g = c.time, c.speed, c.grade
    period = float(t[-1] - t[0]) + float(c.dt)
    lines = ["time_s,speed_mps,grade_rad"]
    for r in range(repeat):
        for ti, vi, gi in zip(t, v, g):
            lines.append(f"{r * period + float(ti - t[0]):.6f},{float(vi):.9g},{float(gi):.9g}")
    path.write_text("\n".join(lines) + "\n")
    return repeat * period


class RssSampler(threading.Thread):
    """VmRSS (bytes) of every process of a run, from its pids.json, every `period` s."""

    def __init__(self, out_dir: Path, period: float = 2.0):
        super().__init__(daemon=True)
        self.out_dir, self.period = out_dir, period
        self.samples: list[tuple[float, dict[str, int]]] = []
        self._halt = threading.Event()
        self.pids: dict[int, str] = {}

    def _pids(self):
        if self.pids:
            return self.pids
        for pj in self.out_dir.parent.glob(f".{self.out_dir.name}.tmp-*/pids.json"):
            try:
                data = json.loads(pj.read_text())
            except ValueError:
                continue
            by_pid: dict[int, list[str]] = {}
            for name, pid in data.items():
                if name != "ros_domain_id":
                    by_pid.setdefault(int(pid), []).append(name)
            self.pids = {pid: "+".join(sorted(names)) for pid, names in by_pid.items()}
        return self.pids

    def run(self):
        t0 = time.monotonic()
        while not self._halt.wait(self.period):
            rss = {}
            for pid, name in self._pids().items():
                try:
                    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                        if line.startswith("VmRSS:"):
                            rss[name] = int(line.split()[1]) * 1024
                except OSError:
                    pass
            if rss:
                self.samples.append((time.monotonic() - t0, rss))

    def stop(self):
        self._halt.set()
        self.join()

    def report(self, warm_fraction: float) -> dict:
        """RSS per process at the first sample after `warm_fraction` of the samples, at the last, the peak."""
        if not self.samples:
            return {}
        names = sorted({n for _t, r in self.samples for n in r})
        warm_i = min(len(self.samples) - 1, int(len(self.samples) * warm_fraction))
        out = {}
        for n in names:
            series = [r[n] for _t, r in self.samples if n in r]
            warm = self.samples[warm_i][1].get(n, series[0])
            end = series[-1]
            out[n] = {"warm_mb": warm / 1e6, "end_mb": end / 1e6, "peak_mb": max(series) / 1e6,
                      "growth_pct": 100.0 * (end - warm) / warm}
        return out


def run_phase(label: str, cfg_kwargs: dict, out: Path, warm_fraction: float) -> dict:
    from hhbus_bringup.bag import topic_counts
    from hhbus_bringup.launcher import RunConfig, launch

    rss = RssSampler(out)
    load = LoadSampler()
    rss.start()
    load.start()
    cpu0 = cpu_times()
    t0 = time.monotonic()
    r = launch(RunConfig(out=str(out), progress=False, plots=False, **cfg_kwargs))
    wall = time.monotonic() - t0
    rss.stop()
    row = {"phase": label, "code": r.code, "message": r.message.splitlines()[0] if r.message else "",
           "wall_s": wall, "load_mean": load.stop(), "steal_pct": steal_pct(cpu0, cpu_times()),
           "rss": rss.report(warm_fraction)}
    s = r.summary or {}
    row.update({k: s.get(k) for k in ("duration_s", "steps", "real_time_factor", "messages_recorded",
                                      "bag_recovered", "missed_deadlines", "late_commands",
                                      "period_error_p50_ms", "period_error_p99_ms", "period_error_max_ms",
                                      "command_latency_p50_ms", "command_latency_p99_ms",
                                      "command_latency_max_ms", "realtime_settings")})
    bag = out / "bag"
    row["bag_complete"] = (bag / "metadata.yaml").is_file() and not s.get("bag_recovered")
    counts = topic_counts(bag) if bag.is_dir() else {}
    sent: dict[str, int] = {}
    for stats in (out / "logs").glob("*.stats.json"):  # the recorder's own /diagnostics included
        for topic, n in json.loads(stats.read_text()).get("sent", {}).items():
            sent[topic] = sent.get(topic, 0) + n
    row["counts"] = counts
    row["counts_equal_sent"] = all(counts.get(t, 0) == n for t, n in sent.items() if n)
    steps = int(s.get("steps") or 0)
    states = counts.get("/hhbus/plant/state", 0)
    row["states_minus_steps"] = states - steps  # 1: state 0 .. state N (+ any start-up resend of state 0)
    row["commands_minus_steps"] = {t: counts.get(t, 0) - steps for t in ("/hhbus/driver/command", "/hhbus/hst/command")}
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--realtime-s", type=float, default=600.0)
    ap.add_argument("--stale-periods", type=float, default=2.0, help="realtime: the watchdog (default 2)")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="hhbus-soak-"))
    csv = tmp / f"bogota_urban_x{args.repeat}.csv"
    duration = repeated_cycle_csv("bogota_urban", args.repeat, csv)
    print(f"soak: bogota_urban x {args.repeat} = {duration:.0f} s simulated ({csv}); "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    result = {"repeat": args.repeat, "simulated_s": duration, "phases": []}
    if not args.skip_lockstep:
        # warm-up: the first cycle of ten (RSS after it, against the end)
        row = run_phase("lockstep", {"cycle": str(csv)}, tmp / "lockstep", 1.0 / args.repeat)
        result["phases"].append(row)
        print(json.dumps(row), flush=True)
    if not args.skip_realtime:
        row = run_phase("realtime_100hz", {"cycle": str(csv), "mode": "realtime", "rate_hz": 100.0,
                                           "duration_s": args.realtime_s, "stale_periods": args.stale_periods},
                        tmp / "realtime", 0.1)
        row["stale_periods"] = args.stale_periods
        result["phases"].append(row)
        print(json.dumps(row), flush=True)
    for row in result["phases"]:
        growth = {n: f"{v['growth_pct']:+.2f} %" for n, v in row["rss"].items()}
        print(f"{row['phase']}: exit {row['code']} ({row['message'][:100]}), {row['duration_s']} s simulated in "
              f"{row['wall_s']:.0f} s, steps {row['steps']}, bag complete {row['bag_complete']}, counts equal sent "
              f"{row['counts_equal_sent']}, states - steps {row['states_minus_steps']}, RSS growth after warm-up "
              f"{growth}; load {row['load_mean']:.2f}, steal {row['steal_pct']:.1f} %")
    if args.out:
        from hhbus_common.files import write_json_atomic
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
