"""Benchmark of the node graph (issues 6 and 15): each figure beside its target, measured in one run.

    tools/env.sh python bench/graph.py [--quick] [--cycle sort1] [--lockstep-s 60] [--realtime-s 65]
                                       [--skeleton-steps 3000] [--out bench/results/graph.json]

1. `skeleton_rtf`: bench/graph_skeleton.py, the graph's topology with callbacks that only answer,
   per process form (separate and composed, each with and without /clock subscriptions, and raw:
   callbacks on the CDR bytes, as the nodes handle their messages), with the
   CPU per step of its processes (`skeleton_cpu_us_per_step`: on a loaded machine the figure that
   does not depend on the load);
2. lockstep at 100 Hz, the full graph on the default (dynamic) plant over the first --lockstep-s
   seconds of --cycle: `lockstep_rtf_by_processes` {composed, separate}, the default form also with
   the SingleThreadedExecutor (`lockstep_rtf_by_executor`); `lockstep_rtf` is the default form's
   (composed, EventsExecutor); each against the skeleton of its topology (/clock subscriptions, as
   hhbus_bringup.graph_parameters.uses_sim_time says, else the raw skeleton):
   `lockstep_rtf_of_skeleton` (target >= 80 %), `lockstep_rtf_of_objects_skeleton` (against the
   skeleton whose callbacks take rclpy message objects, the yardstick before the nodes went raw) and
   `lockstep_skeleton_cpu_share` (the skeleton's CPU per step / the graph's);
   `deliveries_per_step` (summary.json's messages_per_topic x the graph's subscriptions per topic,
   hhbus_bringup.graph_parameters.subscriber_count, the launcher's probe included) with the /clock share;
   `cpu_us_per_step` per process (utime + stime from /proc/<pid>/stat of the pids in the run's
   pids.json, sampled every 50 ms, between the first step and the last);
3. the live view: the default form with `--live` (the recorder's websocket server, no client),
   the extra wall time per recorded message against the run without it;
4. `inprocess_us_per_step`: hhbus_analysis.simulation's closed loop on the same cycle, per plant
   model (target 10 us); `inprocess_rtf` is the default model's;
5. `batch_scenario_steps_per_s`: hhbus_analysis.batch.run_batch over the same scenarios with one
   and with two workers (target: scales with the workers);
6. `cold_start_s`: `./hhbus run` as a command, from its start to the first step (summary.json's
   launch_unix_s + first_step_wall_s; target <= 5 s), the second of two commands (the first may run
   the setup: `cold_start_first_command_s`);
7. realtime at 100 Hz on the dynamic plant over --realtime-s seconds: missed deadlines (target 0),
   p50/p99 period error (the plant's /diagnostics as recorded), with the load average beside it.
`--quick`: short runs of everything (about two minutes here); the suite does not run it (too long).
Writes the JSON (default bench/results/graph.json, graph_quick.json with --quick); on stdout too.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.2f}/{five:.2f} (1/5 min, {os.cpu_count()} cores)"


class CpuSampler(threading.Thread):
    """utime + stime (s) of each process of a run, every `period` s, from /proc/<pid>/stat once the
    launcher has written pids.json into the run's working directory."""

    def __init__(self, pids_json: Path, period: float = 0.05):
        super().__init__(daemon=True)
        self.pids_json, self.period = pids_json, period
        self.samples: list[tuple[float, dict]] = []  # (monotonic, {name: cpu_s})
        self.names: dict[int, str] = {}
        self._halt = threading.Event()

    def run(self):
        while not self._halt.is_set():
            if not self.names and self.pids_json.is_file():
                try:
                    data = json.loads(self.pids_json.read_text())
                except ValueError:
                    data = {}
                by_pid: dict[int, list[str]] = {}
                for name, pid in data.items():
                    if name != "ros_domain_id":
                        by_pid.setdefault(int(pid), []).append(name)
                self.names = {pid: ("graph" if len(names) > 1 else names[0]) for pid, names in by_pid.items()}
            if self.names:
                now, cpu = time.monotonic(), {}
                for pid, name in self.names.items():
                    try:
                        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                        cpu[name] = (int(fields[11]) + int(fields[12])) / CLK_TCK
                    except (OSError, IndexError, ValueError):
                        pass
                if cpu:
                    self.samples.append((now, cpu))
            self._halt.wait(self.period)

    def stop(self):
        self._halt.set()
        self.join()

    def between(self, t0: float, t1: float) -> dict:
        """CPU seconds of each process from the last sample before t0 to the last sample before t1."""
        def at(t):
            before = [s for s in self.samples if s[0] <= t]
            return before[-1][1] if before else (self.samples[0][1] if self.samples else {})
        a, b = at(t0), at(t1)
        return {name: b[name] - a.get(name, 0.0) for name in b}


def lockstep(cfg_kwargs: dict, tmp: Path, label: str) -> dict:
    """One launcher run (in this process) with its CPU per process sampled; the summary plus
    cpu_us_per_step and the deliveries per step."""
    from hhbus_bringup.graph_parameters import NODES, subscriber_count
    from hhbus_bringup.launcher import RunConfig, launch
    from hhbus_node_shell.topics import TOPIC_KEYS

    out = tmp / label
    sampler = CpuSampler(out.with_name(f".{out.name}.tmp-{os.getpid()}") / "pids.json")
    sampler.start()
    t0 = time.monotonic()
    try:
        r = launch(RunConfig(mode="lockstep", rate_hz=100.0, out=str(out), progress=False, plots=False, **cfg_kwargs))
    finally:
        sampler.stop()
    if r.code != 0:
        raise RuntimeError(f"lockstep run {label} failed: {r.message}")
    s = r.summary
    steps = s["steps"]
    stepping_wall = s["duration_s"] / s["real_time_factor"]
    first = t0 + (s.get("first_step_wall_s") or 0.0)
    cpu = sampler.between(first, first + stepping_wall)
    nodes = set(NODES) - set(cfg_kwargs.get("without", ()))
    per_topic = {t: n * subscriber_count(TOPIC_KEYS[t], nodes, "lockstep", True)
                 for t, n in s["messages_per_topic"].items() if t in TOPIC_KEYS}
    total = sum(per_topic.values())
    return {"rtf": s["real_time_factor"], "steps": steps, "steps_per_s": steps / stepping_wall,
            "stepping_wall_s": stepping_wall, "messages_recorded": s["messages_recorded"],
            "cpu_us_per_step": {k: 1e6 * v / steps for k, v in sorted(cpu.items())},
            "deliveries_per_step": total / steps, "clock_deliveries_share": per_topic.get("/clock", 0) / total,
            "first_step_wall_s": s.get("first_step_wall_s")}


def cold_start(tmp: Path, cycle: str) -> tuple[float, float]:
    """`./hhbus run` as a command: its start to the first step, and launch() to the first step
    (summary.json's own timestamps)."""
    out = tmp / "cold"
    started = time.time()
    res = subprocess.run([str(ROOT / "hhbus"), "run", "--cycle", cycle, "--duration", "5", "--no-plots", "--quiet",
                          "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(f"./hhbus run failed: {res.stderr.strip().splitlines()[-1:]}")
    s = json.loads((out / "summary.json").read_text())
    return s["launch_unix_s"] + s["first_step_wall_s"] - started, s["first_step_wall_s"]


def inprocess(cycle, plant_model: str) -> dict:
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_plant.params import load_parameters

    params = with_plant_model(load_parameters(), plant_model)
    res = run_closed_loop(cycle, "fuzzy", params, dt=0.01)
    steps = len(res.states) - 1
    return {"us_per_step": 1e6 * res.wall_time / steps, "rtf": res.real_time_factor, "steps": steps}


def batch_rate(cycle_csv: str, scenarios_n: int) -> dict:
    from hhbus_analysis import batch
    from hhbus_analysis.variants import DRIVE_VARIANTS

    variants = DRIVE_VARIANTS[:4]  # fixed, ideal, fuzzy, pi (the registry of variants' order)
    scenarios = [batch.scenario(cycle_csv, variants[i % len(variants)], seed=i) for i in range(scenarios_n)]
    out, cpu = {}, {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        results = batch.run_batch(scenarios, workers=workers)
        out[workers] = batch.steps_per_second(results, time.perf_counter() - t0)
        cpu[workers] = 1e6 * sum(r["cpu_s"] for r in results) / sum(r["steps"] for r in results)  # inside the runs
    return out, cpu


def _cycle_csv(name: str, duration_s: float, tmp: Path) -> tuple[object, str]:
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import DrivingCycle, load_cycle, write_cycle_csv

    c = truncate_cycle(load_cycle(name, dt=0.01), duration_s)
    path = tmp / f"{name}_{duration_s:g}s.csv"
    write_cycle_csv(DrivingCycle.from_speed(c.name, f"first {duration_s:g} s of {name}", c.speed, c.dt), path)
    return c, str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short runs of everything")
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--strategy", default="fuzzy")
    ap.add_argument("--lockstep-s", type=float, default=None, help="lockstep seconds of the cycle (60; quick 15)")
    ap.add_argument("--realtime-s", type=float, default=None, help="realtime seconds (65; quick 10)")
    ap.add_argument("--skeleton-steps", type=int, default=None, help="skeleton steps per form (3000; quick 600)")
    ap.add_argument("--batch-scenarios", type=int, default=None, help="scenarios of the batch (8; quick 4)")
    ap.add_argument("--stale-periods", type=float, default=2.0, help="realtime watchdog (default 2 periods)")
    ap.add_argument("--out", type=Path, default=None,
                    help="the JSON (default bench/results/graph.json; with --quick graph_quick.json)")
    args = ap.parse_args(argv)
    q = args.quick
    args.out = args.out or ROOT / "bench" / "results" / ("graph_quick.json" if q else "graph.json")
    lockstep_s = args.lockstep_s or (15.0 if q else 60.0)
    realtime_s = args.realtime_s or (10.0 if q else 65.0)
    skeleton_steps = args.skeleton_steps or (600 if q else 3000)
    batch_n = args.batch_scenarios or (4 if q else 8)

    import graph_skeleton

    tmp = Path(tempfile.mkdtemp(prefix="hhbus-bench-"))
    results: dict = {"quick": q, "cycle": args.cycle, "lockstep_s": lockstep_s, "cores": os.cpu_count(),
                     "load_average_start": list(os.getloadavg())}
    print(f"bench/graph.py: {args.cycle}, lockstep {lockstep_s:g} s, realtime {realtime_s:g} s; {_load()}")

    # 1. the skeleton, per process form
    skeleton = {}
    for form in graph_skeleton.FORMS:
        r = graph_skeleton.run_skeleton(form, skeleton_steps)
        skeleton[form] = r
        print(f"skeleton {form:18s}: RTF {r['rtf']:5.1f}x ({r['steps_per_s']:5.0f} steps/s), "
              f"{r['deliveries_per_step']:.1f} deliveries/step, {100 * r['clock_deliveries_share']:.0f} % /clock, "
              f"CPU {r['cpu_us_per_step']:.0f} us/step")
    results["skeleton_rtf"] = {f: r["rtf"] for f, r in skeleton.items()}
    results["skeleton_deliveries_per_step"] = {f: r["deliveries_per_step"] for f, r in skeleton.items()}
    results["skeleton_cpu_us_per_step"] = {f: r["cpu_us_per_step"] for f, r in skeleton.items()}

    # 2. the real graph, per process form (and the default form per executor)
    base = dict(cycle=args.cycle, strategy=args.strategy, duration_s=lockstep_s, plant_model="dynamic")
    runs = {"composed": lockstep({**base, "processes": "composed"}, tmp, "composed"),
            "separate": lockstep({**base, "processes": "separate"}, tmp, "separate")}
    by_executor = {"events": runs["composed"]["rtf"]}
    if not q:
        by_executor["single"] = lockstep({**base, "processes": "composed", "executor": "single"}, tmp,
                                         "composed-single")["rtf"]
    # each form against the skeleton of its topology: with /clock subscriptions if the graph's nodes use sim time
    from hhbus_bringup.graph_parameters import uses_sim_time

    # the nodes handle their messages as CDR bytes (hhbus_node_shell.cdr.SampleCodec): the raw skeleton
    # is their topology's floor; the skeleton with rclpy message objects is printed beside it
    clock = "_clock" if uses_sim_time("driver", "lockstep") else "_raw"
    skeleton_of = {"composed": "composed" + ("" if clock == "_clock" else clock), "separate": "separate" + clock}
    objects_of = {"composed": "composed" + ("" if clock == "_clock" else "_no_clock"),
                  "separate": "separate" + ("_clock" if clock == "_clock" else "_no_clock")}
    for form, r in runs.items():
        sk = skeleton[skeleton_of[form]]
        share = r["rtf"] / sk["rtf"]
        r["rtf_of_objects_skeleton"] = r["rtf"] / skeleton[objects_of[form]]["rtf"]
        cpu_total = sum(r["cpu_us_per_step"].values())
        r.update(rtf_of_skeleton=share, skeleton=skeleton_of[form], cpu_of_skeleton=sk["cpu_us_per_step"] / cpu_total)
        cpu = ", ".join(f"{k} {v:.0f}" for k, v in r["cpu_us_per_step"].items())
        print(f"lockstep {form:9s} 100 Hz, {lockstep_s:g} s of {args.cycle}, dynamic plant: RTF {r['rtf']:5.1f}x "
              f"(target >= 20x; {100 * share:.0f} % of skeleton {skeleton_of[form]}'s rate, target >= 80 %; "
              f"{100 * r['rtf_of_objects_skeleton']:.0f} % of {objects_of[form]}'s); "
              f"{r['deliveries_per_step']:.1f} deliveries/step ({100 * r['clock_deliveries_share']:.0f} % /clock); "
              f"CPU us/step: {cpu} (total {cpu_total:.0f}; the skeleton's {sk['cpu_us_per_step']:.0f} is "
              f"{100 * r['cpu_of_skeleton']:.0f} % of it)")
    if "single" in by_executor:
        print(f"lockstep composed, SingleThreadedExecutor: RTF {by_executor['single']:.1f}x (EventsExecutor "
              f"{by_executor['events']:.1f}x)")
    results.update({
        "lockstep_executor": "events", "lockstep_rtf": runs["composed"]["rtf"], "lockstep_rtf_by_executor": by_executor,
        "lockstep_rtf_by_processes": {f: r["rtf"] for f, r in runs.items()},
        "lockstep_rtf_of_skeleton": {f: r["rtf_of_skeleton"] for f, r in runs.items()},
        "lockstep_rtf_of_objects_skeleton": {f: r["rtf_of_objects_skeleton"] for f, r in runs.items()},
        "lockstep_skeleton_form": {f: r["skeleton"] for f, r in runs.items()},
        "lockstep_skeleton_cpu_share": {f: r["cpu_of_skeleton"] for f, r in runs.items()},
        "deliveries_per_step": {f: {"total": r["deliveries_per_step"], "clock_share": r["clock_deliveries_share"]}
                                for f, r in runs.items()},
        "cpu_us_per_step": {f: r["cpu_us_per_step"] for f, r in runs.items()},
    })

    # 3. the live view's cost: alternating runs without and with it (the fastest of each counts)
    repeats = 1 if q else 2
    plain_walls = [runs["composed"]["stepping_wall_s"]]
    live_runs = []
    for i in range(repeats):
        live_runs.append(lockstep({**base, "processes": "composed", "node_params": {"recorder": {"live_port": 0}}},
                                  tmp, f"live-{i}"))
        if i + 1 < repeats:
            plain_walls.append(lockstep({**base, "processes": "composed"}, tmp, f"plain-{i}")["stepping_wall_s"])
    live = min(live_runs, key=lambda r: r["stepping_wall_s"])
    extra_us = 1e6 * (live["stepping_wall_s"] - min(plain_walls)) / live["messages_recorded"]
    results["live_view_us_per_message"] = extra_us
    results["lockstep_rtf_live"] = live["rtf"]
    print(f"live view (--live, no client; best of {repeats}): RTF {live['rtf']:.1f}x against "
          f"{lockstep_s / min(plain_walls):.1f}x without: {extra_us:+.1f} us per recorded message (target: small)")

    # 4. the in-process loop per plant model, on the same cycle
    cycle, cycle_csv = _cycle_csv(args.cycle, lockstep_s, tmp)
    per_model = {m: inprocess(cycle, m) for m in ("dynamic", "quasi_static")}
    results["inprocess_us_per_step"] = {m: r["us_per_step"] for m, r in per_model.items()}
    results["inprocess_rtf"] = per_model["dynamic"]["rtf"]
    results["inprocess_rtf_by_plant_model"] = {m: r["rtf"] for m, r in per_model.items()}
    for m, r in per_model.items():
        print(f"in-process loop, {m:12s} plant: {r['us_per_step']:6.0f} us/step (target 10 us), RTF {r['rtf']:.0f}x "
              f"(target >= 1000x)")

    # 5. the batch entry point
    batch_s = 20.0 if q else 120.0  # each scenario long enough that the pool's start (~1-2 s) is not the figure
    _c, batch_csv = _cycle_csv(args.cycle, batch_s, tmp)
    rate, cpu = batch_rate(batch_csv, batch_n)
    results["batch_scenario_steps_per_s"] = {str(w): v for w, v in rate.items()}
    results["batch_cpu_us_per_step"] = {str(w): v for w, v in cpu.items()}
    results["batch_speedup_2_workers"] = rate[2] / rate[1]
    print(f"batch, {batch_n} scenarios of {batch_s:g} s: {rate[1]:.0f} steps/s with 1 worker, {rate[2]:.0f} with 2 "
          f"(x{rate[2] / rate[1]:.2f}, the pool's start included; target: scales with the workers, 2 cores); "
          f"CPU inside the runs {cpu[1]:.0f} / {cpu[2]:.0f} us per step (1 / 2 workers); {_load()}")

    # 6. cold start
    # the first command may run the setup (./hhbus does when a source changed); the second is a warm checkout's
    results["cold_start_first_command_s"], _ = cold_start(tmp / "first", args.cycle)
    results["cold_start_s"], results["cold_start_launch_to_first_step_s"] = cold_start(tmp, args.cycle)
    print(f"cold start: ./hhbus run to the first step {results['cold_start_s']:.2f} s (target <= 5 s), of which "
          f"launch() to the first step {results['cold_start_launch_to_first_step_s']:.2f} s; the command before it "
          f"{results['cold_start_first_command_s']:.2f} s (the setup check included); {_load()}")

    # 7. realtime
    from hhbus_bringup.launcher import RunConfig, launch

    load_before = os.getloadavg()[0]
    r = launch(RunConfig(cycle=args.cycle, strategy=args.strategy, mode="realtime", rate_hz=100.0,
                         out=str(tmp / "realtime"), duration_s=realtime_s, progress=False, plots=False,
                         plant_model="dynamic", stale_periods=args.stale_periods))
    s = r.summary
    if r.code != 0:
        # a tripped watchdog is a result too: report it with the statistics up to the fault
        print(f"realtime run ended by a fault after {s['duration_s'] if s else 0:.1f} s: "
              f"{r.message.splitlines()[0]}", file=sys.stderr)
        if not s or s.get("period_error_p99_ms") is None:
            return 1
        results["realtime_fault"] = r.message.splitlines()[0]
    results.update({"realtime_p50_ms": s["period_error_p50_ms"], "realtime_p99_ms": s["period_error_p99_ms"],
                    "realtime_max_ms": s["period_error_max_ms"], "realtime_missed": int(s["missed_deadlines"]),
                    "realtime_late_commands": int(s["late_commands"]), "realtime_duration_s": s["duration_s"],
                    "realtime_load_average": [load_before, os.getloadavg()[0]]})
    print(f"realtime 100 Hz, dynamic plant, {s['duration_s']:.1f} s: missed deadlines {int(s['missed_deadlines'])} "
          f"(target 0), period error p50 {s['period_error_p50_ms']:.3f} ms, p99 {s['period_error_p99_ms']:.3f} ms, "
          f"max {s['period_error_max_ms']:.3f} ms, late commands {int(s['late_commands'])}; load average "
          f"{load_before:.2f} before, {os.getloadavg()[0]:.2f} after")

    results["load_average_end"] = list(os.getloadavg())
    from hhbus_common.files import write_json_atomic

    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, results)
    print(f"runs kept in {tmp}; wrote {args.out}")
    print(json.dumps(results, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
